"""bench/kitti3d_fp.py (TrackEval's Kitti2DBox removal and CLEAR matching, frame by frame) and
bench/kitti3d_ghost_round.py (its candidate settings)."""

from __future__ import annotations

import pytest

from conftest import import_bench
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.presets import load_preset


@pytest.fixture(scope="module")
def kf():
    yield from import_bench("kitti3d_fp")


@pytest.fixture(scope="module")
def kg():
    yield from import_bench("kitti3d_ghost_round")


def label(kind, box, track=-1, truncated=0.0, occluded=0):
    return ["0", str(track), kind, str(truncated), str(occluded), "0", *map(str, box)]


def result(track, box):
    return ["0", str(track), "Car", "-1", "-1", "0", *map(str, box), "1", "1", "1", "0", "0", "20"]


def test_trackeval_removal_of_one_frame(kf):
    labels = [
        label("Car", (100, 100, 200, 200), track=1),
        label("Van", (300, 100, 400, 200), track=2),
        label("Car", (500, 100, 600, 200), track=3, truncated=1.0),
        label("DontCare", (700, 100, 800, 200)),
    ]
    results = [
        result(10, (102, 100, 202, 200)),  # on the scored car: kept (a TP)
        result(11, (300, 100, 400, 200)),  # on the van (a distractor): removed
        result(12, (505, 100, 600, 200)),  # on the truncated car: removed
        result(13, (710, 110, 790, 190)),  # all inside DontCare: removed
        result(14, (900, 100, 960, 120)),  # 20 px high: removed
        result(15, (900, 200, 960, 260)),  # on nothing: kept (a FP)
        result(16, (690, 100, 760, 200)),  # 86 % inside DontCare: removed
        result(17, (650, 100, 750, 200)),  # half inside DontCare, not more: kept (a FP)
    ]
    keep, cars = kf.preprocess(results, labels)
    assert keep == [0, 5, 7] and [c[1] for c in cars] == ["1"]
    previous: dict = {}
    kept = [results[j] for j in keep]
    assert kf.clear_fp(kept, cars, previous) == [1, 2] and previous == {"1": "10"}


def test_clear_keeps_the_previous_frames_match_first(kf):
    # two results on one car, the second overlapping it more: CLEAR keeps the track that
    # matched it in the previous frame, so the better-placed box is the false positive
    cars = [label("Car", (100, 100, 200, 200), track=1)]
    results = [result(20, (110, 100, 210, 200)), result(21, (101, 100, 201, 200))]
    previous = {"1": "20"}
    assert kf.clear_fp(results, cars, previous) == [1]
    assert kf.clear_fp(results, cars, {}) == [0]


def test_ghost_round_candidates(kg):
    config = Tracker3DConfig(min_track_evidence=20.0, high_score=1.0, low_score=-1.0)
    gaps = kg.gap_options(config)
    assert len(gaps) == 9 and gaps["gap 2 evidence 15"] == {
        "evidence_per_missed_frame": 2.0,
        "min_track_evidence": 15.0,
    }
    # "no gap" variants only where there is a penalty to drop
    assert len(kg.camera_options(config)) == 5
    with_gap = Tracker3DConfig(evidence_per_missed_frame=1.0)
    assert kg.camera_options(with_gap)["camera 0.2 no gap"]["evidence_per_missed_frame"] == 0
    # the cut never goes to or below the low cut
    assert list(kg.high_options(config)) == ["current", "high 0.5", "high 0"]
    changed = kg._apply(config, {"fusion2d": {"min_confirmed_fraction": 0.3}, "max_age": 3})
    assert changed.fusion2d.min_confirmed_fraction == 0.3 and changed.max_age == 3


def test_ghost_round_reads_the_presets_2d_settings(kg):
    fused = kg.preset_config("pvrcnn", True, {"settings": {"max_age": 7}})
    alone = kg.preset_config("pvrcnn", False, {})
    assert fused.max_age == 7 and alone.max_age != 7
    assert fused.fusion2d.output_confirming_box and not alone.fusion2d.output_confirming_box
    preset = load_preset("pvrcnn")
    assert fused.high_score == preset.with_det2d.get("high_score", preset.settings["high_score"])
    assert alone.high_score == preset.settings["high_score"]


@pytest.fixture(scope="module")
def kt():
    yield from import_bench("kitti3d_fp_tracks")


def test_fp_tracks_cells_count_places_in_the_track(kt):
    def box(seq, track, frame, fp, score=1.0, height="0-40 px"):
        return {
            "seq": seq,
            "track": track,
            "frame": frame,
            "fp": fp,
            "score": score,
            "height": height,
        }

    # track ("a", 1): frames 5, 3, 9 given out of order; ("b", 1) is another sequence's track
    boxes = [
        box("a", 1, 5, True),
        box("a", 1, 3, False),
        box("a", 1, 9, False, score=7.0),
        box("b", 1, 0, True, height="> 100 px"),
    ]
    tracks = kt.tracks_of(boxes)
    assert [b["frame"] for b in tracks[("a", 1)]] == [3, 5, 9]
    count = kt.cells(tracks)
    assert count[("1st", "0-40 px", False)] == 1 and count[("1st", "> 100 px", True)] == 1
    assert count[("2nd-3rd", "0-40 px", True)] == 1 and count[("2nd-3rd", "score > 6", False)] == 1
    assert count[("1st", "score <= 3", False)] == 1 and count[("1st", "score <= 3", True)] == 1


def test_generic_round_options_are_what_the_generic_preset_now_holds(kg):
    # the check and the shipped file must agree: gap 2 / evidence 11.25 in 3D, the camera
    # share 0.1 without the gap with --det2d
    generic = load_preset("generic")
    (change_3d,) = kg.GENERIC_3D.values()
    (change_2d,) = kg.GENERIC_2D.values()
    assert {k: generic.settings[k] for k in change_3d} == change_3d
    assert (
        generic.fusion2d["min_confirmed_fraction"]
        == change_2d["fusion2d"]["min_confirmed_fraction"]
    )
    assert generic.with_det2d == {"evidence_per_missed_frame": 0.0}
    assert kg._apply(Tracker3DConfig(), change_2d).fusion2d.min_confirmed_fraction == 0.1
