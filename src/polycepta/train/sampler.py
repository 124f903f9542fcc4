"""Training batches (paper: Dataset Structure and Training Pipeline).

A batch is n distinct objects advanced in lock-step: each step gives every object's appearance
X_t and its next appearance X_{t+1}. Appearance states live in a table indexed by object (see
``loop.py``), so they carry over from step to step; an object that ends leaves its slot to an
object not yet used, which starts from the zero state.

Two samplers:
    LockstepSampler   objects from the whole training set (any sequence), as the paper's.
    CopresentSampler  the objects present in the same frame of the same sequence: the hard
                      negatives a tracker faces.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from polycepta.data.sequences import ObjectSequence, flat_offsets


@dataclass
class StepBatch:
    """One time step for n distinct objects.

    object_index: (n,) int64 index of each object in the sampler's object list.
    x: (n, d_f) float32 appearance X_t.  target: (n, d_f) float32 next appearance X_{t+gap}.
    x_rows, target_rows: (n,) int64 rows of X_t and X_{t+gap} in the flat order of all the
        sampler's appearances (object 0's, then object 1's, ...): where a trained backbone
        finds their crops.
    """

    object_index: np.ndarray
    x: np.ndarray
    target: np.ndarray
    x_rows: np.ndarray | None = None
    target_rows: np.ndarray | None = None


class _Flat:
    """All objects' embeddings in one (E, d_f) array with per-object offsets."""

    def __init__(self, objects: list[ObjectSequence]):
        if not objects:
            raise ValueError("no training objects: check the class and visibility filters")
        self.objects = objects
        self.lengths = np.array([len(o) for o in objects], dtype=np.int64)
        self.offsets = flat_offsets(objects)[:-1]
        self.embeddings = np.concatenate([o.embeddings for o in objects]).astype(np.float32)

    def batch(self, obj: np.ndarray, position: np.ndarray, gap: np.ndarray) -> StepBatch:
        """The step of objects ``obj`` (n,) at ``position`` (n,) with targets ``gap`` ahead."""
        x_rows = self.offsets[obj] + position
        target_rows = x_rows + gap
        return StepBatch(
            object_index=obj.copy(),
            x=self.embeddings[x_rows],
            target=self.embeddings[target_rows],
            x_rows=x_rows,
            target_rows=target_rows,
        )


class LockstepSampler:
    """n slots of distinct objects from anywhere in the training set, advanced together.

    ``max_gap`` > 1 draws, per object and step, a target k in 1..max_gap appearances ahead
    (as after a track was lost for k - 1 frames); 1 is the paper's next-appearance target.
    """

    def __init__(self, objects: list[ObjectSequence], batch_size: int = 32, max_gap: int = 1):
        if batch_size < 2:
            raise ValueError("a contrastive batch needs at least 2 objects")
        self.flat = _Flat(objects)
        self.batch_size = batch_size
        self.max_gap = max_gap

    def __len__(self) -> int:
        return len(self.flat.objects)

    def epoch(self, rng: np.random.Generator) -> Iterator[StepBatch]:
        flat = self.flat
        queue = list(rng.permutation(len(flat.objects)))[::-1]
        slots = np.array([queue.pop() for _ in range(min(self.batch_size, len(queue)))])
        cursor = np.zeros(len(slots), dtype=np.int64)
        while len(slots) >= 2:
            remaining = flat.lengths[slots] - 1 - cursor  # appearances ahead, >= 1
            gap = np.minimum(rng.integers(1, self.max_gap + 1, len(slots)), remaining)
            yield flat.batch(slots, cursor, gap)
            cursor += 1
            ended = np.flatnonzero(cursor + 1 >= flat.lengths[slots])
            keep = np.ones(len(slots), dtype=bool)
            for i in ended:  # refill ended slots with objects not used yet in this epoch
                if queue:
                    slots[i], cursor[i] = queue.pop(), 0
                else:
                    keep[i] = False
            slots, cursor = slots[keep], cursor[keep]


class CopresentSampler:
    """Frame by frame through each sequence: the batch is every object present in the frame
    that has a later appearance. Sequences come in random order when an rng is given."""

    def __init__(self, objects: list[ObjectSequence], max_gap: int = 1, max_batch: int = 256):
        self.flat = _Flat(objects)
        self.max_gap = max_gap
        self.max_batch = max_batch
        obj = np.repeat(np.arange(len(objects)), self.flat.lengths)
        position = np.concatenate([np.arange(n) for n in self.flat.lengths])
        frame = np.concatenate([o.frames for o in objects])
        scene_names = sorted({o.scene for o in objects})
        scene_of = {s: i for i, s in enumerate(scene_names)}
        scene = np.repeat([scene_of[o.scene] for o in objects], self.flat.lengths)
        has_next = position + 1 < self.flat.lengths[obj]
        order = np.lexsort((obj, frame, scene))
        order = order[has_next[order]]
        self._rows = (scene[order], frame[order], obj[order], position[order])
        keys = scene[order] * (1 << 32) + frame[order]
        self._groups = np.split(np.arange(len(order)), np.flatnonzero(np.diff(keys)) + 1)
        self._group_scene = np.array([scene[order][g[0]] for g in self._groups])

    def __len__(self) -> int:
        return len(self.flat.objects)

    def epoch(self, rng: np.random.Generator | None = None) -> Iterator[StepBatch]:
        scenes = np.unique(self._group_scene)
        if rng is not None:
            scenes = rng.permutation(scenes)
        _, _, obj_rows, pos_rows = self._rows
        for s in scenes:
            for g in np.flatnonzero(self._group_scene == s):
                rows = self._groups[g]
                if len(rows) < 2:
                    continue
                if len(rows) > self.max_batch:
                    chooser = rng if rng is not None else np.random.default_rng(0)
                    rows = np.sort(chooser.choice(rows, self.max_batch, replace=False))
                obj, pos = obj_rows[rows], pos_rows[rows]
                remaining = self.flat.lengths[obj] - 1 - pos
                if rng is not None and self.max_gap > 1:
                    gap = np.minimum(rng.integers(1, self.max_gap + 1, len(obj)), remaining)
                else:
                    gap = np.minimum(np.ones(len(obj), np.int64), remaining)
                yield self.flat.batch(obj, pos, gap)


def make_sampler(kind: str, objects: list[ObjectSequence], batch_size: int, max_gap: int):
    """The training sampler ``kind`` ("copresent" or "lockstep", TrainConfig.sampler) over
    ``objects``; both trainers (Polycepta and the ReID head) draw their batches from it."""
    if kind == "lockstep":
        return LockstepSampler(objects, batch_size=batch_size, max_gap=max_gap)
    return CopresentSampler(objects, max_gap=max_gap)
