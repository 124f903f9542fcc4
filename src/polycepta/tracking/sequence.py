"""A tracker over whole sequences: :func:`track_sequence` runs it frame by frame from a fresh
state, :class:`TrackHistory` gathers its outputs into a BoxTable, :class:`MatchDiagnostics`
keeps one row per match (``track --diagnostics``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from polycepta.structures import BoxTable, InputError, PolyceptaError, Sequence, SequenceInfo
from polycepta.tracking.cue_protocol import CONTEXT_FIELDS
from polycepta.tracking.tracker import (
    COL_BOX,
    COL_CLASS,
    COL_SCORE,
    COL_TRACK_ID,
    Association,
    Tracker,
)

DIAGNOSTIC_COLUMNS = (
    "frame",
    "track_id",
    "det_index",
    "stage",
    "motion_cost",
    "appearance_sim",
    "fused_cost",
    "mean_gate",
    "memory_gate",
    "memory_agreement",
    *(f"context_{name}" for name in CONTEXT_FIELDS),
)


class MatchDiagnostics:
    """Collects one row per match over a sequence (see :data:`DIAGNOSTIC_COLUMNS`).

    ``mean_gate`` is the appearance cue's mean update gate U of the update made with that very
    match, ``memory_gate`` the gate g with which its appearance memory took the crop in (ours;
    NaN when the match did not update the appearance, or the cue has no such gate),
    ``memory_agreement`` the cosine of the crop with the memory that the gate read, and the
    ``context_*`` columns the observation's context that update was given (the rest of what
    set the gate; :class:`~polycepta.tracking.observation.ObservationContext`).
    """

    def __init__(self) -> None:
        self._rows: list[np.ndarray] = []

    def add(self, frame: int, association: Association, gates: np.ndarray) -> None:
        """gates: (k, GATE_COLUMNS + len(CONTEXT_FIELDS)) of :mod:`.cue_protocol`, the cue's
        diagnostics per match of ``association`` (mean update gate, memory gate, agreement,
        context)."""
        k = len(association.track_id)
        gate = np.where(association.appearance_updated[:, None], gates, np.nan)
        self._rows.append(
            np.column_stack(
                [
                    np.full(k, frame),
                    association.track_id,
                    association.det_index,
                    association.stage,
                    association.motion_cost,
                    association.appearance_sim,
                    association.fused_cost,
                    gate,
                ]
            )
        )

    def table(self) -> np.ndarray:
        """(N, len(DIAGNOSTIC_COLUMNS)) float64 rows in :data:`DIAGNOSTIC_COLUMNS` order."""
        if not self._rows:
            return np.zeros((0, len(DIAGNOSTIC_COLUMNS)))
        return np.concatenate(self._rows)

    def __len__(self) -> int:
        return sum(len(r) for r in self._rows)


def write_diagnostics_csv(path: str | Path, diagnostics: MatchDiagnostics) -> None:
    """Write the collected matches as CSV with a header row (NaN written as ``nan``)."""
    fmt = ["%d"] * 4 + ["%.6g"] * (len(DIAGNOSTIC_COLUMNS) - 4)
    np.savetxt(
        path,
        diagnostics.table(),
        delimiter=",",
        fmt=fmt,
        header=",".join(DIAGNOSTIC_COLUMNS),
        comments="",
    )


def _read_frame(info: SequenceInfo, frame: int, reduce: int = 1) -> np.ndarray:
    """The (H, W, 3) uint8 RGB image of a 1-based frame, decoded ``reduce`` times smaller,
    which must have the size seqinfo.ini gives: boxes are clipped to that size, so an image of
    another size is another sequence."""
    from polycepta.io.frames import read_image, reduced_size

    path = info.image_path(frame)
    image = read_image(path, reduce)
    if image.shape[:2] != reduced_size(info.height, info.width, reduce):
        raise InputError(
            path,
            f"image is {image.shape[1]}x{image.shape[0]}, seqinfo.ini says "
            f"{info.width}x{info.height}",
        )
    return image


def track_sequence(
    sequence: Sequence,
    tracker: Tracker,
    frames=None,
    progress: bool = True,
    diagnostics: MatchDiagnostics | None = None,
    frame_source=None,
    decode_reduce: int | None = None,
) -> BoxTable:
    """Run ``tracker`` over a sequence's detections, frame by frame, from a fresh state.

    The tracker is reset with the sequence's frame rate first. Images are read only when the
    tracker's appearance cue needs them. Detections are passed with their class column.

    Args:
        sequence: with ``det`` set.
        tracker: any configured tracker (its previous state is discarded).
        frames: iterable of 1-based frames, in order; default every frame of the sequence.
        progress: show a tqdm progress bar.
        diagnostics: when given, one row per match is added to it.
        frame_source: iterable of (frame, image (H, W, 3) uint8 RGB), e.g. a
            :class:`~polycepta.io.frames.VideoSource`; default: the sequence's image folder,
            read only when needed.
        decode_reduce: decode the sequence's frames this many times smaller on each side
            (1, 2 or 4; crops are cut from the smaller frame, see ``Tracker.update``'s
            ``frame_scale``); None: :func:`polycepta.io.frames.auto_decode_reduce` of the
            frame height (2 for 1080p). Not for ``frame_source``.

    Returns:
        The tracker output as a BoxTable (score = matched detection score, visibility 1).
    """
    from tqdm import tqdm

    info = sequence.info
    if sequence.det is None:
        raise PolyceptaError(f"sequence {info.name} has no detections to track")
    det = sequence.det
    tracker.reset(frame_rate=info.frame_rate)
    if decode_reduce is None:
        from polycepta.io.frames import auto_decode_reduce

        decode_reduce = auto_decode_reduce(info.height)
    needs_image = tracker.needs_image
    if needs_image and frame_source is None and info.image_dir is None:
        raise InputError(
            sequence.root,
            "no image folder (imDir of seqinfo.ini), and the appearance cue or camera-motion "
            "compensation needs the frames",
        )
    if needs_image and frame_source is None:
        from polycepta.io.frames import check_images

        # Before any frame: a folder numbered otherwise than seqinfo.ini (0-based, a gap)
        # would give crops of other frames or fail mid-run. A seqLength cut short is allowed.
        check_images(info, allow_extra=True)
    pairs = _frame_pairs(sequence, frames, frame_source, needs_image, decode_reduce)
    scale = 1.0 if frame_source is not None else 1.0 / decode_reduce
    history = TrackHistory()
    total = info.length if frames is None else None
    last = 0
    for frame, image in tqdm(
        pairs, desc=info.name, unit="frame", disable=not progress, total=total
    ):
        dets = det.detections(frame)
        if image is None and needs_image and (len(dets) or tracker.needs_every_image):
            image = _read_frame(info, frame, decode_reduce)
        out = tracker.update(dets, image if needs_image else None, scale, frame_index=frame)
        if diagnostics is not None:
            assoc = tracker.last_association
            diagnostics.add(frame, assoc, tracker.appearance.diagnostics(assoc.track_id))
        history.add(frame, out)
        last = frame
    if frame_source is not None and needs_image:
        where = getattr(frame_source, "path", None) or sequence.root or sequence.info.name
        _check_decoded_to_the_end(sequence, last, where)
    return history.table()


def _frame_pairs(sequence: Sequence, frames, frame_source, needs_image: bool, reduce: int):
    """(frame, image or None) of every frame to track. A frame source is decoded only when
    the cue needs pixels (a motion-only run of a video decodes nothing); else the frame
    numbers, images read ahead from the image folder when the cue needs them."""
    info, det = sequence.info, sequence.det
    if frame_source is not None and needs_image:
        return iter(frame_source)
    if frames is None:  # a video's frame count may fall short of its detections: track all
        frames = range(1, max(info.length, int(det.frame.max()) if len(det) else 0) + 1)
    if not needs_image:
        return ((f, None) for f in frames)
    # Decode the next frames in a background thread while this one is tracked (JPEG
    # decoding releases the GIL): MOT16-09 1.8x faster (bench/bench_read_ahead.py).
    from polycepta.io.frames import read_ahead

    def load(frame: int) -> np.ndarray | None:
        has_rows = len(det.rows_at(frame))
        return _read_frame(info, frame, reduce) if has_rows else None

    return read_ahead(frames, load)


def _check_decoded_to_the_end(sequence: Sequence, last: int, where) -> None:
    """A video that stops decoding before its last detections (truncated or damaged) would
    leave them untracked without a word: an InputError naming ``where`` (the video)."""
    beyond = sequence.det.frame > last
    if beyond.any():
        raise InputError(
            where,
            f"the video's frames ran out after frame {last}, but {int(beyond.sum())} "
            f"detections go on to frame {int(sequence.det.frame.max())} (a truncated or "
            "damaged file?)",
        )


class TrackHistory:
    """The outputs of :meth:`Tracker.update`, frame by frame, gathered into a BoxTable (what
    :func:`polycepta.io.mot.write_results` writes)."""

    def __init__(self) -> None:
        self._chunks: list[np.ndarray] = []
        self._frames: list[np.ndarray] = []

    def add(self, frame: int, tracks: np.ndarray) -> None:
        """tracks: (k, 7) or (k, 8) rows returned by ``update`` for 1-based ``frame``."""
        tracks = np.asarray(tracks, dtype=np.float64)
        if tracks.shape[1] == 7:  # no class column: class -1, as for detections without one
            tracks = np.insert(tracks, COL_CLASS, -1.0, axis=1)
        self._chunks.append(tracks)
        self._frames.append(np.full(len(tracks), frame, np.int64))

    def table(self) -> BoxTable:
        if not sum(len(c) for c in self._chunks):
            return BoxTable.empty()
        out = np.concatenate(self._chunks)
        return BoxTable(
            frame=np.concatenate(self._frames),
            track_id=out[:, COL_TRACK_ID].astype(np.int64),
            box=out[:, COL_BOX],
            score=out[:, COL_SCORE],
            cls=out[:, COL_CLASS].astype(np.int64),
            visibility=np.ones(len(out)),
        )
