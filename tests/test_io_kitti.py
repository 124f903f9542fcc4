"""KITTI tracking labels and sequences, on small hand-written files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import error_of
from polycepta.io import (
    KITTI_CLASSES,
    KITTI_DISTRACTORS,
    BoxesOutsideImageWarning,
    kitti_ignore_mask,
    load_kitti_sequence,
    parse_kitti_labels,
    read_kitti_labels,
)
from polycepta.io.frames import ImageFolderSource
from polycepta.structures import SequenceInfo

TAIL = "1.50 1.60 3.90 -4.5 1.6 13.7 -2.1"  # h w l x y z rotation_y (3D fields, unused)
LABELS = f"""0 -1 DontCare -1 -1 -10 503.89 169.71 590.74 190.13 -1000 -1000 -1000 -10 -1 -1 -10
0 0 Van 0 0 -1.79 296.74 161.75 455.23 292.50 {TAIL}
0 1 Pedestrian 1 1 0.2 10.00 20.00 30.00 80.00 {TAIL}
1 0 Car 0 2 -1.78 294.93 162.10 452.91 293.00 {TAIL}
1 1 Person 0 3 0.2 12.00 20.00 32.00 80.00 {TAIL}
2 2 Cyclist 2 0 0.2 100 50 130 120 {TAIL}
"""


def write(tmp_path: Path, text: str, name: str = "0000.txt") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_labels_fields(tmp_path):
    labels = parse_kitti_labels(write(tmp_path, LABELS))
    table = labels.table
    np.testing.assert_array_equal(table.frame, [1, 1, 1, 2, 2, 3])  # KITTI frame + 1
    np.testing.assert_array_equal(table.track_id, [-1, 0, 1, 0, 1, 2])
    np.testing.assert_array_equal(table.cls, [9, 2, 4, 1, 5, 6])
    np.testing.assert_allclose(table.box[1], [296.74, 161.75, 455.23, 292.50])
    np.testing.assert_array_equal(table.score, [0, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(table.visibility, [1, 1, 0.5, 0.25, 1, 1])
    np.testing.assert_array_equal(labels.occluded, [-1, 0, 1, 2, 3, 0])
    np.testing.assert_array_equal(labels.truncated, [-1, 0, 1, 0, 0, 2])
    np.testing.assert_array_equal(kitti_ignore_mask(table), [1, 0, 0, 0, 0, 0])


def test_class_mapping_matches_trackeval():
    assert KITTI_CLASSES["Car"] == 1 and KITTI_CLASSES["Pedestrian"] == 4
    assert KITTI_CLASSES["DontCare"] == 9
    assert KITTI_DISTRACTORS[KITTI_CLASSES["Car"]] == (KITTI_CLASSES["Van"],)
    assert KITTI_DISTRACTORS[KITTI_CLASSES["Pedestrian"]] == (KITTI_CLASSES["Person_sitting"],)


def test_class_filter(tmp_path):
    table = read_kitti_labels(write(tmp_path, LABELS), classes=("Car", "Van", "DontCare"))
    np.testing.assert_array_equal(table.cls, [9, 2, 1])
    with pytest.raises(ValueError, match="unknown KITTI classes"):
        read_kitti_labels(write(tmp_path, LABELS), classes=("Truckk",))


def test_results_with_score_column(tmp_path):
    text = f"4 7 Car 0 0 -1 10 20 50 60 {TAIL} 0.875\n"
    table = read_kitti_labels(write(tmp_path, text))
    assert (table.frame[0], table.track_id[0], table.score[0]) == (5, 7, 0.875)


def test_empty_label_file(tmp_path):
    labels = parse_kitti_labels(write(tmp_path, "\n"))
    assert len(labels.table) == 0 and len(labels.occluded) == 0


GOOD = f"0 3 Car 0 0 -1 10 20 50 60 {TAIL}"


@pytest.mark.parametrize(
    ("bad_line", "message"),
    [
        (f"1 3 Lorry 0 0 -1 10 20 50 60 {TAIL}", "unknown KITTI type 'Lorry'"),
        ("1 3 Car 0 0 -1 10 20 50 60 1.5 1.6", "12 columns, expected 17 like line 1"),
        (f"1 3 Car 0 0 -1 10 abc 50 60 {TAIL}", "column 8: expected a number, got 'abc'"),
        (f"1 3 Car 0 0 -1 50 20 50 60 {TAIL}", "box needs right > left and bottom > top"),
        (f"1 3 Car 0 0 -1 10 70 50 60 {TAIL}", "box needs right > left and bottom > top"),
        (f"0 3 Car 0 0 -1 10 20 50 60 {TAIL}", "id 3 appears twice in frame 1 (first on line 1)"),
        (f"1 -1 Car 0 0 -1 10 20 50 60 {TAIL}", "track id must be >= 0"),
        (f"1 3 Car 0 5 -1 10 20 50 60 {TAIL}", "occluded must be 0, 1, 2 or 3, got 5"),
        (f"1.5 3 Car 0 0 -1 10 20 50 60 {TAIL}", "frame must be an integer"),
        (f"-1 3 Car 0 0 -1 10 20 50 60 {TAIL}", "frame 0 out of range"),
        (f"1 3 Car 0 0 nan 10 20 50 60 {TAIL}", "column 6: 'nan' is not a finite number"),
    ],
)
def test_label_errors_name_file_and_line(tmp_path, bad_line, message):
    path = write(tmp_path, f"{GOOD}\n\n{bad_line}\n")
    err = error_of(read_kitti_labels, path)
    assert str(err).startswith(f"{path}:3: ")
    assert message in str(err)


def test_first_line_column_count(tmp_path):
    err = error_of(read_kitti_labels, write(tmp_path, "0 1 Car 0 0\n"))
    assert err.line == 1 and "expected 17 or 18" in str(err)


def test_frame_range_and_clipping_with_info(tmp_path):
    info = SequenceInfo("0000", 10.0, 2, 40, 50)
    text = f"0 3 Car 0 0 -1 10 20 50 60 {TAIL}\n1 4 Car 0 0 -1 45 20 60 30 {TAIL}\n"
    with pytest.warns(BoxesOutsideImageWarning, match="dropped 1 boxes"):
        labels = parse_kitti_labels(write(tmp_path, text), info=info)
    np.testing.assert_allclose(labels.table.box, [[10, 20, 40, 50]])
    assert len(labels.occluded) == 1
    text = f"2 3 Car 0 0 -1 10 20 30 40 {TAIL}\n"
    err = error_of(read_kitti_labels, write(tmp_path, text), info=info)
    assert err.line == 1 and "frame 3 out of range 1..2" in str(err)


def make_kitti(root: Path, n_images: int, labels: str, size=(24, 16)) -> Path:
    images = root / "image_02" / "0003"
    images.mkdir(parents=True)
    for i in range(n_images):
        image = np.full((size[1], size[0], 3), 10 * i, np.uint8)
        cv2.imwrite(str(images / f"{i:06d}.png"), image)
    (root / "label_02").mkdir()
    (root / "label_02" / "0003.txt").write_text(labels)
    return root


def test_load_kitti_sequence(tmp_path):
    text = f"0 1 Car 0 0 -1 2 3 20 30 {TAIL}\n2 1 Car 0 0 -1 4 3 22 30 {TAIL}\n"
    root = make_kitti(tmp_path, 3, text)
    seq = load_kitti_sequence(root, 3)
    assert seq.source_format == "kitti" and seq.det is None
    info = seq.info
    assert (info.name, info.length, info.width, info.height) == ("0003", 3, 24, 16)
    assert info.frame_rate == 10.0
    assert info.image_path(1).name == "000000.png"  # frame 1 is KITTI image 0
    np.testing.assert_allclose(seq.gt.box, [[2, 3, 20, 16], [4, 3, 22, 16]])  # clipped to 16 rows
    frames = list(ImageFolderSource(info))
    assert [f for f, _ in frames] == [1, 2, 3]
    assert frames[2][1][0, 0, 0] == 20  # the third image, 000002.png
    assert load_kitti_sequence(root, "0003", with_labels=False).gt is None


def test_kitti_sequence_errors(tmp_path):
    text = f"3 1 Car 0 0 -1 2 3 20 14 {TAIL}\n"
    root = make_kitti(tmp_path, 3, text)
    err = error_of(load_kitti_sequence, root, 3)
    assert err.line == 1 and "frame 4 out of range 1..3" in str(err)
    (root / "image_02" / "0003" / "000001.png").unlink()
    err = error_of(load_kitti_sequence, root, 3)
    assert "000001.png" in str(err) and "missing" in str(err)
    assert "image folder not found" in str(error_of(load_kitti_sequence, root, 4))
    with pytest.raises(ValueError, match="sequence id"):
        load_kitti_sequence(root, "abc")
