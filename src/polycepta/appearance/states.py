"""The per-track appearance state bank: the state H and the last estimate X_hat of every live
track in one table, keyed by track id (paper: Integration into MOT Benchmarks; Polycepta is
updated like the Kalman filter, with the matched pairs of each frame).

Rows of removed tracks are recycled, so a stream that runs for hours keeps a bank whose size
follows the number of live tracks, not the number of tracks ever seen.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch

from polycepta.appearance.model import Polycepta
from polycepta.appearance.reading import DEFAULT_READ, READS
from polycepta.structures import TrackRows

_INITIAL_CAPACITY = 64


def _onnx_step(model: Polycepta):
    """The step as an onnxruntime session on NumPy arrays, or None where onnxruntime (or the
    export) is unavailable."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the legacy exporter's deprecation notices
            from polycepta.appearance.export import onnx_step_session

            session = onnx_step_session(model)
    except Exception:  # onnxruntime is optional: any failure falls back to TorchScript
        return None

    def step(x: np.ndarray, h: np.ndarray):
        return tuple(session.run(None, {"x": x, "h": h}))

    return step


def _on_arrays(step):
    """A torch step (tensors in and out) as a step on NumPy arrays."""

    def run(x: np.ndarray, h: np.ndarray):
        with torch.inference_mode():
            outputs = step(torch.from_numpy(x), torch.from_numpy(h))
        return tuple(o.numpy() for o in outputs)

    return run


