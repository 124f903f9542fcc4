"""bench/kitti3d_presets.py (the preset search's candidates, the preset files it writes) and
bench/kitti3d_losses.py (one frame's losses sorted by cause)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import import_bench
from polycepta.tracking3d.config3d import Tracker3DConfig


@pytest.fixture(scope="module")
def kp():
    yield from import_bench("kitti3d_presets")


def test_candidates_are_valid_and_the_evidence_steps_follow_the_ghost_pick(kp):
    config = Tracker3DConfig(high_score=1.0, new_track_score=1.0, low_score=-0.5)
    groups = kp.preset_candidates(config)
    assert "evidence" not in groups and len(groups["ghost"]) == 4
    for options in groups.values():
        for change in options.values():
            dataclasses.replace(config, **change)  # raises on an invalid setting
    ghost = dataclasses.replace(config, **next(iter(groups["ghost"].values())))
    assert ghost.min_hits == 1 and ghost.min_track_evidence == 15
    steps = kp.preset_candidates(ghost)["evidence"]
    assert [c["min_track_evidence"] for c in steps.values()] == [11.25, pytest.approx(19.95)]


def test_written_preset_holds_the_changed_fields_only(kp):
    preset = kp.preset_file("pointrcnn", {"dist_gate": 1.5, "max_age": Tracker3DConfig().max_age})
    assert preset["settings"] == {"dist_gate": 1.5}
    assert "pointrcnn" in preset["folders"] and "issue #26" in preset["chosen"]


@pytest.fixture(scope="module")
def kl():
    yield from import_bench("kitti3d_losses")


def row(kind: str, box, track: str = "-1", truncated: str = "0") -> list[str]:
    return ["0", track, kind, truncated, "0", "0", *map(str, box)]


def test_one_frame_of_losses_sorted_by_cause(kl):
    from collections import Counter

    labels = [
        row("Car", (0, 0, 100, 100)),
        row("Car", (200, 0, 300, 100)),
        row("Car", (800, 0, 900, 100), truncated="1"),  # truncated: ignored
        row("DontCare", (400, 0, 500, 100)),
        row("Truck", (600, 0, 700, 100)),
    ]
    results = [
        row("Car", (2, 0, 100, 100), "1"),  # on car A
        row("Car", (600, 0, 700, 100), "2"),  # on the truck: a false positive
        row("Car", (410, 10, 490, 90), "3"),  # inside DontCare: dropped
        row("Car", (1000, 0, 1100, 20), "4"),  # 20 px high: dropped
        row("Car", (1000, 0, 1100, 100), "5"),  # nothing there
        row("Car", (800, 0, 900, 100), "6"),  # on the ignored car: dropped
    ]
    detections = np.array([[200, 0, 300, 100], [0, 0, 100, 100]], float)
    counts = {k: Counter() for k in ("tp", "fp_length", "fp_under", "fn")}
    length = {"1": 30, "2": 3, "3": 1, "4": 1, "5": 1, "6": 1}
    kl.frame_losses(results, labels, detections, np.array([0.5, 9.0]), -1.0, length, counts)
    assert counts["tp"] == {"all": 1}
    assert counts["fp_length"] == {"3-5": 1, "1-2": 1}
    assert counts["fp_under"] == {"Truck at IoU >= 0.5": 1, "nothing labelled": 1}
    assert counts["fn"] == {"detected above the low cut, not reported": 1}  # car B
    counts = {k: Counter() for k in counts}
    kl.frame_losses([], labels[:2], detections[:0], np.zeros(0), -1.0, {}, counts)
    assert counts["fn"] == {"no detection at IoU >= 0.5": 2}


class FakeRunner:
    """Scores per sequence that grow with the high cut in 2D+3D and fall with it in 3D only,
    and fall with the evidence threshold: the round must adopt a stricter cut for 2D+3D only."""

    names = ("a", "b", "c")

    def score(self, config, with_2d, full, per_sequence):
        slope = 1.0 if with_2d else -1.0
        value = 50 + slope * config.high_score - 0.1 * config.min_track_evidence
        scores = {s: {"HOTA": value + i, "MOTA": value} for i, s in enumerate(self.names)}
        return scores | {"COMBINED": {"HOTA": value, "MOTA": value}}, 0.0


def test_mota_round_adopts_a_stricter_cut_where_it_pays(kp):
    preset = {"settings": {"high_score": 0.0, "new_track_score": 0.0, "min_track_evidence": 15.0}}
    alone = kp.mota_round(FakeRunner(), preset, False, lambda text: None)
    fused = kp.mota_round(FakeRunner(), preset, True, lambda text: None)
    assert alone["pick"] == "current" and alone["changes"] == {}
    assert fused["adopted"] and fused["pick"] == "high 2 evidence 15"
    assert fused["changes"] == {
        "min_track_evidence": 15.0,
        "high_score": 2.0,
        "new_track_score": 2.0,
    }
    assert fused["table"]["current"]["a"] == pytest.approx(48.5)  # (HOTA + MOTA) / 2
