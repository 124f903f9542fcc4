"""Synthetic sequences: determinism, file round trip, geometry and the crossing scenario."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from polycepta.data.synthetic import (
    SyntheticConfig,
    box_visibility,
    crossing_scenario,
    render_sequence,
    simulate_objects,
    write_sequence,
)
from polycepta.io import check_images, clip_to_image, load_sequence, read_image
from polycepta.structures import InputError

SMALL = SyntheticConfig(name="SYN-T", n_frames=30, width=320, height=240, seed=7)


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}  # fmt: skip


def test_written_sequence_loads_and_matches_render(synthetic_sequence):
    seq = load_sequence(synthetic_sequence)
    check_images(seq.info)
    assert (seq.info.length, seq.info.width, seq.info.height) == (30, 320, 240)
    frames, gt, det = render_sequence(SyntheticConfig(name="SYN-TEST", n_frames=30, width=320,
                                                      height=240, seed=7))  # fmt: skip
    clipped, dropped = clip_to_image(gt, 320, 240)
    assert not dropped.any()  # every gt row meets the image
    for name in ("frame", "track_id", "box", "score", "cls", "visibility"):
        np.testing.assert_allclose(getattr(seq.gt, name), getattr(clipped, name), atol=1e-9)
    assert seq.det.score.min() >= 0 and seq.det.score.max() <= 1  # auto rule: unchanged
    for name in ("frame", "box", "score"):
        np.testing.assert_allclose(getattr(seq.det, name), getattr(det, name), atol=1e-9)
    image = read_image(seq.info.image_path(5))
    rendered = frames.render(5)
    assert np.abs(image.astype(int) - rendered).mean() < 8  # JPEG loss of grain and noise only


def test_deterministic_files(tmp_path):
    a = files_of(write_sequence(tmp_path / "a", SMALL))
    b = files_of(write_sequence(tmp_path / "b", SMALL))
    assert a == b
    assert len([k for k in a if k.startswith("img1/")]) == 30
    c = files_of(write_sequence(tmp_path / "c", replace(SMALL, seed=8)))
    assert c["gt/gt.txt"] != a["gt/gt.txt"]


def test_overwrite(tmp_path):
    write_sequence(tmp_path, SMALL)
    with pytest.raises(InputError, match="already exists"):
        write_sequence(tmp_path, SMALL)
    folder = write_sequence(tmp_path, replace(SMALL, n_frames=10), overwrite=True)
    assert len(list((folder / "img1").iterdir())) == 10
    check_images(load_sequence(folder).info)


def test_gt_properties():
    config = replace(SMALL, n_frames=120, enter_rate=0.1, leave_rate=0.02)
    _, gt, _ = render_sequence(config)
    assert (gt.visibility >= 0).all() and (gt.visibility <= 1).all()
    assert (gt.visibility < 0.5).any()  # objects do occlude one another
    assert (gt.score == 1).all() and (gt.cls == 1).all()
    width = gt.box[:, 2] - gt.box[:, 0]
    height = gt.box[:, 3] - gt.box[:, 1]
    assert 0.3 < np.median(width / height) < 0.5  # pedestrian-like
    # Objects enter and leave through the borders: an id first seen after frame 1, or last
    # seen before the end, is then within one step of leaving the image.
    max_step = 2 * config.speed * 2
    inside_margin = np.minimum.reduce(
        [gt.box[:, 2], gt.box[:, 3], config.width - gt.box[:, 0], config.height - gt.box[:, 1]]
    )
    entries = exits = 0
    for ident in np.unique(gt.track_id):
        rows = np.flatnonzero(gt.track_id == ident)
        first, last = rows[np.argmin(gt.frame[rows])], rows[np.argmax(gt.frame[rows])]
        if gt.frame[first] > 1:
            entries += 1
            assert inside_margin[first] <= max_step
        if gt.frame[last] < config.n_frames:
            exits += 1
            assert inside_margin[last] <= max_step
        assert np.all(np.diff(np.sort(gt.frame[rows])) == 1)  # no gaps: one visit each
    assert entries > 0 and exits > 0


def test_box_visibility_hand_computed():
    box = np.array([[[0, 0, 10, 10], [5, 0, 15, 10], [20, 0, 30, 10]]])  # (1, 3, 4)
    alive = np.array([[True, True, False]])
    depth = np.array([1.0, 0.0, 2.0])  # object 0 is in front of object 1
    visibility = box_visibility(box, alive, depth, width=12, height=10)
    # Object 1 keeps columns 10 and 11 (the image ends at 12): 20 of its 100 pixels.
    np.testing.assert_allclose(visibility, [[1.0, 0.2, 0.0]])


def test_noise_free_detections_are_the_visible_gt():
    config = replace(SMALL, miss_rate=0, fp_rate=0, det_noise_std=0)
    _, gt, det = render_sequence(config)
    visible, _ = clip_to_image(gt.select(gt.visibility >= config.det_min_visibility), 320, 240)
    assert len(det) == len(visible)
    order = np.lexsort((*visible.box.T[::-1], visible.frame))
    det_order = np.lexsort((*det.box.T[::-1], det.frame))
    np.testing.assert_allclose(det.box[det_order], visible.box[order])


def test_detection_noise_misses_and_false_positives():
    config = replace(SMALL, n_frames=200, miss_rate=0.2, fp_rate=1.0)
    _, gt, det = render_sequence(config)
    assert (det.score >= 0).all() and (det.score <= 1).all()
    assert (det.box[:, :2] >= 0).all() and (det.box[:, 2] <= 320).all()
    assert (det.box[:, 3] <= 240).all()
    for f in (1, 50, 100):  # sorted by falling score within a frame
        assert np.all(np.diff(det.at(f).score) <= 0)
    detectable = int((gt.visibility >= config.det_min_visibility).sum())
    n_false = len(det) - detectable * (1 - config.miss_rate)
    assert 150 < n_false < 250  # about fp_rate per frame, 200 frames


def test_config_validation():
    with pytest.raises(ValueError, match="n_frames"):
        SyntheticConfig(n_frames=0)
    with pytest.raises(ValueError, match="miss_rate"):
        SyntheticConfig(miss_rate=1.5)
    with pytest.raises(ValueError, match="min_height"):
        SyntheticConfig(min_height=0.5, max_height=0.2)


# --------------------------------------------------------------------------- crossings


@pytest.fixture(scope="module")
def crossing():
    config = crossing_scenario(0)
    _, gt, det = render_sequence(config)
    return config, simulate_objects(config), gt, det


def test_crossing_pairs_look_different_and_overlap(crossing):
    config, objects, _, _ = crossing
    meets = np.unique(objects.crossing_meet[objects.crossing_meet >= 0])
    assert len(meets) == config.crossings
    for meet in meets:
        a, b = np.flatnonzero(objects.crossing_meet == meet)
        colour_a = objects.textures[a].reshape(-1, 3).mean(axis=0)
        colour_b = objects.textures[b].reshape(-1, 3).mean(axis=0)
        assert np.linalg.norm(colour_a - colour_b) > 25
        box_a, box_b = objects.box[meet, a], objects.box[meet, b]
        inter = np.prod(
            np.clip(np.minimum(box_a[2:], box_b[2:]) - np.maximum(box_a[:2], box_b[:2]), 0, None)
        )
        union = np.prod(box_a[2:] - box_a[:2]) + np.prod(box_b[2:] - box_b[:2]) - inter
        assert inter / union > 0.6  # nearly the same box where they meet
        assert objects.visibility[meet, [a, b]].min() < config.det_min_visibility


def test_motion_alone_swaps_bouncing_pairs(crossing):
    """Extrapolating each object at constant velocity across the hidden stretch of a crossing
    matches the pair correctly when they pass and swaps them when they turn back."""
    config, objects, _, _ = crossing
    centre_x = (objects.box[..., 0] + objects.box[..., 2]) / 2
    w = config.crossing_window
    outcomes = []
    for meet in np.unique(objects.crossing_meet[objects.crossing_meet >= 0]):
        pair = np.flatnonzero(objects.crossing_meet == meet)
        before, after = meet - w - 5, meet + w + 1
        velocity = (centre_x[meet - w - 1, pair] - centre_x[before, pair]) / (meet - w - 1 - before)
        predicted = centre_x[meet - w - 1, pair] + velocity * (after - (meet - w - 1))
        actual = centre_x[after, pair]
        cost_keep = np.abs(predicted - actual).sum()
        cost_swap = np.abs(predicted - actual[::-1]).sum()
        swapped = cost_swap < cost_keep
        late_velocity = centre_x[after + 3, pair] - centre_x[after, pair]
        bounced = bool(np.all(np.sign(late_velocity) != np.sign(velocity)))
        assert swapped == bounced
        outcomes.append(bounced)
    assert any(outcomes) and not all(outcomes)  # both kinds happen


def test_crossings_lose_detections_near_the_meeting(crossing):
    config, objects, gt, det = crossing
    meet = objects.crossing_meet[gt.track_id - 1]
    near = (meet >= 0) & (np.abs(gt.frame - 1 - meet) <= config.crossing_window)
    assert near.sum() > 0
    # Around meetings, far fewer gt objects have a detection than elsewhere.
    from_near = detection_rate(gt.select(near), det)
    from_far = detection_rate(gt.select(~near & (gt.visibility >= 0.9)), det)
    assert from_near < 0.5 * from_far


def detection_rate(gt, det) -> float:
    """Share of gt boxes with a detection of IoU > 0.5 in the same frame."""
    hits = 0
    for f in np.unique(gt.frame):
        g, d = gt.at(f).box, det.at(f).box
        if len(d) == 0:
            continue
        lo = np.maximum(g[:, None, :2], d[None, :, :2])
        hi = np.minimum(g[:, None, 2:], d[None, :, 2:])
        inter = np.prod(np.clip(hi - lo, 0, None), axis=2)
        area_g = np.prod(g[:, 2:] - g[:, :2], axis=1)[:, None]
        area_d = np.prod(d[:, 2:] - d[:, :2], axis=1)[None, :]
        hits += int(((inter / (area_g + area_d - inter)) > 0.5).any(axis=1).sum())
    return hits / len(gt)


def test_panning_camera_moves_the_scene_against_the_camera():
    import dataclasses

    from polycepta.data.synthetic import render_sequence
    from polycepta.data.synthetic_config import SyntheticConfig, camera_offset

    still = SyntheticConfig(
        n_frames=30,
        n_objects=1,
        enter_rate=0.0,
        fp_rate=0.0,
        leave_rate=0.0,
        seed=3,
        speed=1.0,
        pixel_noise_std=0.0,
    )
    panned = dataclasses.replace(still, pan_amplitude=40.0, pan_period=40.0)
    offset = camera_offset(panned)
    assert offset[0] == 0 and offset[10] == 40 and offset[20] == 0 and offset[29] == -40
    a, b = render_sequence(still), render_sequence(panned)
    both = np.intersect1d(a.gt.frame, b.gt.frame)
    assert len(both) >= 10
    for frame in both:
        box_a, box_b = a.gt.box[a.gt.frame == frame][0], b.gt.box[b.gt.frame == frame][0]
        np.testing.assert_allclose(box_b[[0, 2]], box_a[[0, 2]] - offset[frame - 1])
        np.testing.assert_allclose(box_b[[1, 3]], box_a[[1, 3]])
    # The background pans with the camera: frame 11 shows frame 1's columns moved 40 px left.
    empty = dataclasses.replace(panned, n_objects=0)
    frames = render_sequence(empty).frames
    np.testing.assert_array_equal(frames.render(11)[:, :-40], frames.render(1)[:, 40:])
    # Without a pan the sequence is what it always was.
    np.testing.assert_array_equal(
        render_sequence(dataclasses.replace(still, pan_period=7.0)).frames.render(5),
        a.frames.render(5),
    )