def _scripted_step(model: Polycepta):
    """The TorchScript step_with_gate, or the eager one where scripting is unavailable."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # torch >= 2.9 deprecates jit
            return torch.jit.script(model).step_with_gate
    except Exception:  # TorchScript is optional: any failure falls back to eager mode
        return model.step_with_gate


class AppearanceStateBank:
    """Appearance states of live tracks. All methods take and return NumPy arrays.

    ``add`` starts tracks at H_0 = 0 with no estimate; ``update`` advances the given tracks by
    one Polycepta step with their new embeddings; ``predict`` reads their estimates. Updating or
    removing some tracks never changes another track's state.
    """

    def __init__(
        self,
        model: Polycepta,
        capacity: int = _INITIAL_CAPACITY,
        runtime: str = "auto",
        read: str = DEFAULT_READ,
    ):
        """runtime of the step: "auto" (onnxruntime when it is installed, else TorchScript),
        "onnx" (the step exported once per model into the user cache, 1-2 s, then read back
        in about 20 ms), "torchscript" (falls back to eager where scripting fails) or
        "eager". read: what :meth:`predict` gives a memory cell's tracks for a gap, one of
        :data:`READS`."""
        if read not in READS:
            raise ValueError(f"read must be one of {READS}, got {read!r}")
        self.read = read
        self.model = model.eval()
        self._step = self._make_step(runtime)
        self._initial_capacity = capacity
        self._clear()

    def _make_step(self, runtime: str):
        # The step is a few dozen small operators: TorchScript runs it ~1.5-2x faster than eager
        # at tracking batch sizes, onnxruntime 1.4x (n = 64: 5,200 steps/s) to 2.2x (n = 1)
        # faster again on one thread (bench/bench_states.py, docs/results.md); all agree to
        # 1e-5.
        if runtime not in ("auto", "onnx", "torchscript", "eager"):
            raise ValueError(f"unknown state-bank runtime {runtime!r}")
        if runtime in ("auto", "onnx"):
            step = _onnx_step(self.model)
            if step is not None:
                return step
            if runtime == "onnx":
                raise RuntimeError("onnxruntime is not available for the state bank")
        step = _scripted_step(self.model) if runtime == "torchscript" else self.model.step_with_gate
        return _on_arrays(step)

    def _clear(self) -> None:
        capacity, cfg = self._initial_capacity, self.model.config
        self._rows = TrackRows(capacity)
        # NumPy tables: row gathers and scatters stay on the calling thread (torch's index_put
        # waits for its second intra-op thread on a busy 2-core machine: 2.0 ms against 0.39 ms
        # for 18 tracks, docs/results.md).
        self._states = np.zeros((capacity, cfg.state_width), np.float32)  # (capacity, w)
        self._estimates = np.zeros((capacity, cfg.d_feature), np.float32)  # (capacity, d_f)
        self._has_estimate = np.zeros(capacity, dtype=bool)
        self._gate = np.full(capacity, np.nan)  # mean U of the last update, for diagnostics
        self._memory_gate = np.full(capacity, np.nan)  # memory gate g of the last update
        self._agreement = np.full(capacity, np.nan)  # cos(X_t, M_{t-1}) the gate read then

    def __len__(self) -> int:
        return len(self._rows)

    def __contains__(self, track_id: int) -> bool:
        return bool(self._rows.find(np.array([track_id]))[0] >= 0)

    def holds(self, track_ids: np.ndarray) -> np.ndarray:
        """(k,) bool: which of the ids have a state."""
        return self._rows.find(track_ids) >= 0

    @property
    def capacity(self) -> int:
        return self._states.shape[0]

    def track_ids(self) -> np.ndarray:
        """(m,) int64 ids of the tracks held, sorted."""
        return self._rows.ids()

    def _held_rows(self, track_ids: np.ndarray) -> np.ndarray:
        rows = self._rows.find(track_ids)
        if (rows < 0).any():
            missing = np.asarray(track_ids).reshape(-1)[rows < 0][0]
            raise KeyError(f"track {int(missing)} is not in the appearance state bank")
        return rows

    def _fit(self) -> None:
        """Pad the per-row arrays to the row store's capacity after it grew."""
        extra = self._rows.capacity - self.capacity
        if extra > 0:
            self._states = np.pad(self._states, ((0, extra), (0, 0)))
            self._estimates = np.pad(self._estimates, ((0, extra), (0, 0)))
            self._has_estimate = np.concatenate([self._has_estimate, np.zeros(extra, bool)])
            self._gate = np.concatenate([self._gate, np.full(extra, np.nan)])
            self._memory_gate = np.concatenate([self._memory_gate, np.full(extra, np.nan)])
            self._agreement = np.concatenate([self._agreement, np.full(extra, np.nan)])

    def add(self, track_ids: np.ndarray) -> None:
        """Start tracks (k,) at the zero state; an id already held is an error."""
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        if len(np.unique(ids)) != len(ids) or self.holds(ids).any():
            raise ValueError("track ids to add must be new and unique")
        rows = self._rows.assign(ids)
        self._fit()
        self._states[rows] = 0.0
        self._estimates[rows] = 0.0
        self._has_estimate[rows] = False
        self._gate[rows] = np.nan
        self._memory_gate[rows] = np.nan
        self._agreement[rows] = np.nan

    @property
    def reads_context(self) -> bool:
        """Whether the cell's memory gate reads the observations' context."""
        return bool(self.model.gate_from_context)

    def update(
        self, track_ids: np.ndarray, embeddings: np.ndarray, context: np.ndarray | None = None
    ) -> None:
        """One Polycepta step for tracks (k,) with their new embeddings (k, d_f) and, for a
        context gate, the features of each observation's context (k, CONTEXT_WIDTH)
        (:func:`polycepta.tracking.observation.gate_features`; None: a clean observation)."""
        rows = self._held_rows(track_ids)
        if len(rows) == 0:
            return
        if len(np.unique(rows)) != len(rows):
            raise ValueError("each track can be updated once per step")
        x = np.ascontiguousarray(embeddings, dtype=np.float32).reshape(len(rows), -1)  # (k, d_f)
        state = self._states[rows]  # (k, w), a copy
        if self.reads_context:  # the step reads the context from the row's last columns
            width = self.model.d_context
            state[:, -width:] = 0.0 if context is None else np.reshape(context, (len(rows), width))
        x_hat, h, u = self._step(x, state)
        self._states[rows] = h
        self._estimates[rows] = x_hat
        self._has_estimate[rows] = True
        d_s = self.model.config.d_state
        self._gate[rows] = u[:, :d_s].mean(axis=-1)
        if u.shape[1] > d_s:
            self._memory_gate[rows] = u[:, d_s]
            self._agreement[rows] = _cosine(x, state[:, self._memory_columns])

    def predict(
        self, track_ids: np.ndarray, gaps: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Expected appearances: (x_hat (k, d_f) float32, has_estimate (k,) bool).

        ``gaps`` (k,): frames since each track's last update. The memory cell then gives its
        memory M (``read="memory"``) or reads it for that gap (``"readout"``,
        :meth:`Polycepta.read_memory`; both ours); without gaps, or for the paper's cell, the
        estimate is the last step's (the next frame's)."""
        rows = self._held_rows(track_ids)
        x_hat = self._estimates[rows]  # (k, d_f), a copy
        if gaps is not None and self.model.use_memory and self.read == "memory":
            return self._states[rows, self._memory_columns], self._has_estimate[rows].copy()
        if gaps is not None and self.model.use_memory:
            memory = torch.from_numpy(self._states[rows, self._memory_columns])
            gap = torch.as_tensor(np.asarray(gaps, dtype=np.float32).reshape(len(rows)))
            with torch.inference_mode():
                x_hat = self.model.read_memory(torch.from_numpy(x_hat), memory, gap).numpy()
        return x_hat, self._has_estimate[rows].copy()

    @property
    def _memory_columns(self) -> slice:
        """The memory M's columns of a state row (a context gate's context follows them)."""
        d_s = self.model.d_state
        return slice(d_s, d_s + self.model.config.d_feature)

    def states(self, track_ids: np.ndarray) -> np.ndarray:
        """Appearance states, (k, w) float32: H (d_s), then the memory M (d_f) if any, then
        the context of the last update for a context gate."""
        return self._states[self._held_rows(track_ids)]

    def last_update_gate(self, track_ids: np.ndarray) -> np.ndarray:
        """Mean update gate U of each track's last update, (k,) float64 (NaN before one)."""
        return self._gate[self._held_rows(track_ids)].copy()

    def last_memory_gate(self, track_ids: np.ndarray) -> np.ndarray:
        """Memory gate g of each track's last update, (k,) float64 (NaN before one, or
        always for the paper's cell, which has no memory)."""
        return self._memory_gate[self._held_rows(track_ids)].copy()

    def last_agreement(self, track_ids: np.ndarray) -> np.ndarray:
        """The agreement cos(X_t, M_{t-1}) the memory gate read at each track's last update,
        (k,) float64 (0 for an empty memory, as the cell's; NaN as for last_memory_gate)."""
        return self._agreement[self._held_rows(track_ids)].copy()

    def remove(self, track_ids: np.ndarray) -> None:
        """Drop tracks (k,); ids not held are ignored (a removed track may already be gone)."""
        self._has_estimate[self._rows.release(track_ids)] = False

    def reset(self) -> None:
        """Forget every track (the compiled step is kept)."""
        self._clear()


def _cosine(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(k,) cos of rows (k, d) float32 as the cell's gate reads it (norms floored at 1e-12);
    row-wise products (einsum), 4 times faster than norms of float64 copies: this runs on
    every update, for the diagnostics alone."""
    xm, xx, mm = (np.einsum("ij,ij->i", a, b) for a, b in ((x, m), (x, x), (m, m)))
    return xm / (np.sqrt(np.maximum(xx, 1e-24)) * np.sqrt(np.maximum(mm, 1e-24)))
