"""bench/kitti3d_options.py: the candidates around a point and the adoption rule (mean rank
plus the leave-one-sequence-out check)."""

from __future__ import annotations

import dataclasses

import pytest

from conftest import import_bench
from polycepta.tracking3d.config3d import Tracker3DConfig

SEQS = ["a", "b", "c", "d"]


@pytest.fixture(scope="module")
def ko():
    yield from import_bench("kitti3d_options")


def test_candidates_are_valid_single_steps(ko):
    for start in ko.START.values():
        config = dataclasses.replace(Tracker3DConfig(), **start)
        groups = ko.candidates(config)
        assert {"coast", "noise", "age", "confidence", "mpos", "pvel", "high", "low"} <= set(groups)
        labels = [label for options in groups.values() for label in options]
        assert len(labels) == len(set(labels))
        for options in groups.values():
            for change in options.values():
                dataclasses.replace(config, **change)  # raises on an invalid setting


def test_adoption_needs_rank_and_held_out_gain(ko):
    steady = {"current": dict(a=50, b=60, c=70, d=40), "x": dict(a=51, b=61, c=71, d=40)}
    assert ko.choose(steady, SEQS)["adopted"]
    # "x" wins a and b by 0.1 and loses c by 5: the better mean rank on all four, but held
    # out, c costs 5 and a, b gain nothing (on the other three x and current tie in rank)
    spike = {"current": dict(a=50, b=60, c=70, d=40), "x": dict(a=50.1, b=60.1, c=65, d=40)}
    record = ko.choose(spike, SEQS)
    assert record["pick"] == "x" and record["held_out_gain"] == pytest.approx(-5 / 4)
    assert not record["adopted"]


class FakeRunner:
    """HOTA per sequence peaks at measurement_position_std 0.45, the same on every sequence."""

    names = SEQS

    def score(self, config, per_sequence=False):
        hota = 80.0 - 10 * (config.measurement_position_std - 0.45) ** 2
        return {**{s: hota for s in SEQS}, "COMBINED": {"HOTA": hota}}, 1.0


def test_search_adopts_the_better_neighbour_then_stops(ko, monkeypatch):
    monkeypatch.setattr(
        ko.kb,
        "_per_sequence_hota",
        lambda runner, config: (
            {s: runner.score(config)[0][s] for s in SEQS}
            | {"COMBINED": runner.score(config)[0]["COMBINED"]["HOTA"]}
        ),
    )
    final, records = ko.search(FakeRunner(), ko.START["pointrcnn"], lambda line: None, 2)
    assert final["measurement_position_std"] == pytest.approx(0.45)
    assert [r["adopted"] for r in records] == [True, False]


def test_training_table_shows_hota_and_mean_rank(ko):
    table = {"current": {**dict(a=50, b=60), "COMBINED": 55.0}}
    table["x"] = {**dict(a=51, b=59), "COMBINED": 55.5}
    summary = {"train": ["a", "b"], "pvrcnn": {"rounds": [{"table": table}]}}
    assert ko.training_table(summary)[2:] == ["| current | 55.00 (1.5) |", "| x | 55.50 (1.5) |"]


def test_cascade_candidates_are_valid_single_steps(ko):
    for starts in ko.STARTS.values():
        for start in starts.values():
            config = dataclasses.replace(Tracker3DConfig(), **start)
            groups = ko.CANDIDATE_SETS["cascade+"](config)
            assert {"gate", "gate growth", "age order", "rematch", "birth", "tentative"} <= set(
                groups
            )
            for options in groups.values():
                for change in options.values():
                    changed = dataclasses.replace(config, **change)
                    assert changed != config
    assert ko.ADOPTED["pvrcnn"]["low_score"] == -0.5
    assert ko.ADOPTED["pointrcnn"] == ko.START["pointrcnn"]


def test_pointrcnn_gate_steps_are_the_issue_values(ko):
    config = dataclasses.replace(Tracker3DConfig(), **ko.START["pointrcnn"])
    assert sorted(ko.cascade_candidates(config)["gate"]) == ["gate 1.25", "gate 1.75"]
    both = ko.CANDIDATE_SETS["all"](config)
    groups = ko.candidates(config) | ko.cascade_candidates(config) | ko.life_candidates(config)
    assert set(groups) == set(both)


def test_an_extended_search_reuses_the_scores_of_an_earlier_one(ko, monkeypatch):
    scored = []

    def fake(runner, config):
        scored.append(config)
        hota = 80.0 - 10 * (config.process_size_std - 0.04) ** 2 - config.tentative_max_age
        return {**{s: hota for s in SEQS}, "COMBINED": hota}

    monkeypatch.setattr(ko.kb, "_per_sequence_hota", fake)
    start = ko.START["pointrcnn"]
    final, records = ko.search(FakeRunner(), start, lambda line: None, 2, ko.cascade_candidates)
    assert final["process_size_std"] == pytest.approx(0.04)
    first = len(scored)
    cache = ko.cache_from_summary({"start": start, "rounds": records}, ko.CANDIDATE_SETS["all"])
    again, _ = ko.search(
        FakeRunner(), start, lambda line: None, 2, ko.CANDIDATE_SETS["cascade+"], cache
    )
    assert again == final
    # only the life-cycle groups were new: the output box and two tentative ages, per round
    assert len(scored) - first == 2 * 3


def test_training_table_of_a_later_round_skips_detectors_without_it(ko):
    one = {"current": {"a": 50, "b": 60, "COMBINED": 55.0}}
    two = {"current": {"a": 51, "b": 61, "COMBINED": 56.0}}
    summary = {"train": ["a", "b"], "pointrcnn": {"rounds": [{"table": one}, {"table": two}]}}
    summary["pvrcnn"] = {"rounds": [{"table": one}]}
    header = ["| candidate | pointrcnn |", "|---|---|"]
    assert ko.training_table(summary, 2) == [*header, "| current | 56.00 (1.0) |"]
