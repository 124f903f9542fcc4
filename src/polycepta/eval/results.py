"""What a TrackEval run gives back, as plain types (no TrackEval import): the reported
columns, :class:`EvalResult`, and the ground-truth sequences an evaluation scores."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from polycepta.structures import SequenceInfo

COMBINED = "COMBINED"  # the sequence key of the all-sequences row
KITTI = "KITTI"
KITTI_LABEL_DIR = "label_02"
KITTI_SPLIT = "training"  # the seqmap suffix Kitti2DBox looks for


@dataclass(frozen=True)
class Column:
    """One reported value: which TrackEval metric field it is and how it is scaled."""

    name: str
    family: str  # "HOTA", "CLEAR", "Identity" or "Count"
    field: str  # TrackEval's key
    percent: bool  # a ratio, reported in percent (float); otherwise an integer count


COLUMNS = (
    Column("HOTA", "HOTA", "HOTA", True),
    Column("DetA", "HOTA", "DetA", True),
    Column("AssA", "HOTA", "AssA", True),
    Column("AssP", "HOTA", "AssPr", True),
    Column("AssR", "HOTA", "AssRe", True),
    Column("DetRe", "HOTA", "DetRe", True),
    Column("DetPr", "HOTA", "DetPr", True),
    Column("LocA", "HOTA", "LocA", True),
    Column("MOTA", "CLEAR", "MOTA", True),
    Column("MOTP", "CLEAR", "MOTP", True),
    Column("Recall", "CLEAR", "CLR_Re", True),
    Column("Precision", "CLEAR", "CLR_Pr", True),
    Column("IDF1", "Identity", "IDF1", True),
    Column("IDP", "Identity", "IDP", True),
    Column("IDR", "Identity", "IDR", True),
    Column("IDSW", "CLEAR", "IDSW", False),
    Column("MT", "CLEAR", "MT", False),
    Column("PT", "CLEAR", "PT", False),
    Column("ML", "CLEAR", "ML", False),
    Column("Frag", "CLEAR", "Frag", False),
    Column("TP", "CLEAR", "CLR_TP", False),
    Column("FP", "CLEAR", "CLR_FP", False),
    Column("FN", "CLEAR", "CLR_FN", False),
    Column("GT_IDs", "Count", "GT_IDs", False),
    Column("IDs", "Count", "IDs", False),
    Column("GT_Dets", "Count", "GT_Dets", False),
    Column("Dets", "Count", "Dets", False),
)


@dataclass(frozen=True)
class EvalResult:
    """Scores of result sets on sequences.

    values[result_set][sequence][column]: ratios in percent (float), counts (int); the sequence
    key :data:`COMBINED` holds all sequences scored together (TrackEval's combine_sequences).
    ``columns`` lists the column names present, in :data:`COLUMNS` order; ``protocols`` maps
    each sequence (sorted) to the protocol it was scored with ("MOT17", "MOT15", "KITTI-car").
    """

    values: dict[str, dict[str, dict[str, float | int]]]
    columns: tuple[str, ...]
    protocols: dict[str, str]

    @property
    def result_sets(self) -> tuple[str, ...]:
        return tuple(self.values)

    @property
    def sequences(self) -> tuple[str, ...]:
        """Sequence names, without :data:`COMBINED`."""
        return tuple(self.protocols)

    def get(self, result_set: str, sequence: str, column: str) -> float | int:
        return self.values[result_set][sequence][column]

    def combined(self, result_set: str) -> dict[str, float | int]:
        return self.values[result_set][COMBINED]


@dataclass(frozen=True)
class GtSequence:
    name: str
    gt_file: Path
    protocol: str
    info: SequenceInfo | None  # MOTChallenge: from seqinfo.ini (its seqLength is authoritative)
    length: int | None  # frames; KITTI without images: None, taken from the files
