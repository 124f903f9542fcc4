"""The supervision.Detections adapters, with the real package (the `supervision` extra)."""

from __future__ import annotations

import numpy as np
import pytest

from polycepta.adapters.supervision import from_supervision, to_supervision
from polycepta.structures import PolyceptaError
from polycepta.tracking.build import AppearanceOptions, build_tracker
from polycepta.tracking.config import TrackerConfig

sv = pytest.importorskip("supervision", reason="install the extra: pip install -e '.[supervision]'")

BOXES = np.array([[10.0, 20.0, 50.0, 120.0], [200.0, 30.0, 240.0, 130.0]])


def _detections(shift: float = 0.0) -> sv.Detections:
    return sv.Detections(
        xyxy=BOXES + np.array([shift, 0.0, shift, 0.0]),
        confidence=np.array([0.9, 0.8]),
        class_id=np.array([0, 0]),
        data={"name": np.array(["anna", "ben"])},
    )


def test_from_supervision_gives_update_rows():
    rows = from_supervision(_detections())
    np.testing.assert_array_equal(rows, [[10, 20, 50, 120, 0.9, 0], [200, 30, 240, 130, 0.8, 0]])
    no_class = sv.Detections(xyxy=BOXES, confidence=np.array([0.5, 0.25]))
    np.testing.assert_array_equal(from_supervision(no_class)[:, 4], [0.5, 0.25])
    assert from_supervision(no_class).shape == (2, 5)


def test_from_supervision_refuses_scores_outside_0_1_and_missing_confidence():
    with pytest.raises(PolyceptaError, match=r"\[0, 1\], got 0.5..3"):
        from_supervision(sv.Detections(xyxy=BOXES, confidence=np.array([0.5, 3.0])))
    with pytest.raises(PolyceptaError, match="default_score"):
        from_supervision(sv.Detections(xyxy=BOXES))
    rows = from_supervision(sv.Detections(xyxy=BOXES), default_score=1.0)
    np.testing.assert_array_equal(rows[:, 4], [1.0, 1.0])


def test_tracks_round_trip_to_supervision():
    tracker = build_tracker(TrackerConfig(), AppearanceOptions(cue="none"), frame_rate=10)
    for frame in range(3):
        # Ben is listed first from frame 1 on: the output must follow the tracks, not the rows.
        detections = _detections(2.0 * frame)
        if frame:
            detections = detections[np.array([1, 0])]
        tracks = tracker.update(from_supervision(detections))
    plain = to_supervision(tracks)
    assert list(plain.tracker_id) == [1, 2]
    np.testing.assert_array_equal(plain.class_id, [0, 0])
    np.testing.assert_array_equal(plain.data["det_index"], [1, 0])
    rich = to_supervision(tracks, detections)
    assert list(rich.tracker_id) == [1, 2]
    assert list(rich.data["name"]) == ["anna", "ben"]  # track 1 is the first box of frame 0
    np.testing.assert_array_equal(rich.xyxy[0], BOXES[0] + np.array([4, 0, 4, 0]))


def test_to_supervision_refuses_other_arrays():
    with pytest.raises(PolyceptaError, match=r"\(k, 7\) or \(k, 8\)"):
        to_supervision(np.zeros((2, 5)))
