"""The methods (rows) of the appearance-quality study (paper: Table I and the learning
ablations), and how a ``--rows`` selection expands into them."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from polycepta.appearance.model import PolyceptaConfig
from polycepta.structures import PolyceptaError

# What produces a row's estimates: a free baseline, the trained ReID head, or a Polycepta cell.
RAW, EMA, REID, POLYCEPTA = "raw", "ema", "reid", "polycepta"


@dataclass(frozen=True)
class RowSpec:
    """One method of the study.

    key: short name (``--rows``, file names, JSON); label: as printed in the tables.
    kind: RAW, EMA, REID or POLYCEPTA.
    model: the Polycepta architecture (POLYCEPTA rows only).
    train_changes: fields of the study's TrainConfig this row changes (learning ablations);
        everything else (data, epochs, seed, optimiser) is the same for every trained row.
    """

    key: str
    label: str
    kind: str
    model: PolyceptaConfig | None = None
    train_changes: dict = field(default_factory=dict)

    @property
    def trained(self) -> bool:
        return self.kind in (REID, POLYCEPTA)


ROWS: tuple[RowSpec, ...] = (
    RowSpec("raw", "MobileNetV3 (raw)", RAW),
    RowSpec("ema", "MobileNetV3 EMA (BoT-SORT)", EMA),
    RowSpec("reid", "ReID (trained, L_f)", REID),
    RowSpec(
        "plain",
        "Polycepta (no VRR, no U-gate)",
        POLYCEPTA,
        PolyceptaConfig(use_vrr=False, use_update_gate=False),
    ),
    RowSpec("vrr", "Polycepta + VRR", POLYCEPTA, PolyceptaConfig(use_update_gate=False)),
    RowSpec("gate", "Polycepta + U-gate", POLYCEPTA, PolyceptaConfig(use_vrr=False)),
    RowSpec("full", "Polycepta (VRR + U-gate)", POLYCEPTA, PolyceptaConfig()),
    RowSpec(
        "no_orth",
        "Polycepta w/o L_orth",
        POLYCEPTA,
        PolyceptaConfig(),
        {"use_orthogonality": False},
    ),
    RowSpec(
        "no_erasure",
        "Polycepta w/o state erasure",
        POLYCEPTA,
        PolyceptaConfig(),
        {"state_erasure": False},
    ),
)
ROW_BY_KEY = {row.key: row for row in ROWS}

# ``--rows`` groups. The learning ablations are read against the full model, so they bring it.
ROW_GROUPS: dict[str, tuple[str, ...]] = {
    "ablations": ("plain", "vrr", "gate", "full"),
    "learning": ("full", "no_orth", "no_erasure"),
    "all": tuple(ROW_BY_KEY),
}
DEFAULT_ROWS = ("raw", "ema", "reid", "ablations", "learning")


def select_rows(names: Iterable[str]) -> tuple[RowSpec, ...]:
    """Row keys and group names -> the rows, deduplicated, in the order of :data:`ROWS`."""
    wanted: set[str] = set()
    for name in names:
        name = name.strip()
        if name in ROW_GROUPS:
            wanted.update(ROW_GROUPS[name])
        elif name in ROW_BY_KEY:
            wanted.add(name)
        elif name:
            choices = ", ".join([*ROW_GROUPS, *ROW_BY_KEY])
            raise PolyceptaError(f"unknown study row {name!r}; choose from {choices}")
    if not wanted:
        raise PolyceptaError("no study rows selected")
    return tuple(row for row in ROWS if row.key in wanted)
