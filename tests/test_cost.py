"""Cost matrices, the paper's gated fusion (hand-computed 2x3 cases) and the assignment."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from polycepta.structures import PolyceptaError
from polycepta.tracking.assignment import _solve_extended, linear_assignment
from polycepta.tracking.config import FusionConfig, fusion_from_dict
from polycepta.tracking.cost import (
    appearance_similarity,
    clear_by_motion,
    fuse_costs,
    iou_matrix,
    motion_cost,
)

BOXES_A = np.array([[0, 0, 10, 10], [0, 0, 20, 20]], dtype=float)
BOXES_B = np.array([[5, 0, 15, 10], [0, 0, 5, 5], [20, 20, 30, 30]], dtype=float)
IOU_AB = np.array([[1 / 3, 0.25, 0.0], [0.25, 25 / 400, 0.0]])


def test_iou_hand_values():
    np.testing.assert_allclose(iou_matrix(BOXES_A, BOXES_B), IOU_AB)


def test_iou_empty_and_degenerate():
    assert iou_matrix(np.zeros((0, 4)), BOXES_B).shape == (0, 3)
    assert iou_matrix(BOXES_A, np.zeros((0, 4))).shape == (2, 0)
    assert iou_matrix([[1, 1, 1, 1]], [[1, 1, 1, 1]])[0, 0] == 0.0


def test_motion_cost_and_score_fusion():
    np.testing.assert_allclose(motion_cost(BOXES_A, BOXES_B), 1 - IOU_AB)
    scores = np.array([0.5, 1.0, 0.9])
    np.testing.assert_allclose(motion_cost(BOXES_A, BOXES_B, scores), 1 - IOU_AB * scores)


box = st.tuples(st.floats(0, 100), st.floats(0, 100), st.floats(0.5, 50), st.floats(0.5, 50))


@settings(max_examples=60, deadline=None)
@given(st.lists(box, min_size=1, max_size=4), st.lists(box, min_size=1, max_size=4))
def test_iou_properties(a, b):
    a = np.array([[x, y, x + w, y + h] for x, y, w, h in a])
    b = np.array([[x, y, x + w, y + h] for x, y, w, h in b])
    iou = iou_matrix(a, b)
    assert np.all((iou >= 0) & (iou <= 1 + 1e-12))
    np.testing.assert_allclose(iou, iou_matrix(b, a).T)
    np.testing.assert_allclose(np.diag(iou_matrix(a, a)), 1.0)


def test_appearance_similarity_is_cosine():
    tracks = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    dets = np.array([[6.0, 8.0, 0.0], [0.0, 0.0, 2.0], [-4.0, 3.0, 0.0]])
    sim = appearance_similarity(tracks, dets)
    np.testing.assert_allclose(sim, [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], atol=1e-12)
    sim = appearance_similarity(np.array([[1.0, 1.0]]), np.array([[1.0, 0.0]]))
    assert sim[0, 0] == pytest.approx(np.sqrt(0.5))
    assert appearance_similarity(np.zeros((0, 5)), np.ones((2, 5))).shape == (0, 2)


# ---- the paper's fusion on a 2 x 3 example ---------------------------------------------------
# alpha 0.6, beta_p 0.2, beta_k 0.8:
#   C~_k = min(C_k, 0.8) / 0.8            = [[0.25, 1, 0.5], [1, 0, 0.75]]
#   C~_p = (1 - max(M_p, 0.2)) / 0.8      = [[0.125, 1, 0.5], [1, 0.25, 1]]
#   bi-modal 0.6 C~_k + 0.4 C~_p          = [[0.2, 1, 0.5], [1, 0.1, 0.85]]
FUSION = FusionConfig(alpha=0.6, beta_p=0.2, beta_k=0.8, motion_gate=False)
C_K = np.array([[0.2, 0.9, 0.4], [0.8, 0.0, 0.6]])
M_P = np.array([[0.9, 0.1, 0.6], [-0.5, 0.8, 0.2]])
NORM_K = np.array([[0.25, 1.0, 0.5], [1.0, 0.0, 0.75]])
NORM_P = np.array([[0.125, 1.0, 0.5], [1.0, 0.25, 1.0]])
BIMODAL = np.array([[0.2, 1.0, 0.5], [1.0, 0.1, 0.85]])
ALL_TRACKS, NO_TRACKS = np.ones(2, bool), np.zeros(2, bool)
ALL_DETS, NO_DETS = np.ones(3, bool), np.zeros(3, bool)


def test_fusion_bimodal():
    fused = fuse_costs(C_K, M_P, ALL_TRACKS, ALL_DETS, ALL_TRACKS, FUSION)
    np.testing.assert_allclose(fused, BIMODAL)


def test_fusion_trajectory_only_when_no_appearance():
    # Appearance is missing either on the detection side or on the track side.
    for det_valid, state in ((NO_DETS, ALL_TRACKS), (ALL_DETS, NO_TRACKS)):
        fused = fuse_costs(C_K, np.full((2, 3), np.nan), ALL_TRACKS, det_valid, state, FUSION)
        np.testing.assert_allclose(fused, NORM_K)


def test_fusion_appearance_only_when_no_motion():
    fused = fuse_costs(np.full((2, 3), np.nan), M_P, NO_TRACKS, ALL_DETS, ALL_TRACKS, FUSION)
    np.testing.assert_allclose(fused, NORM_P)


def test_fusion_neither_cue_is_forbidden():
    fused = fuse_costs(C_K, M_P, NO_TRACKS, NO_DETS, ALL_TRACKS, FUSION)
    assert np.all(np.isposinf(fused))


def test_fusion_mixed_availability_per_pair():
    # Track 0 has motion, track 1 has not; detection 1 has no valid crop.
    fused = fuse_costs(
        C_K, M_P, np.array([True, False]), np.array([True, False, True]), ALL_TRACKS, FUSION
    )
    expected = np.array([[0.2, 1.0, 0.5], [1.0, np.inf, 1.0]])
    np.testing.assert_allclose(fused, expected)
    # Motion availability can also be given per pair.
    motion_valid = np.array([[True, False, True], [True, True, False]])
    fused = fuse_costs(C_K, M_P, motion_valid, ALL_DETS, ALL_TRACKS, FUSION)
    np.testing.assert_allclose(fused, [[0.2, 1.0, 0.5], [1.0, 0.1, 1.0]])


def test_motion_gate_forbids_pairs_beyond_beta_k_unless_appearance_only():
    gated = FusionConfig(alpha=0.6, beta_p=0.2, beta_k=0.8, motion_gate=True)
    fused = fuse_costs(C_K, M_P, ALL_TRACKS, ALL_DETS, ALL_TRACKS, gated)
    expected = BIMODAL.copy()
    expected[0, 1] = expected[1, 0] = np.inf  # C_k 0.9 and 0.8 reach beta_k
    np.testing.assert_allclose(fused, expected)
    fused = fuse_costs(C_K, M_P, NO_TRACKS, ALL_DETS, ALL_TRACKS, gated)
    np.testing.assert_allclose(fused, NORM_P)


def test_fusion_config_rejects_bad_values():
    with pytest.raises(PolyceptaError):
        FusionConfig(beta_p=1.0)
    with pytest.raises(PolyceptaError):
        FusionConfig(beta_k=0.0)
    with pytest.raises(PolyceptaError):
        FusionConfig(alpha=1.5)


def test_a_retired_fusion_field_loads_at_its_old_default_and_is_refused_otherwise():
    # FusionConfig.center was measured and removed (docs/experiments.md); saved configs and
    # grids that name it at 0.0 (its default: the plain cosine) still load.
    assert fusion_from_dict({"center": 0.0, "alpha": 0.4}) == FusionConfig(alpha=0.4)
    with pytest.raises(PolyceptaError, match=r"center = 0\.5 is no longer supported"):
        fusion_from_dict({"center": 0.5})
    with pytest.raises(TypeError):
        FusionConfig(center=0.0)


# ---- assignment --------------------------------------------------------------------------------


def test_alpha_follows_the_frame_rate_in_log_scale():
    fusion = FusionConfig(alpha=0.5, alpha_high=0.9, frame_rates=[7, 28])
    assert fusion.frame_rates == (7.0, 28.0)
    # 14 fps is halfway between 7 and 28 in log scale.
    assert fusion.at_frame_rate(14).alpha == pytest.approx(0.7)
    assert fusion.at_frame_rate(14).alpha_high is None
    assert fusion.at_frame_rate(7).alpha == pytest.approx(0.5)
    assert fusion.at_frame_rate(2).alpha == pytest.approx(0.5)  # held below the low rate
    assert fusion.at_frame_rate(60).alpha == pytest.approx(0.9)  # and above the high one
    assert FusionConfig(alpha=0.2, alpha_high=None).at_frame_rate(30).alpha == 0.2
    defaults = FusionConfig()  # chosen for the shipped backbone: 0.3 up to 10 fps, 0.7 from 25
    assert defaults.at_frame_rate(7).alpha == 0.3 and defaults.at_frame_rate(30).alpha == 0.7
    with pytest.raises(PolyceptaError, match="low < high"):
        FusionConfig(frame_rates=(30, 7))
    with pytest.raises(PolyceptaError, match=r"\[0, 1\]"):
        FusionConfig(alpha_high=1.5)


def test_assignment_is_optimal_not_greedy():
    cost = np.array([[0.1, 0.2], [0.2, 0.9]])
    matches, u_tracks, u_dets = linear_assignment(cost, 1.0)
    np.testing.assert_array_equal(matches, [[0, 1], [1, 0]])
    assert len(u_tracks) == 0 and len(u_dets) == 0


def test_assignment_threshold_and_forbidden_pairs():
    cost = np.array([[0.1, 0.2, np.inf], [0.2, 0.9, np.inf]])
    matches, u_tracks, u_dets = linear_assignment(cost, 0.15)
    np.testing.assert_array_equal(matches, [[0, 0]])
    np.testing.assert_array_equal(u_tracks, [1])
    np.testing.assert_array_equal(u_dets, [1, 2])
    matches, _, u_dets = linear_assignment(np.full((2, 2), np.inf), 0.8)
    assert len(matches) == 0 and list(u_dets) == [0, 1]


def test_assignment_empty():
    for shape in ((0, 3), (2, 0), (0, 0)):
        matches, u_tracks, u_dets = linear_assignment(np.zeros(shape), 0.5)
        assert matches.shape == (0, 2)
        np.testing.assert_array_equal(u_tracks, np.arange(shape[0]))
        np.testing.assert_array_equal(u_dets, np.arange(shape[1]))


def _objective(cost, matches, threshold):
    m, n = cost.shape
    unmatched = m + n - 2 * len(matches)
    return cost[matches[:, 0], matches[:, 1]].sum() + threshold / 2 * unmatched


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 6), st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_assignment_matches_scipy_extension(m, n, seed):
    rng = np.random.default_rng(seed)
    cost = rng.uniform(0, 1, (m, n))
    threshold = 0.6
    matches, u_tracks, u_dets = linear_assignment(cost, threshold)
    assert np.all(cost[matches[:, 0], matches[:, 1]] <= threshold)
    assert len(matches) + len(u_tracks) == m and len(matches) + len(u_dets) == n
    row_to_col, _ = _solve_extended(cost, threshold)
    rows = np.flatnonzero(row_to_col >= 0)
    scipy_matches = np.stack([rows, row_to_col[rows]], axis=1)
    assert _objective(cost, matches, threshold) == pytest.approx(
        _objective(cost, scipy_matches, threshold)
    )


def test_clear_by_motion_needs_one_candidate_on_each_side():
    iou = np.array(
        [
            [0.8, 0.0, 0.0, 0.0],  # track 0: only detection 0, well overlapped -> clear
            [0.0, 0.6, 0.3, 0.0],  # track 1 touches detections 1 and 2 -> neither clear
            [0.0, 0.0, 0.0, 0.45],  # track 2: detection 3 below clear_iou 0.5 -> not clear
        ]
    )
    fresh = np.zeros(3, dtype=bool)
    assert clear_by_motion(iou, fresh, 0.5, 0.1).tolist() == [True, False, False, False]
    # A stale appearance asks for a crop even when the pair is clear.
    assert not clear_by_motion(iou, np.array([True, False, False]), 0.5, 0.1).any()
    # A second track near detection 0 (IoU 0.2 > apart_iou) makes it doubtful.
    crowded = np.vstack([iou, [0.2, 0.0, 0.0, 0.0]])
    assert not clear_by_motion(crowded, np.zeros(4, dtype=bool), 0.5, 0.1)[0]
    assert clear_by_motion(np.zeros((0, 2)), np.zeros(0, dtype=bool), 0.5, 0.1).tolist() == [
        False,
        False,
    ]
