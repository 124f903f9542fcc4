"""The 3D tracker: identities, ego-motion compensation, 2D+3D fusion, the appearance path and
an end-to-end run on KITTI's val split."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from polycepta.cli import main
from polycepta.io.kitti3d import Calibration, Detections3D
from polycepta.structures import PolyceptaError
from polycepta.tracking3d.boxes import FrameView
from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig
from polycepta.tracking3d.sequence3d import (
    Sequence3D,
    load_sequence3d,
    prepare_frames,
    run_sequence,
    track_frames,
)
from polycepta.tracking3d.tracker3d import Frame3D, Tracker3D

P2 = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])
SIZE = (1242, 375)


def car(x: float, z: float, yaw: float = 0.0) -> list[float]:
    return [x, 1.6, z, 4.0, 1.7, 1.5, yaw]


def test_two_cars_crossing_keep_their_ids():
    # A drives right, B left, 1.5 m apart in depth: they pass each other at frame 10.
    tracker = Tracker3D(Tracker3DConfig(dist_gate=2.0))
    ids = []
    for t in range(21):
        boxes = np.array([car(-10 + t, 20.0), car(10 - t, 21.5, np.pi)])
        order = [1, 0] if t % 2 else [0, 1]  # detection order must not matter
        out = tracker.update(Frame3D(boxes[order], np.full(2, 5.0)))
        by_det = dict(zip(np.array(order)[out.det_index], out.track_id, strict=True))
        ids.append((by_det[0], by_det[1]))
    assert set(ids) == {(1, 2)}
    assert len(tracker) == 2


def test_giou_matches_a_car_that_moved_off_its_footprint():
    # A car 4 m long jumps 4.5 m: its predicted box (velocity 0 after one frame) and the new
    # detection do not overlap (IoU 0) but are close: GIoU = -(8.5 - 8) 1.7 / (8.5 x 1.7).
    ids = {}
    for cost in ("iou_bev", "giou_bev", "giou_3d"):
        tracker = Tracker3D(Tracker3DConfig(cost=cost, iou_min=0.0, giou_min=-0.5, min_hits=1))
        first = tracker.update(Frame3D(np.array([car(0, 20)]), np.array([5.0])))
        second = tracker.update(Frame3D(np.array([car(4.5, 20)]), np.array([5.0])))
        ids[cost] = (first.track_id.tolist(), second.track_id.tolist())
    assert ids == {"iou_bev": ([1], [2]), "giou_bev": ([1], [1]), "giou_3d": ([1], [1])}
    far = Tracker3D(Tracker3DConfig(cost="giou_bev", giou_reach=4.0, min_hits=1))
    far.update(Frame3D(np.array([car(0, 20)]), np.array([5.0])))
    assert far.update(Frame3D(np.array([car(4.5, 20)]), np.array([5.0]))).track_id.tolist() == [2]
    assert Tracker3DConfig(cost="giou_3d", giou_min=-0.5).beta_k == 1.5
    with pytest.raises(PolyceptaError):
        Tracker3DConfig(giou_min=1.0)


def test_birth_needs_min_hits_and_death_after_max_age():
    config = Tracker3DConfig(min_hits=2, max_age=2, confirm_on_first_frame=False)
    tracker = Tracker3D(config)
    box, score = np.array([car(0, 20)]), np.array([5.0])
    assert len(tracker.update(Frame3D(box, score)).track_id) == 0  # tentative
    assert tracker.update(Frame3D(box, score)).track_id.tolist() == [1]  # confirmed
    for _ in range(3):
        tracker.update(Frame3D(np.zeros((0, 7)), np.zeros(0)))
    assert len(tracker) == 0  # missed 3 > max_age frames
    low = tracker.update(Frame3D(box, np.array([0.0])))  # below new_track_score: no birth
    assert len(low.track_id) == 0 and len(tracker) == 0


def static_car_sequence(n: int = 12) -> Sequence3D:
    """The ego drives 1 m per frame forward (+z) past a parked car at world (2, 1.6, 20)."""
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.arange(n)
    boxes = np.array([car(2.0, 20.0 - t, 0.3) for t in range(n)])
    det = Detections3D(
        np.arange(n), boxes, np.full(n, 5.0), np.zeros(n), np.zeros((n, 4)), np.full(n, "Car")
    )
    return Sequence3D("0000", det, Calibration(P2, np.eye(3), np.eye(3, 4)), poses, SIZE)


def test_ego_motion_compensation_keeps_a_static_car_in_place():
    seq = static_car_sequence()
    config = Tracker3DConfig()
    tracker = Tracker3D(config)
    frames, _ = prepare_frames(seq, config)
    outputs, _ = track_frames(tracker, frames)
    for out in outputs:
        assert out.track_id.tolist() == [1]
        np.testing.assert_allclose(out.boxes[0, [0, 1, 2, 6]], [2.0, 1.6, 20.0, 0.3], atol=1e-9)
    np.testing.assert_allclose(tracker._mean[0, 7:], 0.0, atol=1e-9)  # no velocity

    # Without compensation the same car moves 1 m per frame towards the camera.
    off = Tracker3DConfig(ego_motion=False)
    tracker = Tracker3D(off)
    outputs, _ = track_frames(tracker, prepare_frames(seq, off)[0])
    assert {int(i) for out in outputs for i in out.track_id} == {1}
    assert tracker._mean[0, 9] == pytest.approx(-1.0, abs=0.1)


def test_second_setting_confirmation_and_keep_alive():
    view = FrameView(np.eye(4), P2, SIZE)
    config = Tracker3DConfig(max_age=1, fusion2d=Fusion2DConfig(keep_alive_iou=0.3))
    tracker = Tracker3D(config)
    box = np.array([car(0.0, 20.0)])
    box2d, valid = view.to_image(box)
    # A low-score 3D detection (0.0 < high_score) confirmed by a 2D box starts a track.
    out = tracker.update(Frame3D(box, np.array([0.0]), view, box2d, valid, np.array([True])))
    assert out.track_id.tolist() == [1]
    # Then LiDAR misses the car for 3 frames (> max_age) while the camera still sees it.
    for _ in range(3):
        empty = Frame3D(np.zeros((0, 7)), np.zeros(0), view, np.zeros((0, 4)), np.zeros(0, bool))
        empty.confirmed, empty.free_2d = np.zeros(0, bool), box2d
        out = tracker.update(empty)
        assert out.track_id.tolist() == [1] and out.det_index.tolist() == [-1]
        np.testing.assert_allclose(out.box2d, box2d)  # reported with the 2D detection
    out = tracker.update(Frame3D(box, np.array([5.0]), view, box2d, valid))
    assert out.track_id.tolist() == [1]  # the 3D detection is back: same id


# --- files: the appearance path with synthetic images, the command ------------------------

CALIB = "P2: 700 0 600 0 0 700 180 0 0 0 1 0\nR0_rect: 1 0 0 0 1 0 0 0 1\n"
CALIB += "Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0\n"


def write_kitti_root(root: Path, n: int = 4, images: bool = False) -> Path:
    """A tiny KITTI-like root: two cars driving away, static ego, optional images."""
    (root / "calib").mkdir(parents=True)
    (root / "pose").mkdir()
    (root / "det").mkdir()
    (root / "gt").mkdir()
    (root / "calib" / "0000.txt").write_text(CALIB)
    (root / "pose" / "0000.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * n)
    lines = []
    for t in range(n):
        for x in (-3.0, 3.0):
            z = 15.0 + 0.5 * t
            lines.append(f"{t} Car -1 -1 0 0 0 1 1 1.5 1.7 4.0 {x} 1.6 {z} 0.0 5.0")
    (root / "det" / "0000.txt").write_text("\n".join(lines) + "\n")
    (root / "gt" / "evaluate_tracking.seqmap.val").write_text(f"0000 empty 000000 {n:06d}\n")
    if images:
        folder = root / "image_02" / "0000"
        folder.mkdir(parents=True)
        rng = np.random.default_rng(0)
        for t in range(n):
            image = rng.integers(0, 255, (SIZE[1], SIZE[0], 3), dtype=np.uint8)
            cv2.imwrite(str(folder / f"{t:06d}.png"), image)
    return root


class CountingCue:
    """Wraps a cue and counts the boxes it was asked to embed."""

    def __init__(self, inner):
        self.inner, self.observed = inner, []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def observe(self, image, det_boxes):
        self.observed.append((image.shape, np.array(det_boxes)))
        return self.inner.observe(image, det_boxes)


def test_appearance_path_with_images(tmp_path):
    from polycepta.embedding.embedder import make_embedder
    from polycepta.tracking.cues import NoAppearance, make_cue

    root = write_kitti_root(tmp_path / "kitti", images=True)
    embedder = make_embedder(backend="torch", random_init=True, threads=1)
    cue = CountingCue(make_cue("reid", embedder))
    seq = load_sequence3d(root, root / "det", "0000", images=root)
    lines, _, _ = run_sequence(seq, Tracker3D(Tracker3DConfig(), cue))
    # every frame's two projected boxes were embedded from the image (gamma_p = 1) ...
    assert len(cue.observed) == 4
    assert all(shape == (375, 1242, 3) and len(b) == 2 for shape, b in cue.observed)
    emb, exists = cue.inner.track_appearance(np.array([1, 2]))
    assert exists.all() and emb.shape == (2, 576)
    # ... and the result equals the motion-only one (well separated cars, gamma_p = 0)
    plain = load_sequence3d(root, root / "det", "0000")
    motion_only, _, _ = run_sequence(plain, Tracker3D(Tracker3DConfig(), NoAppearance()))
    assert lines == motion_only
    assert {line.split()[1] for line in lines} == {"1", "2"}
    # Prepared frames name their images; each is decoded only when its frame is tracked.
    prepared, _ = prepare_frames(seq, Tracker3DConfig(), load_images=True)
    assert all(f.image is None and f.image_path.is_file() for f in prepared)


def test_track3d_command_writes_kitti_results(tmp_path, capsys):
    root = write_kitti_root(tmp_path / "kitti")
    out = tmp_path / "out"
    # four frames: too short for the generic preset's ghost removal, switched off here
    argv = ["track3d", str(root), "--det3d", str(root / "det"), "--min-track-evidence", "0"]
    code = main([*argv, "--out", str(out)])
    assert code == 0
    lines = (out / "data" / "0000.txt").read_text().splitlines()
    fields = lines[0].split()
    assert len(lines) == 8 and len(fields) == 18 and fields[2] == "Car"
    # bottom centre (-3, 1.6, 15), 4 x 1.7 x 1.5: 2D box from the projected corners
    x1, _, _, y2 = map(float, fields[6:10])
    assert x1 == pytest.approx(600 + 700 * -5 / 14.15, abs=0.01)
    assert y2 == pytest.approx(180 + 700 * 1.6 / 14.15, abs=0.01)
    assert "frames/s" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["track3d", str(root), "--det3d", str(root / "det"), "--cost", "giou"])
    assert main(["track3d", str(root), "--det3d", str(root / "nowhere")]) == 2
    capsys.readouterr()
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    assert main(["track3d", str(root), "--det3d", str(root / "det"), "--out", str(a_file)]) == 2
    assert "is a file; name a folder" in capsys.readouterr().err  # before any tracking


def test_end_to_end_on_a_kitti_val_sequence(shared_data, tmp_path):
    from polycepta.eval.metrics import evaluate

    root = shared_data / "KITTI-tracking"
    if not (root / "det" / "pointrcnn").is_dir():
        pytest.skip(f"KITTI 3D detections not found under {root}")
    seq = load_sequence3d(root, root / "det" / "pointrcnn", "0001")
    lines, seconds, frames = run_sequence(seq, Tracker3D())
    assert frames == 447 and frames / seconds > 300  # loose: CI machines are slow
    result_dir = tmp_path / "res"
    result_dir.mkdir()
    (result_dir / "0001.txt").write_text("\n".join(lines) + "\n")
    scores = evaluate([root / "gt" / "label_02" / "0001.txt"], {"r": result_dir}, kitti=True)
    combined = scores.combined("r")
    assert combined["HOTA"] > 60 and combined["IDSW"] < 30


def test_eval_scores_track3d_results_with_a_seqmap(tmp_path, capsys):
    root = write_kitti_root(tmp_path / "kitti")
    out = tmp_path / "out"
    argv = ["track3d", str(root), "--det3d", str(root / "det"), "--min-track-evidence", "0"]
    assert main([*argv, "--out", str(out)]) == 0
    results = (out / "data" / "0000.txt").read_text().splitlines()
    labels = root / "gt" / "label_02"
    labels.mkdir()
    # the results as ground truth (17 columns: no score); 0001 is not in the val seqmap
    (labels / "0000.txt").write_text("".join(" ".join(r.split()[:17]) + "\n" for r in results))
    (labels / "0001.txt").write_text(results[0].rsplit(" ", 1)[0] + "\n")
    seqmap = root / "gt" / "evaluate_tracking.seqmap.val"
    args = ["eval", str(root / "gt"), str(out / "data"), "--benchmark", "KITTI"]
    capsys.readouterr()
    assert main([*args, "--seqmap", str(seqmap), "--json", str(tmp_path / "s.json")]) == 0
    scores = json.loads((tmp_path / "s.json").read_text())
    assert "0001" not in capsys.readouterr().out
    assert list(scores["protocols"]) == ["0000"]
    assert scores["results"]["data"]["COMBINED"]["HOTA"] == pytest.approx(100.0)
    assert main(args) == 2  # without the seqmap, 0001 has no result file
    assert main([*args[:2], str(out / "data"), "--seqmap", str(seqmap)]) == 2  # KITTI only


def test_detections_beyond_the_ego_poses_name_their_line(tmp_path):
    from polycepta.structures import InputError

    root = write_kitti_root(tmp_path / "kitti")
    det = root / "det" / "0000.txt"
    lines = det.read_text().splitlines()
    lines[4] = lines[4].replace("2 Car", "9 Car", 1)  # frame 9 of 4 posed frames
    det.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"0000\.txt:5: frame 9 is beyond the 4 ego poses"):
        load_sequence3d(root, root / "det", "0000")
    det2d = tmp_path / "det2d"
    det2d.mkdir()
    (det2d / "0000.txt").write_text("0,10,10,50,50,0.9\n7,10,10,50,50,0.9\n")
    write_kitti_root(tmp_path / "kitti2")
    with pytest.raises(InputError, match=r"det2d/0000\.txt:2: frame 7 is beyond the 4 ego"):
        load_sequence3d(tmp_path / "kitti2", tmp_path / "kitti2" / "det", "0000", det2d)
