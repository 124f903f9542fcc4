"""bench/association_table.py: row names and the leave-one-sequence-out choice."""

from __future__ import annotations

import pytest

from conftest import import_bench


@pytest.fixture(scope="module")
def table():
    yield from import_bench("association_table")


def _row(point, hotas):
    per = {
        s: {"HOTA": h, "IDF1": h + 10}
        for s, h in zip(
            ("MOT16-09", "PETS09-S2L1", "TUD-Campus", "TUD-Stadtmitte"), hotas, strict=True
        )
    }
    return {"point": point, "HOTA": sum(hotas) / 4, "IDF1": 0.0, "IDSW": 1, "per_sequence": per}


def test_labels(table):
    assert table.label({"cue": "reid"}) == "reid (defaults)"
    assert table.label({"cue": "reid", "rule": "min", "proximity_iou": 0.3}) == (
        "reid: rule min, proximity_iou 0.3"
    )


def test_leave_one_out_never_chooses_on_the_sequence_it_scores(table):
    full = [
        _row({"cue": "none"}, [30, 30, 30, 30]),
        _row({"cue": "reid"}, [40, 40, 40, 40]),
        # Best everywhere but on MOT16-09, where it is far worse: chosen when MOT16-09 is
        # left out (the other three prefer it) and scored there.
        _row({"cue": "reid", "rule": "min"}, [10, 50, 50, 50]),
    ]
    lines = table.leave_one_out(full)
    mot = next(line for line in lines if line.startswith("| MOT16-09"))
    assert "rule min" in mot and "| 10.0 / 20.0 | 40.0 / 50.0 | 30.0 / 40.0 |" in mot
    # Left out PETS09-S2L1, the others (10 + 50 + 50 against 40 * 3) prefer the defaults.
    pets = next(line for line in lines if line.startswith("| PETS09-S2L1"))
    assert pets.startswith("| PETS09-S2L1 | reid (defaults) | 40.0 / 50.0 |")
