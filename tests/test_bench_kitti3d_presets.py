"""bench/kitti3d_presets.py: the preset search's candidates and the preset files it writes."""

from __future__ import annotations

import dataclasses

import pytest

from conftest import import_bench
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.presets import load_preset


@pytest.fixture(scope="module")
def kp():
    yield from import_bench("kitti3d_presets")


def test_candidates_are_valid_and_the_evidence_steps_follow_the_ghost_pick(kp):
    config = dataclasses.replace(Tracker3DConfig(), **load_preset("pvrcnn").settings)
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
