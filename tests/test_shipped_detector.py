"""The person detector shipped with the package: it is there and packaged, its boxes land on
the people of a real frame, and `polycepta track VIDEO` runs it with nothing else given."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from conftest import REPO
from polycepta.boxes import iou_matrix
from polycepta.cli import main
from polycepta.detection.load import SHIPPED_DETECTOR, load_detector, shipped_detector_path

pytest.importorskip("onnxruntime")
tomllib = pytest.importorskip("tomllib")  # Python 3.11 on


def test_the_detector_ships_in_the_package_with_its_card():
    path = shipped_detector_path()
    assert path is not None and path.name == SHIPPED_DETECTOR
    assert 1e6 < path.stat().st_size < 20e6
    card = (path.parent / "PERSON_DETECTOR.md").read_text()
    assert "MIT" in card and "300" in card and "HOTA" in card
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "models/*.onnx" in pyproject["tool"]["setuptools"]["package-data"]["polycepta"]
    assert f"!src/polycepta/models/{SHIPPED_DETECTOR}" in (REPO / ".gitignore").read_text()


def test_no_extra_pulls_in_the_full_opencv():
    """TrackEval declares opencv-python, which clashes with the headless build we depend on:
    it is installed with --no-deps (README), never through an extra."""
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    for extra, requirements in pyproject["project"]["optional-dependencies"].items():
        names = [r.split(">")[0].split("=")[0].split("[")[0].strip() for r in requirements]
        assert "opencv-python" not in names and "trackeval" not in names, extra


def test_auto_strips_make_each_strip_at_most_three_quarters_as_wide_as_tall():
    from polycepta.detection.ssd_onnx import auto_strips, strip_width

    # 1920 / (3 - 2 * 0.2) = 738.5 -> 739 <= 0.75 * 1080 = 810; two strips: 1067 > 810.
    assert auto_strips(1920, 1080) == 3 and strip_width(1920, 3) == 739
    assert auto_strips(640, 480) == 2 and strip_width(640, 2) == 356  # <= 360
    assert auto_strips(1080, 1920) == 1  # portrait: one strip, the whole frame


@pytest.mark.parametrize("strips", [1, "auto"])
def test_shipped_detector_finds_the_nearest_person_of_a_real_frame(shared_data, strips):
    from polycepta.io.frames import read_image
    from polycepta.io.mot import read_gt
    from polycepta.io.seqinfo import read_seqinfo

    seq = shared_data / "MOT16" / "train" / "MOT16-09"
    info = read_seqinfo(seq / "seqinfo.ini")
    gt = read_gt(seq / "gt" / "gt.txt", info)
    people = gt.select((gt.frame == 1) & (gt.score > 0) & (gt.cls == 1))
    detector = load_detector(shipped_detector_path(), 0.25, threads=1, strips=strips)
    rows = detector(read_image(info.image_path(1)))
    assert rows.shape[1] == 6 and (rows[:, 5] == 0).all()  # persons, as class 0
    assert np.all(np.diff(rows[:, 4]) <= 0) and rows[0, 4] > 0.7  # best first
    # Its best box is a person of the ground truth (x and y in the right order, frame pixels).
    assert iou_matrix(rows[:1, :4], people.box).max() > 0.6


def test_a_bare_video_is_tracked_with_the_shipped_detector(shared_data, tmp_path, capsys):
    frames = shared_data / "MOT16" / "train-first30" / "MOT16-02" / "img1"
    video, out = tmp_path / "clip.mp4", tmp_path / "clip.txt"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (1920, 1080))
    for f in (1, 2, 3):
        writer.write(cv2.imread(str(frames / f"{f:06d}.jpg")))
    writer.release()
    assert main(["track", str(video), "--cue", "none", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "clip: detecting people with the shipped person detector" in printed
    assert "clip: detection scores: detector confidences >= 0.1, as they are" in printed
    from polycepta.io.mot import read_results

    results = read_results(out)
    assert len(results) >= 3 and set(results.frame) == {1, 2, 3}
