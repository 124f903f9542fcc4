"""The typed frame boundary: FrameDetections in, FrameTracks out (Tracker.step)."""

from __future__ import annotations

import numpy as np
import pytest

from polycepta.structures import PolyceptaError
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.frame import FrameDetections, FrameTracks
from polycepta.tracking.tracker import Tracker


def _rows(t: int) -> np.ndarray:
    return np.array(
        [[100 + 2 * t, 50, 140 + 2 * t, 150, 0.9, 1], [400 - 2 * t, 60, 440 - 2 * t, 160, 0.8, 3]]
    )


def test_from_rows_keeps_classes_and_checks_shapes_and_scores():
    dets = FrameDetections.from_rows(_rows(0))
    assert dets.boxes.shape == (2, 4) and dets.classes.dtype == np.int64
    assert dets.classes.tolist() == [1, 3]
    assert FrameDetections.from_rows(_rows(0)[:, :5]).classes is None
    assert len(FrameDetections.from_rows(np.zeros((0, 5)))) == 0
    with pytest.raises(ValueError, match=r"\(n, 5\) or \(n, 6\)"):
        FrameDetections.from_rows(np.zeros((2, 4)))
    with pytest.raises(PolyceptaError, match=r"\[0, 1\]"):
        FrameDetections(np.zeros((1, 4)), [1.5])


def test_step_returns_integer_ids_and_the_rows_update_returns():
    typed, rows = Tracker(TrackerConfig()), Tracker(TrackerConfig())
    for t in range(4):
        out = typed.step(FrameDetections.from_rows(_rows(t)))
        want = rows.update(_rows(t))
        assert isinstance(out, FrameTracks)
        np.testing.assert_array_equal(out.rows(), want)
    assert out.track_id.dtype == np.int64 and out.det_index.dtype == np.int64
    assert out.track_id.tolist() == [1, 2] and out.det_index.tolist() == [0, 1]
    assert out.classes.tolist() == [1, 3]
    no_class = Tracker(TrackerConfig()).step(FrameDetections.from_rows(_rows(0)[:, :5]))
    assert no_class.classes is None and no_class.rows().shape == (2, 7)
