"""Embeddings of every ground-truth (and optionally detection) box of a sequence, computed once.

One ``.npz`` file per (sequence, weights, crop size) in the cache dir (default
``<user cache dir>/embeddings``). Row ``i`` of a source's arrays is row ``i`` of the sequence's
``gt`` (or ``det``) :class:`~polycepta.structures.BoxTable`; :meth:`EmbeddingTable.lookup` finds
ground-truth rows by ``(frame, track_id)``.

The file records what its embeddings depend on: the weights fingerprint, the full crop config,
the sequence name and absolute root, and per source a sha1 of the box table's contents (frame,
id, box, visibility; taken from the parsed table rather than ``gt.txt``'s bytes, so it works for
every input format and ignores edits that change no box). A mismatch makes the file (or that
source) stale: it is recomputed, or raises :class:`StaleCacheError` with ``strict=True``.
The images are not fingerprinted (hashing every frame would cost about as much as decoding it):
after replacing a sequence's images, rebuild.

Progress is saved atomically (temporary file + ``os.replace``) every ``chunk_frames`` frames
and when the run stops early (an error or Ctrl-C), so a rerun computes only the rows not yet
done. Embeddings are stored as float32: exact, and about 20 MB for MOT16-09's 8,830 gt rows.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from polycepta.embedding.embedder import Embedder
from polycepta.embedding.tables import CachedEmbeddings, EmbeddingTable
from polycepta.embedding.weights import user_cache_dir
from polycepta.io import frames as frames_io
from polycepta.io.files import atomic_write
from polycepta.structures import BoxTable, PolyceptaError, Sequence

CACHE_FORMAT_VERSION = 1
# Rows lost to an interrupt are at most this many frames of work (a few seconds on CPU);
# each save rewrites the whole file, so much smaller chunks would cost more writing than work.
DEFAULT_CHUNK_FRAMES = 50
_HASH_CHARS = 12  # of sha digests in file names: enough to keep settings apart

ImageReader = Callable[[Path], np.ndarray]  # path -> (H, W, 3) uint8 RGB


class CacheError(PolyceptaError):
    """An embedding cache file cannot be used as it is."""


class StaleCacheError(CacheError):
    """The cache file was made with other settings or other boxes."""


class CorruptCacheError(CacheError):
    """The cache file cannot be read (truncated or damaged)."""


def table_sha1(table: BoxTable) -> str:
    """sha1 of a box table's frame, track_id, box and visibility arrays."""
    digest = hashlib.sha1()
    for array, dtype in (
        (table.frame, np.int64),
        (table.track_id, np.int64),
        (table.box, np.float64),
        (table.visibility, np.float64),
    ):
        digest.update(np.ascontiguousarray(array, dtype=dtype).tobytes())
    return digest.hexdigest()


def _settings(sequence: Sequence, embedder: Embedder) -> dict:
    """What every embedding in the file depends on, besides the boxes."""
    return {
        "format": CACHE_FORMAT_VERSION,
        "fingerprint": embedder.fingerprint,
        "crop": dataclasses.asdict(embedder.crop),
        "dim": int(embedder.dim),
        "sequence": sequence.info.name,
        "root": str(Path(sequence.root).resolve()),
    }


def cache_path(sequence: Sequence, embedder: Embedder, cache_dir: Path | None = None) -> Path:
    """The cache file of a sequence for an embedder's weights and crop size."""
    folder = Path(cache_dir) if cache_dir is not None else user_cache_dir() / "embeddings"
    root = str(Path(sequence.root).resolve())
    root_hash = hashlib.sha1(root.encode()).hexdigest()[:_HASH_CHARS]
    crop = embedder.crop
    safe_name = "".join(c if c.isalnum() or c in "-_." else "_" for c in sequence.info.name)
    return folder / (
        f"{safe_name}_{root_hash}_{embedder.fingerprint[:_HASH_CHARS]}_"
        f"{crop.height}x{crop.width}.npz"
    )


@dataclass
class _SourceState:
    table: BoxTable
    embedding: np.ndarray  # (N, d_f) float32
    valid: np.ndarray  # (N,) bool
    done: np.ndarray  # (N,) bool, row computed

    @classmethod
    def fresh(cls, table: BoxTable, dim: int) -> _SourceState:
        n = len(table)
        return cls(table, np.zeros((n, dim), np.float32), np.zeros(n, bool), np.zeros(n, bool))

    def result(self) -> EmbeddingTable:
        t = self.table
        return EmbeddingTable(t.frame, t.track_id, t.box, t.visibility, self.embedding, self.valid)


