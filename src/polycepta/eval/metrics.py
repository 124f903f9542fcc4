"""Tracking metrics (HOTA, CLEAR, Identity, Count) through TrackEval, run quietly.

TrackEval reads ground truth and results from disk in a fixed folder layout, and its errors name
neither file nor line. :func:`evaluate` therefore reads every file first with the strict
:mod:`polycepta.io` readers (a bad row is an ``InputError`` naming ``file:line``), writes the rows
into TrackEval's layout in a temporary folder, runs ``trackeval.datasets.MotChallenge2DBox`` (or
``Kitti2DBox``) once per protocol, and combines all sequences with TrackEval's own
``combine_sequences``. The temporary folder is always removed.

Protocols (how TrackEval filters ground truth; ``MATCH_IOU`` = 0.5 for the preprocessing match):
    MOT16 / MOT17 / MOT20: only class 1 (pedestrian) with consider=1 is scored; result boxes
        matched to distractor gt (classes 2, 7, 8, 12; MOT20 also 6) are dropped; boxes on any
        other unscored gt (e.g. class 9 occluders, consider=0 pedestrians) count as FP.
    MOT15: no classes; gt rows with consider=0 are not scored and boxes on them count as FP.
    KITTI: one class (car or pedestrian); van / person are distractors, occluded (> 2) or
        truncated (> 0) gt is ignored, unmatched boxes inside DontCare regions or <= 25 px high
        are dropped.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.io.mot import (
    GT_COLUMNS,
    find_sequences,
    gt_format,
    read_gt,
    read_results,
    read_seqinfo,
    write_seqinfo,
)
from polycepta.io.rows import check_integer, check_unique_ids, first_bad_row, parse_rows, read_text
from polycepta.structures import BoxTable, InputError, PolyceptaError, Sequence, SequenceInfo

# TrackEval's datasets package prints an import error for its optional BURST dataset (pycocotools
# is not installed, and not needed): keep that off the user's terminal.
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    import trackeval
    from trackeval.utils import TrackEvalException

COMBINED = "COMBINED"  # the sequence key of the all-sequences row
AUTO = "auto"
KITTI = "KITTI"
MOT_PROTOCOLS = ("MOT15", "MOT16", "MOT17", "MOT20")  # TrackEval MotChallenge2DBox benchmarks
BENCHMARKS = (AUTO, *MOT_PROTOCOLS, KITTI)
METRIC_FAMILIES = ("HOTA", "CLEAR", "Identity")  # TrackEval metric classes; Count always runs
KITTI_EVAL_CLASSES = ("car", "pedestrian")  # the classes TrackEval's Kitti2DBox can score
MATCH_IOU = 0.5  # CLEAR / Identity match threshold: the MOTChallenge and KITTI standard
# gt layout (io.mot.gt_format) -> protocol: MOT16 and MOT17 gt share the 9-column layout and
# TrackEval treats the two benchmarks identically; MOT17 is the name peers.md uses.
_PROTOCOL_OF_GT_FORMAT = {"mot16": "MOT17", "mot15": "MOT15"}

# KITTI rows: frame id type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry [score]; TrackEval
# reads columns up to y2 (10th) and the score (18th) when there is one.
_KITTI_COLUMNS = tuple(range(10, 19))
_KITTI_TYPE_COLUMN = 2
_KITTI_TYPES = (
    "car",
    "van",
    "truck",
    "pedestrian",
    "person",
    "cyclist",
    "tram",
    "misc",
    "dontcare",
)
_KITTI_SPLIT = "training"  # the seqmap suffix Kitti2DBox looks for
_KITTI_LABEL_DIR = "label_02"
_KITTI_IMAGE_DIR = "image_02"
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
# "%.17g" prints any float64 so that it parses back to the same value: TrackEval scores the
# boxes exactly as read.
_EXACT = "%.17g"

_QUIET_EVAL_CONFIG = {
    "USE_PARALLEL": False,
    "BREAK_ON_ERROR": True,
    "LOG_ON_ERROR": None,  # its default appends a log inside site-packages
    "PRINT_RESULTS": False,
    "PRINT_ONLY_COMBINED": False,
    "PRINT_CONFIG": False,
    "TIME_PROGRESS": False,  # also keeps TrackEval's module-global timing switch off
    "DISPLAY_LESS_PROGRESS": True,
    "OUTPUT_SUMMARY": False,
    "OUTPUT_EMPTY_CLASSES": False,
    "OUTPUT_DETAILED": False,
    "PLOT_CURVES": False,
}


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
class _GtSequence:
    name: str
    gt_file: Path
    protocol: str
    info: SequenceInfo | None  # MOTChallenge: from seqinfo.ini (its seqLength is authoritative)
    length: int | None  # frames; KITTI without images: None, taken from the files


# --- public entry points -------------------------------------------------------------------


def evaluate(
    gt_sequences: Iterable[Path | str],
    results: Mapping[str, Path | str],
    benchmark: str = AUTO,
    kitti: bool = False,
    *,
    metrics: Iterable[str] = METRIC_FAMILIES,
    allow_missing: bool = False,
    kitti_class: str = "car",
) -> EvalResult:
    """Score result sets against ground truth with TrackEval.

    Args:
        gt_sequences: MOTChallenge sequence folders (``gt/gt.txt`` and ``seqinfo.ini``, whose
            ``seqLength`` is the number of frames scored), or for KITTI label files
            ``.../label_02/<SEQ>.txt`` (frames counted in ``.../image_02/<SEQ>/`` when it exists,
            else up to the last frame of the label and result files).
        results: result-set name -> folder holding ``<SEQ>.txt`` per sequence (SEQ = the
            sequence folder's name), or a single ``.txt`` file when there is one sequence.
        benchmark: "auto" picks the protocol per sequence from its gt columns (9 -> MOT17,
            10 -> MOT15); "MOT15" / "MOT16" / "MOT17" / "MOT20" forces one; "KITTI" = ``kitti``.
        kitti: score KITTI tracking files with ``Kitti2DBox`` for ``kitti_class``.
        metrics: TrackEval metric families, a subset of :data:`METRIC_FAMILIES` (Count always).
        allow_missing: score a missing result file as an empty one instead of failing.
        kitti_class: "car" or "pedestrian".
    Raises:
        InputError naming file and line for bad files; PolyceptaError for anything else a user
        can fix (TrackEval's own exceptions are re-raised as PolyceptaError).
    """
    families = _checked_families(metrics)
    is_kitti = kitti or benchmark.upper() == KITTI
    gt_list = [Path(p) for p in gt_sequences]
    if not gt_list:
        raise PolyceptaError("no ground-truth sequences to evaluate")
    if not results:
        raise PolyceptaError("no result sets to evaluate")
    if is_kitti:
        if kitti_class not in KITTI_EVAL_CLASSES:
            raise PolyceptaError(
                f"KITTI class must be one of {KITTI_EVAL_CLASSES}, not {kitti_class!r}"
            )
        sequences = [_kitti_sequence(p) for p in gt_list]
    else:
        forced = _checked_benchmark(benchmark)
        sequences = [_mot_sequence(p, forced) for p in gt_list]
    _check_unique_names(sequences)
    files = {
        name: _result_files(name, Path(where), sequences, allow_missing)
        for name, where in results.items()
    }

    per_sequence: dict[str, dict[str, dict[str, dict]]] = {name: {} for name in results}
    with tempfile.TemporaryDirectory(prefix="polycepta-eval-") as tmp:
        for protocol in dict.fromkeys(s.protocol for s in sequences):
            group = [s for s in sequences if s.protocol == protocol]
            scored = _evaluate_group(Path(tmp) / protocol, group, files, families, kitti_class)
            for name, seq_fields in scored.items():
                per_sequence[name].update(seq_fields)
    return _collect(per_sequence, sequences, families, kitti_class if is_kitti else None)


def evaluate_tables(
    gt_sequence: Sequence | Path | str,
    results: Mapping[str, BoxTable],
    benchmark: str = AUTO,
    *,
    metrics: Iterable[str] = METRIC_FAMILIES,
) -> EvalResult:
    """Score in-memory result tables on one MOTChallenge sequence (via a temporary folder).

    Args:
        gt_sequence: a sequence folder, or a :class:`Sequence`: its ``root`` is used when it
            holds ``gt/gt.txt``, else its ``gt`` table and ``info`` are written out (9-column
            MOT16 layout; ``gt.score`` is the consider flag, ``gt.cls`` the class).
        results: result-set name -> tracker output on that sequence (BoxTable, N rows, boxes
            x1,y1,x2,y2, ``track_id`` >= 0, unique per frame).
    """
    with tempfile.TemporaryDirectory(prefix="polycepta-eval-tables-") as tmp:
        folder = _gt_folder_for(gt_sequence, Path(tmp) / "gt")
        files = {}
        for index, (name, table) in enumerate(results.items()):
            files[name] = Path(tmp) / f"set{index}" / f"{folder.name}.txt"
            _write_lines(files[name], _mot_result_lines(table))
        return evaluate([folder], files, benchmark, metrics=metrics)


def find_gt_sequences(
    path: Path | str, kitti: bool = False, seqmap: Path | str | None = None
) -> list[Path]:
    """What to pass as ``gt_sequences``: the sequences at or below ``path`` that have gt.

    MOTChallenge: sequence folders (with ``seqinfo.ini``) holding ``gt/gt.txt``, sorted. KITTI:
    ``path`` itself if it is a label file, else the ``*.txt`` in ``path/label_02`` or ``path``;
    with ``seqmap`` (a TrackEval seqmap, ``SSSS empty 000000 NNNNNN`` lines) only the
    sequences it lists, e.g. KITTI's val split.
    """
    path = Path(path)
    if kitti:
        if path.is_file():
            return [path]
        folder = path / _KITTI_LABEL_DIR if (path / _KITTI_LABEL_DIR).is_dir() else path
        if seqmap is not None:
            from polycepta.io.kitti3d import read_seqmap

            labels = [folder / f"{name}.txt" for name in read_seqmap(seqmap)]
            missing = [p for p in labels if not p.is_file()]
            if missing:
                raise InputError(missing[0], f"listed in {seqmap} but not found")
            return labels
        labels = sorted(folder.glob("*.txt")) if folder.is_dir() else []
        if not labels:
            raise InputError(path, f"no KITTI label files ({_KITTI_LABEL_DIR}/<SEQ>.txt) here")
        return labels
    found = [s for s in find_sequences(path) if (s / "gt" / "gt.txt").is_file()]
    if not found:
        raise InputError(path, "no sequence with ground truth (gt/gt.txt) here")
    return found


def name_result_sets(paths: Iterable[Path | str]) -> dict[str, Path]:
    """Result-set name -> path, named after each folder (a file: its stem).

    Equal names are told apart by their parent folders (``a/run``, ``b/run``); the same path
    given twice is numbered (``run``, ``run#2``).
    """
    paths = [Path(p) for p in paths]

    def parts(p: Path) -> tuple[str, ...]:
        resolved = p.resolve()
        return (*resolved.parent.parts, resolved.stem if p.is_file() else resolved.name)

    all_parts = [parts(p) for p in paths]
    names = []
    for index, own in enumerate(all_parts):
        others = [q for j, q in enumerate(all_parts) if j != index and q != own]
        depth = 1
        while depth < len(own) and any(q[-depth:] == own[-depth:] for q in others):
            depth += 1
        names.append("/".join(own[-depth:]))
    named: dict[str, Path] = {}
    for name, path in zip(names, paths, strict=True):
        unique, count = name, 1
        while unique in named:
            count += 1
            unique = f"{name}#{count}"
        named[unique] = path
    return named


# --- ground truth --------------------------------------------------------------------------


def detect_protocol(gt_file: Path | str) -> str:
    """MOTChallenge protocol of a gt file from its column count: 9 -> MOT17, 10 -> MOT15.

    An empty file is MOT17: with no gt rows both protocols score the same.
    """
    gt_file = Path(gt_file)
    rows = parse_rows(gt_file, read_text(gt_file), GT_COLUMNS)
    if not len(rows):
        return _PROTOCOL_OF_GT_FORMAT["mot16"]
    return _PROTOCOL_OF_GT_FORMAT[gt_format(rows.n_columns)]


def _mot_sequence(folder: Path, forced: str) -> _GtSequence:
    gt_file = folder / "gt" / "gt.txt"
    if not gt_file.is_file():
        raise InputError(folder, "not a sequence folder with ground truth (no gt/gt.txt)")
    info = read_seqinfo(folder / "seqinfo.ini")
    protocol = detect_protocol(gt_file) if forced == AUTO else forced
    return _GtSequence(folder.name, gt_file, protocol, info, info.length)


def _kitti_sequence(label_file: Path) -> _GtSequence:
    if not label_file.is_file():
        raise InputError(label_file, f"not a KITTI label file ({_KITTI_LABEL_DIR}/<SEQ>.txt)")
    image_dir = label_file.parent.parent / _KITTI_IMAGE_DIR / label_file.stem
    length = None
    if image_dir.is_dir():
        length = sum(1 for p in image_dir.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
    return _GtSequence(label_file.stem, label_file, KITTI, None, length or None)


def _gt_folder_for(gt_sequence: Sequence | Path | str, scratch: Path) -> Path:
    """A sequence folder with ``gt/gt.txt`` for ``gt_sequence``, written to scratch if need be."""
    if not isinstance(gt_sequence, Sequence):
        return Path(gt_sequence)
    if (gt_sequence.root / "gt" / "gt.txt").is_file():
        return gt_sequence.root
    if gt_sequence.gt is None:
        raise PolyceptaError(
            f"sequence {gt_sequence.info.name} has no ground truth (neither a table nor "
            f"{gt_sequence.root}/gt/gt.txt)"
        )
    folder = scratch / gt_sequence.info.name
    _write_lines(folder / "gt" / "gt.txt", _mot_gt_lines(gt_sequence.gt))
    write_seqinfo(folder / "seqinfo.ini", gt_sequence.info)
    return folder


def _check_unique_names(sequences: list[_GtSequence]) -> None:
    seen: dict[str, Path] = {}
    for seq in sequences:
        if seq.name in seen:
            raise PolyceptaError(
                f"two ground-truth sequences are named {seq.name}: {seen[seq.name]} and "
                f"{seq.gt_file}"
            )
        seen[seq.name] = seq.gt_file


def _checked_benchmark(benchmark: str) -> str:
    if benchmark.lower() == AUTO:
        return AUTO
    if benchmark.upper() in MOT_PROTOCOLS:
        return benchmark.upper()
    raise PolyceptaError(f"unknown benchmark {benchmark!r}: use one of {', '.join(BENCHMARKS)}")


def _checked_families(metrics: Iterable[str]) -> tuple[str, ...]:
    by_lower = {f.lower(): f for f in METRIC_FAMILIES}
    chosen = set()
    for name in metrics:
        if name.lower() not in by_lower:
            raise PolyceptaError(
                f"unknown metric {name!r}: use some of {', '.join(METRIC_FAMILIES)}"
            )
        chosen.add(by_lower[name.lower()])
    if not chosen:
        raise PolyceptaError("no metrics chosen")
    return tuple(f for f in METRIC_FAMILIES if f in chosen)


# --- result files --------------------------------------------------------------------------


def _result_files(
    name: str, where: Path, sequences: list[_GtSequence], allow_missing: bool
) -> dict[str, Path | None]:
    """sequence name -> result file of one result set (None: missing, scored as empty)."""
    if where.is_file():
        if len(sequences) != 1:
            raise InputError(
                where,
                f"a single result file fits one sequence, but there are {len(sequences)}; "
                "give a folder of <SEQ>.txt files",
            )
        return {sequences[0].name: where}
    if not where.is_dir():
        raise InputError(where, f"result set {name!r}: no such file or folder")
    files: dict[str, Path | None] = {
        seq.name: where / f"{seq.name}.txt" if (where / f"{seq.name}.txt").is_file() else None
        for seq in sequences
    }
    missing = [seq for seq, path in files.items() if path is None]
    if missing and not allow_missing:
        more = f" (and {len(missing) - 1} more sequences)" if len(missing) > 1 else ""
        raise InputError(
            where / f"{missing[0]}.txt",
            f"result set {name!r} has no result file for sequence {missing[0]}{more}; "
            "allow missing results (--allow-missing) to score it as empty",
        )
    return files


# --- rows for TrackEval --------------------------------------------------------------------


def _mot_result_lines(table: BoxTable) -> list[str]:
    """``frame,id,left,top,w,h,score,-1,-1,-1`` lines, exact; (N,) rows of a result table.

    Columns 8-10 are written as -1 whatever the input had: MotChallenge2DBox takes column 8 as
    a class and refuses results with a class above 1 (pedestrian).
    """
    left_top_w_h = table.xywh
    values = np.column_stack([table.frame, table.track_id, left_top_w_h, table.score])
    return [f"{line},-1,-1,-1" for line in _joined(values, ",")]


def _mot_gt_lines(table: BoxTable) -> list[str]:
    """``frame,id,left,top,w,h,consider,class,visibility`` lines, exact; (N,) rows of gt."""
    values = np.column_stack(
        [table.frame, table.track_id, table.xywh, table.score, table.cls, table.visibility]
    )
    return _joined(values, ",")


def _joined(values: np.ndarray, delimiter: str, text: Mapping[int, np.ndarray] | None = None):
    """(N, c) numbers (and text columns replacing some) -> N lines."""
    cells = np.char.mod(_EXACT, values).astype(object)
    for column, strings in (text or {}).items():
        cells[:, column] = strings
    return [delimiter.join(row) for row in cells.tolist()]


def _kitti_lines(path: Path, length: int | None) -> tuple[list[str], int]:
    """Checked rows of a KITTI tracking label or result file, and its last frame (-1: empty)."""
    rows = parse_rows(
        path, read_text(path), _KITTI_COLUMNS, delimiter=None, text_columns=(_KITTI_TYPE_COLUMN,)
    )
    if not len(rows):
        return [], -1
    written = rows.text[_KITTI_TYPE_COLUMN]
    types = np.char.lower(written)
    first_bad_row(
        path,
        rows.lines,
        ~np.isin(types, _KITTI_TYPES),
        lambda i: (
            f"object type {str(written[i])!r} (column 3) is not one of "
            f"{', '.join(_KITTI_TYPES)} (any case)"
        ),
    )
    frame = check_integer(path, rows, 0, "frame")
    ids = check_integer(path, rows, 1, "id")
    last = np.iinfo(np.int64).max if length is None else length - 1
    first_bad_row(
        path,
        rows.lines,
        (frame < 0) | (frame > last),
        lambda i: f"frame {frame[i]} out of range 0..{last}",
    )
    # TrackEval scores each class on its own and drops negative ids (DontCare regions).
    tracked = ids >= 0
    type_index = np.unique(types, return_inverse=True)[1]
    per_type_id = ids * len(_KITTI_TYPES) + type_index
    check_unique_ids(path, rows.lines[tracked], frame[tracked], per_type_id[tracked])
    return _joined(rows.values, " ", {_KITTI_TYPE_COLUMN: types}), int(frame.max())


def _write_lines(path: Path, lines: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(line + "\n" for line in lines))


# --- running TrackEval ---------------------------------------------------------------------


def _evaluate_group(
    root: Path,
    group: list[_GtSequence],
    result_files: Mapping[str, Mapping[str, Path | None]],
    families: tuple[str, ...],
    kitti_class: str,
) -> dict[str, dict[str, dict]]:
    """Lay out one protocol's sequences for TrackEval and run it: set -> seq -> family -> fields.

    Result sets become tracker folders ``s0, s1, ...`` so that any name is a valid tracker.
    """
    trackers = {f"s{i}": name for i, name in enumerate(result_files)}
    files = {
        seq.name: {t: result_files[name][seq.name] for t, name in trackers.items()} for seq in group
    }
    common = {
        "GT_FOLDER": str(root / "gt"),
        "TRACKERS_FOLDER": str(root / "trackers"),
        "OUTPUT_FOLDER": str(root / "output"),
        "TRACKERS_TO_EVAL": list(trackers),
        "TRACKER_SUB_FOLDER": "",
        "OUTPUT_SUB_FOLDER": "",
        "PRINT_CONFIG": False,
    }
    if group[0].protocol == KITTI:
        lengths = _lay_out_kitti(root, group, files)
        config = {**common, "CLASSES_TO_EVAL": [kitti_class], "SPLIT_TO_EVAL": _KITTI_SPLIT}
        make_dataset, cls = trackeval.datasets.Kitti2DBox, kitti_class
    else:
        lengths = _lay_out_mot(root, group, files)
        config = {
            **common,
            "BENCHMARK": group[0].protocol,
            "CLASSES_TO_EVAL": ["pedestrian"],
            "SKIP_SPLIT_FOL": True,
            "SEQ_INFO": lengths,
            "DO_PREPROC": True,
        }
        make_dataset, cls = trackeval.datasets.MotChallenge2DBox, "pedestrian"
    raw = _run_quietly(make_dataset, config, families, list(lengths))
    return {trackers[t]: {seq: per_seq[seq][cls] for seq in lengths} for t, per_seq in raw.items()}


def _lay_out_mot(
    root: Path, group: list[_GtSequence], files: Mapping[str, Mapping[str, Path | None]]
) -> dict[str, int]:
    """Checked copies in MotChallenge2DBox's layout (SKIP_SPLIT_FOL); returns seq -> length."""
    for seq in group:
        # Unclipped, as TrackEval would read gt.txt itself (and as the peers were scored).
        gt = read_gt(seq.gt_file, seq.info, clip=False)
        _write_lines(root / "gt" / seq.name / "gt" / "gt.txt", _mot_gt_lines(gt))
        for tracker, path in files[seq.name].items():
            table = read_results(path, seq.info) if path else BoxTable.empty()
            _write_lines(root / "trackers" / tracker / f"{seq.name}.txt", _mot_result_lines(table))
    return {seq.name: seq.length for seq in group}


def _lay_out_kitti(
    root: Path, group: list[_GtSequence], files: Mapping[str, Mapping[str, Path | None]]
) -> dict[str, int]:
    """Checked copies in Kitti2DBox's layout (label_02, seqmap); returns seq -> length."""
    lengths = {}
    for seq in group:
        lines, last_frame = _kitti_lines(seq.gt_file, seq.length)
        _write_lines(root / "gt" / _KITTI_LABEL_DIR / f"{seq.name}.txt", lines)
        for tracker, path in files[seq.name].items():
            lines, last = _kitti_lines(path, seq.length) if path else ([], -1)
            _write_lines(root / "trackers" / tracker / f"{seq.name}.txt", lines)
            last_frame = max(last_frame, last)
        lengths[seq.name] = seq.length or last_frame + 1
    _write_lines(
        root / "gt" / f"evaluate_tracking.seqmap.{_KITTI_SPLIT}",
        [f"{name} empty 000000 {length:06d}" for name, length in lengths.items()],
    )
    return lengths


def _metric_objects(families: Iterable[str]) -> list:
    threshold = {"THRESHOLD": MATCH_IOU, "PRINT_CONFIG": False}
    make = {
        "HOTA": lambda: trackeval.metrics.HOTA(),
        "CLEAR": lambda: trackeval.metrics.CLEAR(dict(threshold)),
        "Identity": lambda: trackeval.metrics.Identity(dict(threshold)),
        "Count": lambda: trackeval.metrics.Count(),
    }
    return [make[f]() for f in families]


def _run_quietly(make_dataset, config: dict, families: tuple[str, ...], seq_names: list[str]):
    """TrackEval's raw output for one dataset, its printing contained; errors -> PolyceptaError.

    Returns tracker -> seq -> class -> family -> fields (TrackEval's nesting).
    """
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
            dataset = make_dataset(config)
            evaluator = trackeval.Evaluator(dict(_QUIET_EVAL_CONFIG))
            output, _ = evaluator.evaluate([dataset], _metric_objects(families))
    except TrackEvalException as exc:
        raise PolyceptaError(
            f"TrackEval could not score {', '.join(seq_names)}: {' '.join(str(exc).split())}"
        ) from None
    return output[dataset.get_name()]


# --- collecting ----------------------------------------------------------------------------


def _collect(
    per_sequence: dict[str, dict[str, dict[str, dict]]],
    sequences: list[_GtSequence],
    families: tuple[str, ...],
    kitti_class: str | None,
) -> EvalResult:
    """Per-sequence TrackEval fields -> :class:`EvalResult`, combining over all sequences."""
    names = sorted(s.name for s in sequences)
    all_families = (*families, "Count")
    metric_of = dict(zip(all_families, _metric_objects(all_families), strict=True))
    columns = tuple(c for c in COLUMNS if c.family in all_families)
    values: dict[str, dict[str, dict[str, float | int]]] = {}
    for result_set, by_seq in per_sequence.items():
        fields = {seq: by_seq[seq] for seq in names}
        fields[COMBINED] = {
            family: metric.combine_sequences({seq: by_seq[seq][family] for seq in names})
            for family, metric in metric_of.items()
        }
        values[result_set] = {seq: _row(f, columns) for seq, f in fields.items()}
    protocol_of = {s.name: s.protocol for s in sequences}
    suffix = f"-{kitti_class}" if kitti_class else ""
    return EvalResult(
        values=values,
        columns=tuple(c.name for c in columns),
        protocols={name: protocol_of[name] + suffix for name in names},
    )


def _row(fields: dict[str, dict], columns: tuple[Column, ...]) -> dict[str, float | int]:
    """One sequence's TrackEval fields -> column values; HOTA's per-alpha arrays are averaged,
    as TrackEval's own summaries do."""
    row: dict[str, float | int] = {}
    for column in columns:
        value = float(np.mean(fields[column.family][column.field]))
        row[column.name] = 100.0 * value if column.percent else round(value)
    return row
