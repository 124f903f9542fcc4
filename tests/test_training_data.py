"""Objects cut from detections that cover annotated people (DataConfig(boxes="det"))."""

from __future__ import annotations

import numpy as np
import pytest

from polycepta.data.sequences import detections_as_objects
from polycepta.embedding.cache import EmbeddingTable
from polycepta.structures import PolyceptaError
from polycepta.train.dataset import DataConfig


def _table(frame, track_id, box, embedding_value):
    n = len(frame)
    return EmbeddingTable(
        frame=np.asarray(frame, np.int64),
        track_id=np.asarray(track_id, np.int64),
        box=np.asarray(box, np.float64),
        visibility=np.linspace(0.5, 1.0, n),
        embedding=np.asarray(embedding_value, np.float32)[:, None].repeat(4, axis=1),
        valid=np.ones(n, bool),
    )


def test_detections_take_the_identity_of_the_box_they_cover():
    gt = _table([1, 1, 2], [7, 8, 7], [[0, 0, 10, 10], [20, 0, 30, 10], [1, 0, 11, 10]], [0, 0, 0])
    det = _table(
        [1, 1, 1, 2],
        [-1] * 4,
        # frame 1: one det on each person (listed in the other order) and one on nobody;
        # frame 2: a det overlapping person 7 at IoU 9/11 = 0.82.
        [[21, 0, 31, 10], [0, 1, 10, 11], [50, 50, 60, 60], [2, 0, 12, 10]],
        [1, 2, 3, 4],
    )
    table, gt_rows = detections_as_objects(gt, det, np.ones(3, bool))
    order = np.lexsort((table.track_id, table.frame))
    assert table.frame[order].tolist() == [1, 1, 2]
    assert table.track_id[order].tolist() == [7, 8, 7]
    assert table.embedding[order, 0].tolist() == [2, 1, 4]  # the detections' own embeddings
    assert gt_rows[order].tolist() == [0, 1, 2]
    np.testing.assert_allclose(table.visibility[order], gt.visibility)


def test_low_overlap_and_dropped_ground_truth_give_no_object():
    gt = _table([1, 1], [7, 8], [[0, 0, 10, 10], [20, 0, 30, 10]], [0, 0])
    det = _table([1, 1], [-1, -1], [[5, 0, 15, 10], [20, 0, 30, 10]], [1, 2])  # IoU 1/3, 1
    table, _ = detections_as_objects(gt, det, np.array([True, False]))
    assert len(table) == 0  # person 8 not kept; person 7 covered at IoU 0.33 < 0.5


def test_boxes_option_is_checked():
    with pytest.raises(PolyceptaError, match="boxes"):
        DataConfig(boxes="dets")
