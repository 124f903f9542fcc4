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

import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from polycepta.eval.results import KITTI, KITTI_LABEL_DIR, EvalResult, GtSequence
from polycepta.eval.trackeval_run import (
    collect,
    evaluate_group,
    mot_gt_lines,
    mot_result_lines,
    write_lines,
)
from polycepta.io.mot import (
    GT_COLUMNS,
    find_sequences,
    gt_format,
    read_seqinfo,
    write_seqinfo,
)
from polycepta.io.rows import parse_rows, read_text
from polycepta.structures import BoxTable, InputError, PolyceptaError, Sequence

AUTO = "auto"
MOT_PROTOCOLS = ("MOT15", "MOT16", "MOT17", "MOT20")  # TrackEval MotChallenge2DBox benchmarks
BENCHMARKS = (AUTO, *MOT_PROTOCOLS, KITTI)
METRIC_FAMILIES = ("HOTA", "CLEAR", "Identity")  # TrackEval metric classes; Count always runs
KITTI_EVAL_CLASSES = ("car", "pedestrian")  # the classes TrackEval's Kitti2DBox can score
# gt layout (io.mot.gt_format) -> protocol: MOT16 and MOT17 gt share the 9-column layout and
# TrackEval treats the two benchmarks identically; MOT17 is the name peers.md uses.
_PROTOCOL_OF_GT_FORMAT = {"mot16": "MOT17", "mot15": "MOT15"}

_KITTI_IMAGE_DIR = "image_02"
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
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
            scored = evaluate_group(Path(tmp) / protocol, group, files, families, kitti_class)
            for name, seq_fields in scored.items():
                per_sequence[name].update(seq_fields)
    return collect(per_sequence, sequences, families, kitti_class if is_kitti else None)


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
            write_lines(files[name], mot_result_lines(table))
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
        folder = path / KITTI_LABEL_DIR if (path / KITTI_LABEL_DIR).is_dir() else path
        if seqmap is not None:
            from polycepta.io.kitti3d import read_seqmap

            labels = [folder / f"{name}.txt" for name in read_seqmap(seqmap)]
            missing = [p for p in labels if not p.is_file()]
            if missing:
                raise InputError(missing[0], f"listed in {seqmap} but not found")
            return labels
        labels = sorted(folder.glob("*.txt")) if folder.is_dir() else []
        if not labels:
            raise InputError(path, f"no KITTI label files ({KITTI_LABEL_DIR}/<SEQ>.txt) here")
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


def _mot_sequence(folder: Path, forced: str) -> GtSequence:
    gt_file = folder / "gt" / "gt.txt"
    if not gt_file.is_file():
        raise InputError(folder, "not a sequence folder with ground truth (no gt/gt.txt)")
    info = read_seqinfo(folder / "seqinfo.ini")
    protocol = detect_protocol(gt_file) if forced == AUTO else forced
    return GtSequence(folder.name, gt_file, protocol, info, info.length)


def _kitti_sequence(label_file: Path) -> GtSequence:
    if not label_file.is_file():
        raise InputError(label_file, f"not a KITTI label file ({KITTI_LABEL_DIR}/<SEQ>.txt)")
    image_dir = label_file.parent.parent / _KITTI_IMAGE_DIR / label_file.stem
    length = None
    if image_dir.is_dir():
        length = sum(1 for p in image_dir.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
    return GtSequence(label_file.stem, label_file, KITTI, None, length or None)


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
    write_lines(folder / "gt" / "gt.txt", mot_gt_lines(gt_sequence.gt))
    write_seqinfo(folder / "seqinfo.ini", gt_sequence.info)
    return folder


def _check_unique_names(sequences: list[GtSequence]) -> None:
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
    name: str, where: Path, sequences: list[GtSequence], allow_missing: bool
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