def _read_file(path: Path) -> tuple[dict, dict[str, dict[str, np.ndarray]]]:
    """(meta, {source: {"embedding", "valid", "done"}}) of a cache file, fully read."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {
                source: {key: data[f"{source}_{key}"] for key in ("embedding", "valid", "done")}
                for source in meta["sources"]
            }
        for source, info in meta["sources"].items():
            rows = info["rows"]
            a = arrays[source]
            shapes = (a["embedding"].shape, a["valid"].shape, a["done"].shape)
            if shapes != ((rows, meta["dim"]), (rows,), (rows,)):
                raise ValueError(f"{source} arrays do not have {rows} rows")
    except Exception as exc:  # zip, npy, json and key errors all mean "damaged file"
        raise CorruptCacheError(
            f"cache file {path} is truncated/corrupt ({type(exc).__name__}: {exc}); "
            "delete it or pass --rebuild"
        ) from exc
    return meta, arrays


def _write_file(path: Path, settings: dict, states: dict[str, _SourceState]) -> None:
    meta = {
        **settings,
        "sources": {
            source: {"rows": len(state.table), "table_sha1": table_sha1(state.table)}
            for source, state in states.items()
        },
    }
    arrays = {"meta": np.array(json.dumps(meta))}
    for source, state in states.items():
        arrays[f"{source}_embedding"] = state.embedding
        arrays[f"{source}_valid"] = state.valid
        arrays[f"{source}_done"] = state.done
    try:
        with atomic_write(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
    except OSError as exc:
        raise CacheError(f"cannot write embedding cache {path}: {exc}") from exc


def _requested_tables(sequence: Sequence, include_det: bool) -> dict[str, BoxTable]:
    tables = {"gt": sequence.gt, "det": sequence.det if include_det else None}
    tables = {source: table for source, table in tables.items() if table is not None}
    if not tables:
        wanted = "ground truth or detections" if include_det else "ground truth"
        raise PolyceptaError(f"sequence {sequence.info.name} has no {wanted} to embed")
    return tables


def _all_tables(sequence: Sequence) -> dict[str, BoxTable]:
    return {s: t for s, t in (("gt", sequence.gt), ("det", sequence.det)) if t is not None}


def _restore(
    path: Path, settings: dict, sequence: Sequence, strict: bool
) -> tuple[dict[str, _SourceState], bool]:
    """The usable part of an existing file (sources whose settings and boxes still match), and
    whether the whole file was usable."""
    try:
        meta, arrays = _read_file(path)
    except CorruptCacheError as exc:
        if strict:
            raise
        warnings.warn(f"{exc}; rebuilding it", stacklevel=3)
        return {}, False
    changed = [key for key, value in settings.items() if meta.get(key) != value]
    if changed:
        message = f"cache file {path} was made with other {', '.join(changed)}"
        if strict:
            raise StaleCacheError(f"{message}; pass --rebuild to recompute it")
        warnings.warn(f"{message}; recomputing it", stacklevel=3)
        return {}, False
    states, intact = {}, True
    tables = _all_tables(sequence)
    for source, info in meta["sources"].items():
        table = tables.get(source)
        if table is None:
            intact = False  # the sequence lost this source: drop it from the file
            continue
        if info["rows"] != len(table) or info["table_sha1"] != table_sha1(table):
            message = f"cache file {path}: the {source} boxes of {sequence.info.name} changed"
            if strict:
                raise StaleCacheError(f"{message}; pass --rebuild to recompute them")
            warnings.warn(f"{message}; recomputing them", stacklevel=3)
            intact = False
            continue
        a = arrays[source]
        states[source] = _SourceState(table, a["embedding"], a["valid"], a["done"])
    return states, intact


def build_cache(
    sequence: Sequence,
    embedder: Embedder,
    cache_dir: Path | None = None,
    include_det: bool = False,
    progress: bool = True,
    *,
    rebuild: bool = False,
    strict: bool = False,
    chunk_frames: int = DEFAULT_CHUNK_FRAMES,
    read_image: ImageReader | None = None,
) -> CachedEmbeddings:
    """Embed every gt (and with ``include_det`` every det) box of a sequence, reusing the cache.

    Only rows not yet in the cache file are computed; each frame's image is decoded once and
    all its missing boxes go through the embedder as one batch.

    Args:
        sequence: the sequence (``info.image_path`` must name its frames).
        embedder: any :class:`~polycepta.embedding.embedder.Embedder`.
        cache_dir: folder of cache files (default ``<user cache dir>/embeddings``).
        include_det: also embed the detections.
        progress: show a tqdm bar over the frames to compute.
        rebuild: ignore an existing file and compute everything.
        strict: a stale or corrupt file raises instead of being recomputed.
        chunk_frames: save progress every this many frames.
        read_image: path -> (H, W, 3) uint8 RGB (default ``polycepta.io.frames.read_image``).
    Raises:
        StaleCacheError, CorruptCacheError: with ``strict``.
        CacheError: the cache file cannot be written.
    """
    requested = _requested_tables(sequence, include_det)
    settings = _settings(sequence, embedder)
    path = cache_path(sequence, embedder, cache_dir)
    states, intact = {}, False
    if path.exists() and not rebuild:
        states, intact = _restore(path, settings, sequence, strict)
    for source, table in requested.items():
        if source not in states:
            states[source] = _SourceState.fresh(table, embedder.dim)
    pending = [states[s].table.frame[~states[s].done] for s in requested]
    frames = np.unique(np.concatenate(pending))
    if len(frames) and read_image is None:
        # Before any crop is cached: a folder numbered otherwise than seqinfo.ini would
        # store the embeddings of other frames, and the cache would keep them.
        frames_io.check_images(sequence.info, allow_extra=True)
    if len(frames) or not intact:
        _compute(
            sequence,
            embedder,
            states,
            list(requested),
            frames,
            read_image or frames_io.read_image,
            _Checkpoint(path, settings, chunk_frames),
            progress,
        )
    return CachedEmbeddings(
        path=path,
        gt=states["gt"].result() if "gt" in requested else None,
        det=states["det"].result() if "det" in requested else None,
        meta=settings,
    )


@dataclass(frozen=True)
class _Checkpoint:
    """Where and how often :func:`_compute` saves its progress."""

    path: Path
    settings: dict
    every_frames: int

    def save(self, states: dict[str, _SourceState]) -> None:
        _write_file(self.path, self.settings, states)


def _compute(
    sequence: Sequence,
    embedder: Embedder,
    states: dict[str, _SourceState],
    sources: list[str],
    frames: np.ndarray,
    read_image: ImageReader,
    checkpoint: _Checkpoint,
    progress: bool,
) -> None:
    """Fill the rows not done of ``sources`` frame by frame, saving progress as it goes."""
    unsaved = True  # a new or reset file is written even when no frame needs work
    try:
        with tqdm(
            frames, desc=f"embedding {sequence.info.name}", unit="frame", disable=not progress
        ) as bar:
            for count, frame in enumerate(bar, start=1):
                _compute_frame(sequence, embedder, states, sources, int(frame), read_image)
                unsaved = True
                if count % checkpoint.every_frames == 0:
                    checkpoint.save(states)
                    unsaved = False
    finally:
        if unsaved:
            checkpoint.save(states)


def _compute_frame(
    sequence: Sequence,
    embedder: Embedder,
    states: dict[str, _SourceState],
    sources: list[str],
    frame: int,
    read_image: ImageReader,
) -> None:
    """One decoded image, one embedder batch with the frame's missing rows of every source."""
    rows = {}
    for source in sources:
        state = states[source]
        at = state.table.rows_at(frame)
        rows[source] = at[~state.done[at]]
    boxes = np.concatenate([states[s].table.box[rows[s]] for s in sources])
    embedding, valid = embedder(read_image(sequence.info.image_path(frame)), boxes)
    start = 0
    for source in sources:
        state, index = states[source], rows[source]
        stop = start + len(index)
        state.embedding[index] = embedding[start:stop]
        state.valid[index] = valid[start:stop]
        # Set last: a row interrupted before this line is simply computed again next time.
        state.done[index] = True
        start = stop


def load_cache(
    sequence: Sequence,
    embedder: Embedder,
    cache_dir: Path | None = None,
    include_det: bool = False,
) -> CachedEmbeddings:
    """The complete cached embeddings of a sequence, without computing anything.

    Raises:
        CacheError: no cache file, or it misses rows (run :func:`build_cache` to finish it).
        StaleCacheError: made with other settings or boxes.
        CorruptCacheError: the file cannot be read.
    """
    path = cache_path(sequence, embedder, cache_dir)
    if not path.exists():
        raise CacheError(f"no embedding cache for {sequence.info.name} at {path}; build it first")
    requested = _requested_tables(sequence, include_det)
    states, _ = _restore(path, _settings(sequence, embedder), sequence, strict=True)
    for source in requested:
        if source not in states or not states[source].done.all():
            raise CacheError(
                f"embedding cache {path} is incomplete for {source}; run build_cache to finish it"
            )
    return CachedEmbeddings(
        path=path,
        gt=states["gt"].result() if "gt" in requested else None,
        det=states["det"].result() if "det" in requested else None,
        meta=_settings(sequence, embedder),
    )
