"""The state-bank part of the efficiency table: the bank operations the tracker makes,
recorded with their time, replayed on a fresh bank, and the bare step on the same batches."""

from __future__ import annotations

import time
import warnings

import numpy as np
import torch

from polycepta.appearance.export import script_step
from polycepta.appearance.model import Polycepta
from polycepta.appearance.states import AppearanceStateBank
from polycepta.profiling.timing import time_frames


class RecordingBank:
    """An :class:`AppearanceStateBank` that logs the operations of each frame and the seconds
    spent inside them, so that they can be replayed and subtracted from the tracker's time."""

    def __init__(self, bank: AppearanceStateBank):
        self.bank = bank
        self.frames: list[list[tuple[str, tuple]]] = []
        self.seconds: list[float] = []

    def next_frame(self) -> None:
        self.frames.append([])
        self.seconds.append(0.0)

    def _call(self, name: str, *args):
        start = time.perf_counter()
        result = getattr(self.bank, name)(*args)
        self.seconds[-1] += time.perf_counter() - start
        self.frames[-1].append(
            (name, tuple(None if a is None else np.array(a, copy=True) for a in args))
        )
        return result

    def add(self, track_ids):
        return self._call("add", track_ids)

    def update(self, track_ids, embeddings):
        return self._call("update", track_ids, embeddings)

    def predict(self, track_ids, gaps=None):
        return self._call("predict", track_ids, gaps)

    def remove(self, track_ids):
        return self._call("remove", track_ids)

    def reset(self) -> None:
        self.bank.reset()

    def last_update_gate(self, track_ids):
        return self.bank.last_update_gate(track_ids)

    def last_memory_gate(self, track_ids):
        return self.bank.last_memory_gate(track_ids)

    def __contains__(self, track_id) -> bool:
        return track_id in self.bank

    def holds(self, track_ids):
        return self.bank.holds(track_ids)


def state_pairs(bank: AppearanceStateBank, ops: list[tuple[str, tuple]]) -> list[tuple]:
    """(x (k, d_f), h (k, d_s)) of each update among ``ops``, h the bank's states before the
    frame (zero for a track added in it); each track is updated at most once per frame."""
    pairs = []
    for name, args in ops:
        if name != "update":
            continue
        ids, emb = args
        held = np.array([int(i) in bank for i in ids], dtype=bool)
        h = np.zeros((len(ids), bank.model.config.state_width), np.float32)
        if held.any():
            h[held] = bank.states(ids[held])
        pairs.append((torch.from_numpy(np.ascontiguousarray(emb, np.float32)), torch.from_numpy(h)))
    return pairs


def evolve_states(model: Polycepta, recording: RecordingBank) -> dict[str, np.ndarray]:
    """The recorded bank operations replayed on a fresh bank; then the bare step on the same
    (x, h) of every update, eager and TorchScript. -> {name: seconds (F,)}."""
    bank = AppearanceStateBank(model)
    n = len(recording.frames)
    pairs: list[list[tuple]] = [[] for _ in range(n)]

    def prepare(i: int) -> None:
        pairs[i] = state_pairs(bank, recording.frames[i])

    def replay(i: int) -> None:
        for name, args in recording.frames[i]:
            getattr(bank, name)(*args)

    seconds = {"bank": time_frames(n, replay, prepare=prepare)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit's notice
        scripted = torch.jit.freeze(script_step(model))
    for name, step in (("step-eager", model.step), ("step-torchscript", scripted)):

        def work(i: int, step=step) -> None:
            with torch.inference_mode():
                for x, h in pairs[i]:
                    step(x, h)

        seconds[name] = time_frames(n, work)
    return seconds


def update_ids(ops: list[tuple[str, tuple]]) -> list[np.ndarray]:
    """Track ids (k,) of each ``update`` among a frame's recorded bank operations."""
    return [args[0] for name, args in ops if name == "update"]
