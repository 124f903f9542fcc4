"""bench/tune_tracker.py: one task per grid point (the engine of `track --workers`), rows
in the grid's order whatever order the points finish in."""

from __future__ import annotations

import json
import sys

import pytest

from conftest import import_bench
from polycepta.data.synthetic import SyntheticConfig, write_sequence


@pytest.fixture(scope="module")
def tune():
    yield from import_bench("tune_tracker")


def test_every_grid_point_is_scored_once_in_grid_order(tune, tmp_path, monkeypatch):
    write_sequence(tmp_path / "data", SyntheticConfig(name="SYN", n_frames=40, seed=3))
    grid = [{"cue": "none", "max_age": 30}, {"cue": "none", "max_age": 1, "high_thresh": 0.9}]
    (tmp_path / "grid.json").write_text(json.dumps(grid))
    out = tmp_path / "rows.jsonl"
    argv = ["tune_tracker.py", "--data", str(tmp_path / "data"), "--grid",
            str(tmp_path / "grid.json"), "--halves-dir", str(tmp_path / "halves"),
            "--json", str(out)]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    tune.main()
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["point"] for r in rows] == grid
    assert all(0 < r["HOTA"] <= 100 for r in rows)
    assert rows[0]["HOTA"] != rows[1]["HOTA"]  # the settings reached the tracker


def test_grid_workers_without_ray_say_how_to_install_it(tune, tmp_path, monkeypatch, capsys):
    from polycepta.structures import PolyceptaError

    monkeypatch.setitem(sys.modules, "ray", None)
    argv = ["tune_tracker.py", "--grid", str(tmp_path / "g.json"), "--workers", "2"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(PolyceptaError, match=r"pip install 'polycepta\[ray\]'"):
        tune.main()
