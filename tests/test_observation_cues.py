"""The observation context and the hand-made appearance baselines (reid cue modes)."""

from __future__ import annotations

import numpy as np
import pytest

from polycepta.tracking.config import ReidConfig
from polycepta.tracking.cues import ReidCue
from polycepta.tracking.gallery import Gallery
from polycepta.tracking.observation import (
    GATE_FEATURES,
    coverage_by_others,
    gate_features,
    observation_context,
)

DIM = 4


class _Fixed:
    """An embedder whose embeddings are given by the test (one row per box)."""

    needs_image = False
    dim = DIM

    def __init__(self):
        self.next = np.zeros((0, DIM), np.float32)

    def __call__(self, image, boxes):
        return self.next, np.ones(len(boxes), dtype=bool)


def _unit(i: int) -> np.ndarray:
    v = np.zeros(DIM, np.float32)
    v[i] = 1.0
    return v


def test_coverage_counts_the_largest_cover_and_the_ones_in_front():
    boxes = np.array(
        [
            [0, 0, 10, 10],  # A
            [5, 0, 15, 10],  # B: half of A, same bottom edge (not in front)
            [0, 7, 10, 20],  # C: A's bottom 30 %, bottom edge lower (in front of A)
        ],
        float,
    )
    coverage, in_front = coverage_by_others(boxes, np.array([0, 2]))
    np.testing.assert_allclose(coverage, [0.5, 30 / 130])  # C: A covers 3 of its 13 rows
    np.testing.assert_allclose(in_front, [0.3, 0.0])  # nothing stands in front of C


def test_context_of_an_observation_by_hand():
    boxes = np.array([[0, 0, 10, 10], [100, 100, 110, 130]], float)
    scores = np.array([0.8, 0.9])
    track = np.array([[0, 0, 10, 20]], float)  # twice as tall: aspect 0.5 against 1
    ctx = observation_context(boxes, scores, np.array([0]), track, np.array([0.5]), 0.6)
    np.testing.assert_allclose(ctx.score, [0.8])
    np.testing.assert_allclose(ctx.trust, [0.5])  # (0.8 - 0.6) / (1 - 0.6)
    np.testing.assert_allclose(ctx.height_ratio, [0.5])
    np.testing.assert_allclose(ctx.aspect_ratio, [2.0])
    np.testing.assert_allclose(ctx.motion_iou, [0.5])
    np.testing.assert_allclose([ctx.coverage[0], ctx.in_front[0]], [0.0, 0.0])
    features = gate_features(ctx, 1)
    assert features.shape == (1, len(GATE_FEATURES))
    np.testing.assert_allclose(
        features[0], [0.2, 0, 0, np.log(2), np.log(2), 0.5, np.log1p(0.5)], rtol=1e-6
    )
    np.testing.assert_array_equal(gate_features(None, 3), np.zeros((3, len(GATE_FEATURES))))
    assert len(ctx.subset(np.array([False]))) == 0


def _cue(mode: str, momentum: float = 0.9) -> tuple[ReidCue, _Fixed]:
    embedder = _Fixed()
    return ReidCue(embedder, ReidConfig(mode=mode, momentum=momentum), dim=DIM), embedder


def _context(score: float, thresh: float = 0.6):
    boxes = np.array([[0, 0, 10, 10]], float)
    return observation_context(boxes, np.array([score]), np.array([0]), boxes, np.zeros(1), thresh)


@pytest.mark.parametrize("score, momentum", [(0.8, 0.95), (1.0, 0.9), (0.6, 1.0)])
def test_deep_oc_sort_average_weighs_the_old_feature_by_the_score(score, momentum):
    cue, _ = _cue("adaptive", momentum=0.9)
    cue.on_new([1], _unit(0)[None])
    cue.on_matched([1], _unit(1)[None], context=_context(score))
    got, _ = cue.track_appearance([1])
    want = momentum * _unit(0) + (1 - momentum) * _unit(1)  # a = 0.9 + 0.1 (1 - trust)
    np.testing.assert_allclose(got[0], want / np.linalg.norm(want), rtol=1e-6)


def test_adaptive_without_context_is_the_fixed_average():
    adaptive, _ = _cue("adaptive")
    ema, _ = _cue("ema")
    for cue in (adaptive, ema):
        cue.on_new([1], _unit(0)[None])
        cue.on_matched([1], _unit(2)[None])
    np.testing.assert_array_equal(adaptive.track_appearance([1])[0], ema.track_appearance([1])[0])


def test_last_mode_keeps_the_last_embedding():
    cue, _ = _cue("last")
    cue.on_new([3], _unit(0)[None])
    cue.on_matched([3], 2 * _unit(1)[None])
    np.testing.assert_array_equal(cue.track_appearance([3])[0][0], _unit(1))


def test_gallery_similarity_is_the_nearest_member_pair_by_pair():
    """DeepSORT's distance: each pair takes its own nearest member, so one track may be
    compared with e0 for one detection and with e1 for another (by hand: cosines of
    unit members with a = (0.8, 0.6, 0, 0) and b = (0, 0.6, 0.8, 0))."""
    cue, _ = _cue("gallery")
    cue.on_new([7], _unit(0)[None])  # track 7 was seen as e0, e1, e2
    cue.on_matched([7], _unit(1)[None])
    cue.on_matched([7], _unit(2)[None])
    cue.on_new([5], _unit(3)[None])  # track 5 only as e3
    dets = np.array([[0.8, 0.6, 0, 0], [0, 0.6, 0.8, 0], [0, 0, 0, 0]], np.float32)
    sim, exists = cue.similarity([7, 5, 8], dets)
    # a: max(0.8, 0.6, 0) = 0.8 via e0; b: max(0, 0.6, 0.8) = 0.8 via e2; zero row: 0.
    np.testing.assert_allclose(sim, [[0.8, 0.8, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert exists.tolist() == [True, True, False]
    # A track's single expected embedding (its latest, e2) would give a only 0.
    assert cue.track_appearance([7])[0][0] @ dets[0] == 0.0
    cue.on_removed([7])
    cue.on_new([9], _unit(3)[None])  # reuses the row: its gallery starts empty
    np.testing.assert_allclose(cue.similarity([9], dets)[0], [[0.0, 0.0, 0.0]])


def test_other_modes_compare_with_the_expected_embedding():
    cue, _ = _cue("ema", momentum=0.5)
    cue.on_new([1], _unit(0)[None])
    cue.on_matched([1], _unit(1)[None])  # (e0 + e1) / sqrt 2
    sim, exists = cue.similarity([1], np.array([[1, 0, 0, 0], [0, 0, 3, 0]], np.float32))
    np.testing.assert_allclose(sim, [[np.sqrt(0.5), 0.0]], rtol=1e-6)
    assert exists.tolist() == [True]


def test_gallery_forgets_beyond_its_budget():
    gallery = Gallery(DIM, budget=2, capacity=1)
    rows = np.array([0])
    for i, fresh in ((0, True), (1, False), (2, False)):
        gallery.append(rows, _unit(i)[None], fresh=np.array([fresh]))
    # e0 fell out: a detection like e0 finds only e1 and e2 (0.2 / |d|, the larger).
    det = np.array([[1.0, 0.2, 0.1, 0.0]], np.float32)
    np.testing.assert_allclose(gallery.similarity(rows, det), [[0.2 / np.linalg.norm(det)]])
