"""Named tracker settings per 3D detector (``track3d --preset NAME``) and the rule for an
unknown detector.

A preset is a JSON file in ``presets/`` beside this module, readable as is::

    {"detector": "...", "folders": ["pointrcnn", ...], "chosen": "how and on what",
     "settings": {Tracker3DConfig field: value, ...}, "fusion2d": {Fusion2DConfig field: ...},
     "with_det2d": {Tracker3DConfig field: value, ...}}

``with_det2d`` (optional) replaces some settings when 2D detections are fused (``--det2d``):
a camera box confirming a LiDAR box changes which score cut pays.

Every preset was chosen on the ten KITTI training sequences outside val (docs/kitti3d.md).
``folders`` are detection-folder names the preset fits (a hint when ``--preset`` is not given).

Without a preset the score cuts come from the run's own score distribution
(:func:`score_rule`): detectors write scores on very different scales (PointRCNN's logits reach
16, SECOND-IoU's stop at 3.2), so fixed logit cuts suit one detector and starve another.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.structures import InputError

PRESET_DIR = Path(__file__).with_name("presets")
GENERIC = "generic"  # the preset of an unknown detector (its score cuts: score_rule)
_KEYS = {"detector", "folders", "chosen", "settings", "fusion2d", "with_det2d"}
# The unknown-detector rule (score_rule): quantiles of all detection scores of the run, the
# best mean rank of 0.3 / 0.4 / 0.5 x 0.1 / 0.2 over the four detectors' training sequences
# (bench/kitti3d_rule.py); the presets' own cuts lie at the 18th to 50th percentile.
HIGH_QUANTILE = 0.4  # above: the first stage, and new tracks
LOW_QUANTILE = 0.2  # at or below: dropped


@dataclass(frozen=True)
class Preset:
    """One preset file. settings / fusion2d: field -> value of Tracker3DConfig /
    Fusion2DConfig (fields not named keep their defaults); with_det2d: the settings that
    differ when 2D detections are fused."""

    name: str
    path: Path
    detector: str
    chosen: str
    folders: tuple[str, ...]
    settings: dict
    fusion2d: dict
    with_det2d: dict = dataclasses.field(default_factory=dict)

    def describe(self, det2d: bool = False) -> str:
        """One line for the terminal: name, file, every setting (``det2d``: as fused)."""
        settings = self.settings | self.with_det2d if det2d else self.settings
        fusion = self.fusion2d if det2d else {}
        items = [*settings.items(), *(("fusion2d_" + k, v) for k, v in fusion.items())]
        values = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in items)
        return f"preset {self.name} ({self.path}): {values}"


def preset_names() -> tuple[str, ...]:
    """The names of the preset files, sorted."""
    return tuple(sorted(p.stem for p in PRESET_DIR.glob("*.json")))


def _checked_fields(path: Path, values: object, cls) -> dict:
    if not isinstance(values, dict):
        raise InputError(path, f"{cls.__name__} settings must be a JSON object")
    known = {f.name: f for f in dataclasses.fields(cls)}
    for name, value in values.items():
        if name not in known or name == "fusion2d":
            raise InputError(path, f"{name!r} is not a {cls.__name__} field")
        default = known[name].default
        if isinstance(default, bool) != isinstance(value, bool) or not isinstance(
            value, (type(default), int) if isinstance(default, float) else type(default)
        ):
            raise InputError(path, f"{name}: {value!r} is not a {type(default).__name__}")
    return {k: float(v) if isinstance(known[k].default, float) else v for k, v in values.items()}


def load_preset(name: str, folder: Path = PRESET_DIR) -> Preset:
    """Read and check ``folder/NAME.json`` (unknown keys or fields, wrong types: InputError)."""
    from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig

    path = folder / f"{name}.json"
    if not path.is_file():
        raise InputError(path, f"no such preset (known: {', '.join(preset_names())})")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        line = getattr(exc, "lineno", None)
        raise InputError(path, f"not JSON: {getattr(exc, 'msg', exc)}", line) from None
    if not isinstance(data, dict) or set(data) - _KEYS or "settings" not in data:
        raise InputError(path, f"a preset is a JSON object with keys {sorted(_KEYS)}")
    return Preset(
        name,
        path,
        str(data.get("detector", name)),
        str(data.get("chosen", "")),
        tuple(str(f).lower() for f in data.get("folders", [name])),
        _checked_fields(path, data["settings"], Tracker3DConfig),
        _checked_fields(path, data.get("fusion2d", {}), Fusion2DConfig),
        _checked_fields(path, data.get("with_det2d", {}), Tracker3DConfig),
    )


def preset_for_folder(det_folder: Path) -> str | None:
    """The preset whose ``folders`` name the detection folder (or the folder above it, for
    layouts like ``det/pointrcnn/training``); None if none does."""
    names = {p.name.lower() for p in (det_folder, det_folder.parent) if p.name}
    for name in preset_names():
        if names & set(load_preset(name).folders):
            return name
    return None


def score_rule(scores: np.ndarray) -> dict[str, float]:
    """Score cuts for an unknown detector from its scores (n,) over the whole run:
    ``high_score`` = ``new_track_score`` = their 40th percentile (:data:`HIGH_QUANTILE`),
    ``low_score`` = their 20th (:data:`LOW_QUANTILE`). Scale-free: it reads logits and
    probabilities alike. Scores that do not spread (one value) are all high; no scores: {}
    (the dataclass defaults)."""
    scores = np.asarray(scores, dtype=np.float64)
    scores = scores[np.isfinite(scores)]
    if len(scores) == 0:
        return {}
    high, low = np.quantile(scores, [HIGH_QUANTILE, LOW_QUANTILE])
    if not (scores > high).any():  # "high" is strictly above the cut
        high = low = float(np.nextafter(scores.min(), -np.inf))
    return {"high_score": float(high), "new_track_score": float(high), "low_score": float(low)}
