"""The few types shared by every stage of the pipeline.

Boxes are always ``x1, y1, x2, y2`` in pixels (float64) inside the library; the MOTChallenge
``left, top, width, height`` convention only exists in :mod:`polycepta.io`. Frames are 1-based,
as in MOTChallenge files.

Shape glossary used across the package:
    N  rows of a table (all boxes of a sequence)
    n  detections (or objects) in one frame
    m  tracks
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class PolyceptaError(Exception):
    """An error a user can act on; the CLI prints its message on one line, without traceback."""


class InputError(PolyceptaError):
    """Bad input data; the message names the file (and line, where there is one)."""

    def __init__(self, path: str | Path, message: str, line: int | None = None):
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {message}")
        self.path = Path(path)
        self.line = line
        self.message = message

    def __reduce__(self):
        # Pickled with its own arguments (a worker process sends it back to the command).
        return type(self), (self.path, self.message, self.line)


@dataclass(frozen=True)
class SequenceInfo:
    """What ``seqinfo.ini`` says about a sequence (or what a frame source measured)."""

    name: str
    frame_rate: float
    length: int  # number of frames, frames are 1..length
    width: int
    height: int
    image_dir: Path | None = None
    image_ext: str = ".jpg"
    image_start: int = 1  # number in the file name of frame 1: 1 in MOTChallenge, 0 in KITTI

    def image_path(self, frame: int) -> Path:
        """Path of the image of a 1-based frame (6-digit names, numbered from image_start)."""
        if self.image_dir is None:
            raise PolyceptaError(f"sequence {self.name} has no image folder")
        return self.image_dir / f"{frame - 1 + self.image_start:06d}{self.image_ext}"


@dataclass
class BoxTable:
    """Rows of boxes over a whole sequence: ground truth, detections or tracker results.

    Attributes (N rows):
        frame: (N,) int64, 1-based frame index.
        track_id: (N,) int64, object id; -1 for detections.
        box: (N, 4) float64, x1, y1, x2, y2 in pixels.
        score: (N,) float64, detection score; for ground truth the "consider" flag (0/1).
        cls: (N,) int64, class label (MOTChallenge classes, 1 = pedestrian); -1 when unknown.
        visibility: (N,) float64 in [0, 1]; 1 when the file does not give one.
    """

    frame: np.ndarray
    track_id: np.ndarray
    box: np.ndarray
    score: np.ndarray
    cls: np.ndarray
    visibility: np.ndarray
    _frame_index: dict[int, np.ndarray] | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = len(self.frame)
        self.frame = np.asarray(self.frame, dtype=np.int64).reshape(n)
        self.track_id = np.asarray(self.track_id, dtype=np.int64).reshape(n)
        self.box = np.asarray(self.box, dtype=np.float64).reshape(n, 4)
        self.score = np.asarray(self.score, dtype=np.float64).reshape(n)
        self.cls = np.asarray(self.cls, dtype=np.int64).reshape(n)
        self.visibility = np.asarray(self.visibility, dtype=np.float64).reshape(n)

    @classmethod
    def empty(cls) -> BoxTable:
        return cls(
            frame=np.zeros(0, np.int64),
            track_id=np.zeros(0, np.int64),
            box=np.zeros((0, 4)),
            score=np.zeros(0),
            cls=np.zeros(0, np.int64),
            visibility=np.zeros(0),
        )

    @classmethod
    def concatenate(cls, tables: list[BoxTable]) -> BoxTable:
        if not tables:
            return cls.empty()
        return cls(
            frame=np.concatenate([t.frame for t in tables]),
            track_id=np.concatenate([t.track_id for t in tables]),
            box=np.concatenate([t.box for t in tables]),
            score=np.concatenate([t.score for t in tables]),
            cls=np.concatenate([t.cls for t in tables]),
            visibility=np.concatenate([t.visibility for t in tables]),
        )

    def __len__(self) -> int:
        return len(self.frame)

    def select(self, mask_or_index: np.ndarray) -> BoxTable:
        """Rows picked by a boolean mask or an index array."""
        return BoxTable(
            frame=self.frame[mask_or_index],
            track_id=self.track_id[mask_or_index],
            box=self.box[mask_or_index],
            score=self.score[mask_or_index],
            cls=self.cls[mask_or_index],
            visibility=self.visibility[mask_or_index],
        )

    def rows_at(self, frame: int) -> np.ndarray:
        """Indices of the rows of one frame, (k,) int64; built once, then O(1) per frame."""
        if self._frame_index is None:
            order = np.argsort(self.frame, kind="stable")
            frames, starts = np.unique(self.frame[order], return_index=True)
            # An empty table has no frame: no start, and no end either.
            bounds = [*starts[1:], len(order)] if len(order) else []
            self._frame_index = {
                int(f): order[s:e] for f, s, e in zip(frames, starts, bounds, strict=True)
            }
        return self._frame_index.get(int(frame), np.zeros(0, np.int64))

    def detections(self, frame: int) -> np.ndarray:
        """(n, 6) x1, y1, x2, y2, score, class of one frame: what ``Tracker.update`` takes."""
        rows = self.rows_at(frame)
        return np.column_stack([self.box[rows], self.score[rows], self.cls[rows]])

    def at(self, frame: int) -> BoxTable:
        """The rows of one frame."""
        return self.select(self.rows_at(frame))

    @property
    def xywh(self) -> np.ndarray:
        """(N, 4) left, top, width, height."""
        out = self.box.copy()
        out[:, 2:] -= out[:, :2]
        return out


@dataclass
class Sequence:
    """A tracking sequence on disk: its info, ground truth and detections (either may be absent)."""

    info: SequenceInfo
    root: Path
    gt: BoxTable | None = None
    det: BoxTable | None = None
    source_format: str = "mot"  # "mot" or "kitti"
    score_rule: str = ""  # how the detections' raw scores were mapped, in words


class TrackRows:
    """Track id -> row of per-track arrays (appearance states, embeddings), vectorised.

    Ids are kept as a sorted array, so looking up k ids is one ``searchsorted``. Rows of
    released tracks are reused, so arrays sized by ``capacity`` follow the number of live
    tracks, not the number ever seen. ``capacity`` doubles when ``assign`` runs out of rows;
    owners then pad their arrays to it.
    """

    def __init__(self, capacity: int = 64):
        self.capacity = capacity
        self._ids = np.zeros(0, np.int64)  # (m,) sorted ids held
        self._rows = np.zeros(0, np.int64)  # (m,) their rows
        self._free = np.arange(capacity - 1, -1, -1, dtype=np.int64)  # stack, top at the end

    def __len__(self) -> int:
        return len(self._ids)

    def ids(self) -> np.ndarray:
        """(m,) int64 ids held, sorted."""
        return self._ids.copy()

    def find(self, track_ids: np.ndarray) -> np.ndarray:
        """(k,) ids -> (k,) int64 rows, -1 where the id is not held."""
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        if len(self._ids) == 0:
            return np.full(len(ids), -1, np.int64)
        pos = np.minimum(np.searchsorted(self._ids, ids), len(self._ids) - 1)
        return np.where(self._ids[pos] == ids, self._rows[pos], -1)

    def assign(self, track_ids: np.ndarray) -> np.ndarray:
        """(k,) ids -> (k,) rows; ids not held get free rows (ids must be unique)."""
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        rows = self.find(ids)
        new = np.flatnonzero(rows < 0)
        if len(new) > len(self._free):
            grown = max(2 * self.capacity, self.capacity + len(new) - len(self._free))
            self._free = np.concatenate(
                [np.arange(grown - 1, self.capacity - 1, -1, dtype=np.int64), self._free]
            )
            self.capacity = grown
        if len(new):
            rows[new] = self._free[len(self._free) - len(new) :][::-1]
            self._free = self._free[: len(self._free) - len(new)]
            self._ids = np.concatenate([self._ids, ids[new]])
            self._rows = np.concatenate([self._rows, rows[new]])
            order = np.argsort(self._ids, kind="stable")
            self._ids, self._rows = self._ids[order], self._rows[order]
        return rows

    def release(self, track_ids: np.ndarray) -> np.ndarray:
        """Forget ids (unknown ones are ignored); returns the (k',) rows freed."""
        rows = self.find(track_ids)
        rows = np.unique(rows[rows >= 0])
        if len(rows):
            keep = ~np.isin(self._rows, rows)
            self._ids, self._rows = self._ids[keep], self._rows[keep]
            self._free = np.concatenate([self._free, rows[::-1]])
        return rows
