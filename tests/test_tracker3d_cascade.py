"""The 3D tracker's association options of issue #17 (2026-12-18): gates that grow with the
frames since a track's last match or with its speed, the first stage in order of track age, a
looser second round for lost tracks, and a velocity prior at birth."""

from __future__ import annotations

import numpy as np
import pytest

from polycepta.structures import PolyceptaError
from polycepta.tracking3d.association3d import age_levels, birth_velocity, gate_reach
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.tracker3d import Frame3D, Tracker3D

NONE = Frame3D(np.zeros((0, 7)), np.zeros(0))


def cars(*xs: float) -> np.ndarray:
    return np.array([[x, 1.6, 20.0, 4.0, 1.7, 1.5, 0.0] for x in xs]).reshape(-1, 7)


def see(tracker: Tracker3D, *xs: float, score: float = 5.0):
    return tracker.update(Frame3D(cars(*xs), np.full(len(xs), score)))


def ids_after_gap(config: Tracker3DConfig, jump: float, gap: int = 3) -> list[int]:
    """A parked car seen 4 frames, missed ``gap`` frames, then seen ``jump`` metres away."""
    tracker = Tracker3D(config)
    for _ in range(4):
        see(tracker, 0.0)
    for _ in range(gap):
        tracker.update(NONE)
    return see(tracker, jump).track_id.tolist()


def test_gate_reach_grows_with_misses_and_speed_up_to_the_cap():
    config = Tracker3DConfig(dist_gate=2.0, dist_gate_per_miss=0.5, dist_gate_per_speed=1.0)
    mean = np.zeros((3, 10))
    mean[2, 7] = 1.0  # 1 m per frame
    reach = gate_reach(config, mean, np.array([0, 2, 0]))
    np.testing.assert_allclose(reach, [1.0, 1.5, 1.5])
    capped = gate_reach(config, mean, np.array([0, 40, 0]))
    assert capped[1] == pytest.approx(config.dist_gate_max / 2.0)
    iou = Tracker3DConfig(cost="iou_bev", dist_gate_per_miss=0.5)
    assert gate_reach(iou, mean, np.array([0, 2, 0])) is None


def test_a_coasting_track_reaches_further_with_a_growing_gate():
    assert ids_after_gap(Tracker3DConfig(dist_gate=1.5), 2.5) == []  # a new, tentative track
    assert ids_after_gap(Tracker3DConfig(dist_gate=1.5, dist_gate_per_miss=0.5), 2.5) == [1]


def test_a_lost_track_is_rematched_with_the_looser_gate():
    assert ids_after_gap(Tracker3DConfig(dist_gate=1.5, rematch_dist_gate=3.0), 2.5) == [1]
    assert ids_after_gap(Tracker3DConfig(dist_gate=1.5, rematch_dist_gate=3.0), 3.5) == []


def test_age_order_lets_the_track_seen_last_frame_choose_first():
    shown = {}
    for by_age in (False, True):
        tracker = Tracker3D(Tracker3DConfig(dist_gate=2.0, match_by_age=by_age))
        for _ in range(3):
            see(tracker, 0.0, 1.5)  # track 1 at 0 m, track 2 at 1.5 m
        see(tracker, 0.0)  # track 2 missed once
        # 0.9 m from track 1, 0.6 m from track 2: the joint assignment takes the nearer one
        shown[by_age] = see(tracker, 0.9).track_id.tolist()
    assert shown == {False: [2], True: [1]}


def test_age_levels_group_rows_by_missed_frames_fewest_first():
    levels = age_levels(np.array([2, 0, 2, 1]), by_age=True)
    assert [lv.tolist() for lv in levels] == [[1], [3], [0, 2]]
    assert [lv.tolist() for lv in age_levels(np.array([2, 0]), by_age=False)] == [[0, 1]]


def test_birth_velocity_from_the_leftover_low_box_of_the_previous_frame():
    for gate, expected in ((0.0, 0.0), (2.0, 1.0)):
        tracker = Tracker3D(Tracker3DConfig(birth_velocity_gate=gate))
        see(tracker, 0.0, score=0.0)  # low (0 <= high_score 2): no track takes or starts it
        see(tracker, 1.0)
        assert len(tracker) == 1
        assert tracker._mean[0, 7] == pytest.approx(expected)
    velocity, has = birth_velocity(cars(1.0, 30.0), cars(0.0), 2.0)
    assert has.tolist() == [True, False]
    np.testing.assert_allclose(velocity, [[1.0, 0, 0], [0, 0, 0]])


def test_birth_velocity_prior_carries_a_fast_car_through_its_second_frame():
    ids = {}
    for gate in (0.0, 3.0):
        tracker = Tracker3D(Tracker3DConfig(dist_gate=1.5, birth_velocity_gate=gate))
        see(tracker, 0.0, score=0.0)
        see(tracker, 2.0)
        ids[gate] = see(tracker, 4.0).track_id.tolist()  # 2 m from a track at rest
    assert ids == {0.0: [], 3.0: [1]}


@pytest.mark.parametrize(
    "bad",
    [
        {"dist_gate_per_miss": -0.1},
        {"dist_gate_per_speed": -1.0},
        {"rematch_dist_gate": -1.0},
        {"birth_velocity_gate": -1.0},
        {"birth_velocity_std": 0.0},
    ],
)
def test_option_validation(bad):
    with pytest.raises(PolyceptaError):
        Tracker3DConfig(**bad)
