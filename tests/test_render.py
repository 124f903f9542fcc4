"""Rendering results onto frames: colours, drawing, GIF / video / folder outputs."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from polycepta.io import ImageFolderSource, VideoSource, read_image, read_seqinfo
from polycepta.render import sinks
from polycepta.render.config import RenderConfig
from polycepta.render.draw import (
    TEXT_PAD_PX,
    TrackPainter,
    draw_tracks,
    id_colour,
    id_colours,
    side_by_side,
)
from polycepta.render.render import render_comparison, render_sequence
from polycepta.render.sinks import plan_gif
from polycepta.structures import BoxTable, InputError, PolyceptaError

W, H, N_FRAMES, FPS = 320, 240, 10, 25
NO_TRAIL = RenderConfig(trail_length=0)


def table(frames, ids, boxes, scores=None) -> BoxTable:
    n = len(frames)
    return BoxTable(
        frame=np.asarray(frames),
        track_id=np.asarray(ids),
        box=np.asarray(boxes, dtype=np.float64).reshape(n, 4),
        score=np.ones(n) if scores is None else np.asarray(scores),
        cls=np.full(n, -1),
        visibility=np.ones(n),
    )


def frame_image(frame: int) -> np.ndarray:
    """(H, W, 3) grey-ish frame whose level depends on the frame (so frames differ)."""
    image = np.empty((H, W, 3), np.uint8)
    image[:] = (60 + 10 * frame, 90, 120)
    image[:, ::16] = 200  # vertical lines give the encoders some detail
    return image


@pytest.fixture
def sequence(tmp_path) -> Path:
    """A 10-frame 320x240 MOTChallenge-style sequence folder (PNG, so pixels are exact)."""
    root = tmp_path / "SEQ"
    (root / "img1").mkdir(parents=True)
    for f in range(1, N_FRAMES + 1):
        path = root / "img1" / f"{f:06d}.png"
        assert cv2.imwrite(str(path), cv2.cvtColor(frame_image(f), cv2.COLOR_RGB2BGR))
    (root / "seqinfo.ini").write_text(
        f"[Sequence]\nname=SEQ\nimDir=img1\nframeRate={FPS}\nseqLength={N_FRAMES}\n"
        f"imWidth={W}\nimHeight={H}\nimExt=.png\n"
    )
    return root


@pytest.fixture
def results() -> BoxTable:
    """Two ids walking right 10 px per frame over all frames, a third in frames 4-6 only."""
    frames, ids, boxes = [], [], []
    for f in range(1, N_FRAMES + 1):
        frames += [f, f]
        ids += [1, 2]
        boxes += [[10 + 10 * f, 30, 50 + 10 * f, 110], [20 + 10 * f, 130, 60 + 10 * f, 220]]
    for f in (4, 5, 6):
        frames.append(f)
        ids.append(7)
        boxes.append([250, 20, 300, 100])
    return table(frames, ids, boxes)


def leftovers(folder: Path) -> list[str]:
    """Temporary files a render left next to its output."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# --------------------------------------------------------------------------- colours


def test_id_colours_hand_computed():
    # id 0: hue 0, saturation 0.5, value 1 -> (255, 127.5, 127.5); id 2: hue 2 * 0.618.. mod 1
    # = 0.236 (85.0 deg), saturation 1, value 0.9 -> (0.9 * (1 - 0.4164), 0.9, 0) * 255.
    assert id_colour(0) == (255, 128, 128)
    assert id_colour(2) == (134, 230, 0)
    assert id_colours(np.array([0, 2])).tolist() == [[255, 128, 128], [134, 230, 0]]


def test_id_colours_same_in_another_process():
    ids = [*range(-3, 60), 10**6, 2**40]
    here = [list(id_colour(i)) for i in ids]
    code = (
        f"from polycepta.render.draw import id_colour; print([list(id_colour(i)) for i in {ids}])"
    )
    other = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert eval(other) == here


def test_id_colours_distinct_for_first_50_ids():
    rgb = id_colours(np.arange(1, 51)).astype(np.float64)
    distance = np.linalg.norm(rgb[:, None] - rgb[None], axis=-1)
    np.fill_diagonal(distance, np.inf)
    assert distance.min() > 40
    # Consecutive ids, the ones most often on screen together, are far apart.
    assert np.linalg.norm(np.diff(rgb, axis=0), axis=1).min() > 100


# --------------------------------------------------------------------------- drawing


def test_box_border_has_id_colour_and_interior_is_untouched():
    image = np.zeros((200, 200, 3), np.uint8)
    boxes = np.array([[40, 60, 90, 110], [120, 100, 180, 190]], dtype=np.float64)
    drawn = draw_tracks(image, boxes, np.array([3, 8]), NO_TRAIL)
    assert image.max() == 0  # the input is not modified
    for (x1, y1, x2, y2), track_id in zip(boxes.astype(int), (3, 8), strict=True):
        colour = id_colour(track_id)
        y_mid, x_mid = (y1 + y2) // 2, (x1 + x2) // 2
        for y, x in [(y_mid, x1), (y_mid, x2), (y2, x_mid), (y_mid, x1 + 1), (y_mid, x2 - 1)]:
            assert tuple(drawn[y, x]) == colour, (track_id, y, x)
        assert drawn[y_mid, x_mid].max() == 0
        assert drawn[y_mid, x1 - 3].max() == 0  # thickness 2 does not reach 3 px out
    # The id tag sits above the box on a background of the id colour (its left padding).
    pad_x, pad_y = 40 - 1 + TEXT_PAD_PX // 2, 60 - 2
    assert tuple(drawn[pad_y, pad_x]) == id_colour(3)


def test_tag_moves_inside_when_box_touches_the_top():
    drawn = draw_tracks(np.zeros((100, 100, 3), np.uint8), [[20, 0, 60, 60]], [5], NO_TRAIL)
    assert tuple(drawn[5, 20]) == id_colour(5)  # filled tag below the top edge
    assert tuple(drawn[40, 20]) == id_colour(5)  # the box border
    assert drawn[40, 40].max() == 0


def test_score_widens_the_tag():
    image = np.zeros((100, 160, 3), np.uint8)
    colour = np.array(id_colour(4))

    def tag_pixels(show_score: bool) -> int:
        config = replace(NO_TRAIL, show_score=show_score)
        drawn = draw_tracks(image, [[10, 50, 40, 90]], [4], config, scores=[0.93])
        return int((drawn[:50] == colour).all(axis=-1).sum())

    assert tag_pixels(True) > 2 * tag_pixels(False) > 0


def test_far_off_boxes_do_not_break_drawing():
    drawn = draw_tracks(np.zeros((50, 50, 3), np.uint8), [[-1e12, 10, 1e12, 30]], [1], NO_TRAIL)
    assert tuple(drawn[10, 25]) == id_colour(1)  # top edge crosses the whole image


def test_caption_top_left():
    image = np.full((100, 200, 3), 128, np.uint8)
    drawn = draw_tracks(image, np.zeros((0, 4)), np.zeros(0, int), NO_TRAIL, label="cue  frame 3")
    corner = drawn[:20, :100]
    assert tuple(drawn[0, 0]) == (0, 0, 0)
    assert (corner == 255).all(axis=-1).any()  # white text
    assert (drawn[40:] == 128).all()


def test_trail_fades_from_newest_to_oldest():
    config = RenderConfig(trail_length=10, trail_thickness=3)
    xs = np.linspace(10, 190, 10)
    trail = np.stack([xs, np.full(10, 150.0)], axis=1)  # oldest first
    drawn = draw_tracks(
        np.zeros((200, 200, 3), np.uint8), np.zeros((1, 4)), [6], config, trails=[trail]
    )
    brightest = np.array(id_colour(6)).max()
    level = drawn[150].max(axis=-1) / brightest
    # Oldest segment opacity 1 - 0.85 * 9/10 = 0.235, newest 1 - 0.85 * 1/10 = 0.915.
    assert level[15] == pytest.approx(0.235, abs=0.05)
    assert level[185] == pytest.approx(0.915, abs=0.05)
    assert np.all(np.diff(level[15:186:20]) > 0)
    assert drawn[140].max() == 0 and drawn[160].max() == 0  # 3 px wide, not more


def test_painter_trails_cover_last_frames_of_the_same_id_only():
    # id 1 moves right 20 px per frame in frames 1..10 at y=50; id 2 appears only at frame 10.
    frames = [*range(1, 11), 10]
    boxes = [[20 * f, 40, 20 * f + 10, 60] for f in range(1, 11)] + [[20, 140, 30, 160]]
    config = RenderConfig(trail_length=3, trail_thickness=2, show_frame=False)
    painter = TrackPainter(table(frames, [1] * 10 + [2], boxes), config)
    drawn = painter.paint(10, np.zeros((200, 260, 3), np.uint8), np.array([1.0, 1.0]), None)
    row = drawn[50].max(axis=-1)
    centre = lambda f: 20 * f + 5  # noqa: E731
    assert row[centre(8) + 3] > 0 and row[centre(9) + 3] > 0  # trail of frames 8..10
    assert row[centre(7)] == 0  # 4 frames back: beyond the trail
    assert drawn[65:110].max() == 0  # nothing links id 2 (tag above y=140) with id 1
    # Scaling moves everything: half-size image, half coordinates.
    small = painter.paint(10, np.zeros((100, 130, 3), np.uint8), np.array([0.5, 0.5]), None)
    assert tuple(small[25, 100]) == id_colour(1)  # left edge of the box at x=200 -> 100


def test_side_by_side_shape_and_gap():
    a = np.full((100, 160, 3), 10, np.uint8)
    b = np.full((50, 60, 3), 250, np.uint8)
    out = side_by_side([a, b], ["none", "polycepta"])
    assert out.shape == (100, 160 + 4 + 120, 3)
    assert (out[60:, 160:164] == 32).all()
    assert (out[60:, 164:] == 250).all()  # b resized to height 100, width 120
    assert (out[:12, :4] == 0).all()  # caption background on the first panel
    with pytest.raises(ValueError, match="labels"):
        side_by_side([a, b], ["one"])


# --------------------------------------------------------------------------- GIF planning


def test_plan_gif_downscales_then_subsamples():
    config = RenderConfig(gif_max_bytes=1_000_000, gif_min_width=200)
    per_pixel = lambda w: int(0.25 * w * w)  # noqa: E731, bytes of one frame at width w
    # Fits as it is: no change.
    assert plan_gif(per_pixel, 400, 20, 25, config) == (400, 1)  # 20 * 40 kB
    # 100 frames need 10 kB each: width 200 exactly, all frames.
    assert plan_gif(per_pixel, 800, 100, 25, config) == (200, 1)
    # 400 frames at the 200 px floor need 4 MB: every 4th frame, at the widest that fits.
    width, stride = plan_gif(per_pixel, 800, 400, 25, config)
    assert stride == 4 and width == 200
    # A fast source is thinned to at most 50 frames/s whatever the size.
    assert plan_gif(per_pixel, 100, 10, 120, config) == (100, 3)


# --------------------------------------------------------------------------- outputs


def test_gif_round_trip(sequence, results, tmp_path):
    out = render_sequence(results, read_seqinfo(sequence), tmp_path / "out.gif", progress=False)
    gif = Image.open(out)
    assert (gif.n_frames, gif.size) == (N_FRAMES, (W, H))
    assert gif.info["loop"] == 0 and gif.info["duration"] == 1000 / FPS
    gif.seek(4)  # frame 5: id 1's box is 60..100 x 30..110
    pixel = np.asarray(gif.convert("RGB"))[70, 60]
    assert np.abs(pixel.astype(int) - id_colour(1)).max() <= 12  # after palette quantisation
    assert leftovers(tmp_path) == []


def test_gif_downscale_and_budget(sequence, results, tmp_path):
    small = RenderConfig(max_width=160)
    gif = Image.open(render_sequence(results, sequence, tmp_path / "a.gif", small, False))
    assert gif.size == (160, 120)
    # A budget a fraction of the full size: downscaled to the floor, then every other frame.
    full = (tmp_path / "a.gif").stat().st_size
    tight = RenderConfig(max_width=160, gif_min_width=100, gif_max_bytes=full // 4)
    out = render_sequence(results, sequence, tmp_path / "b.gif", tight, False)
    gif = Image.open(out)
    stride = gif.info["duration"] // (1000 // FPS)  # each kept frame lasts stride frames
    assert gif.size == (100, 74) and stride > 1
    assert gif.n_frames == len(range(1, N_FRAMES + 1, stride))
    assert out.stat().st_size <= tight.gif_max_bytes * 1.1


@pytest.mark.parametrize("suffix", [".mp4", ".avi"])
def test_video_round_trip(sequence, results, tmp_path, suffix):
    config = RenderConfig(max_width=200, fps=10)
    out = render_sequence(results, sequence, tmp_path / f"v{suffix}", config, progress=False)
    capture = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, image = capture.read()
        if not ok:
            break
        frames.append(image)
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(10)
    capture.release()
    assert len(frames) == N_FRAMES
    assert frames[0].shape == (150, 200, 3)  # 320x240 scaled by 200/320
    assert leftovers(tmp_path) == []


def test_video_source_input(sequence, results, tmp_path):
    video = render_sequence(results, sequence, tmp_path / "v.mp4", NO_TRAIL, progress=False)
    out = render_sequence(
        results, VideoSource(video), tmp_path / "f", NO_TRAIL, False, frame_range=(3, 6)
    )
    assert sorted(p.name for p in out.iterdir()) == [f"{f:06d}.jpg" for f in range(3, 7)]


def test_video_writer_that_cannot_open(sequence, results, tmp_path, monkeypatch):
    monkeypatch.setattr(sinks, "VIDEO_FOURCC", "zzzz")
    with pytest.raises(PolyceptaError, match=r"cannot write \.mp4 video with the zzzz codec"):
        render_sequence(results, sequence, tmp_path / "v.mp4", progress=False)
    assert leftovers(tmp_path) == [] and not (tmp_path / "v.mp4").exists()


def test_folder_output_and_frame_range(sequence, results, tmp_path):
    out = tmp_path / "frames"
    config = RenderConfig(show_frame=False, jpeg_quality=100)
    render_sequence(results, sequence, out, config, progress=False, frame_range=(2, 5))
    assert sorted(p.name for p in out.iterdir()) == [f"{f:06d}.jpg" for f in range(2, 6)]
    assert read_image(out / "000003.jpg").shape == (H, W, 3)
    # Rendering again replaces its own frames.
    render_sequence(results, sequence, out, config, progress=False, frame_range=(7, 7))
    assert [p.name for p in out.iterdir()] == ["000007.jpg"]
    assert leftovers(tmp_path) == []
    # A folder holding anything else is never replaced.
    (out / "notes.txt").write_text("mine")
    with pytest.raises(PolyceptaError, match=r"notes\.txt"):
        render_sequence(results, sequence, out, config, progress=False)
    assert (out / "notes.txt").read_text() == "mine"


def test_frames_without_results_are_written_plain(sequence, tmp_path):
    only_frame_2 = table([2], [1], [[10, 10, 100, 100]])
    config = RenderConfig(show_frame=False, jpeg_quality=100)
    out = render_sequence(only_frame_2, sequence, tmp_path / "f", config, progress=False)
    assert len(list(out.iterdir())) == N_FRAMES
    plain = read_image(out / "000001.jpg").astype(int)
    assert np.abs(plain - frame_image(1)).mean() < 2
    boxed = read_image(out / "000002.jpg").astype(int)
    assert np.abs(boxed - frame_image(2)).mean() > 2


def test_comparison_panels(sequence, results, tmp_path):
    moved = replace(results, box=results.box + 5.0, _frame_index=None)
    config = RenderConfig(max_width=400)
    out = render_comparison(
        {"none": results, "polycepta": moved}, sequence, tmp_path / "c.mp4", config, False, (1, 4)
    )
    capture = cv2.VideoCapture(str(out))
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    size = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    capture.release()
    # Panels of (400 - 4) // 2 = 198 px (even), 240 * 198/320 = 148.5 -> 148, one 4 px gap.
    assert count == 4 and size == (2 * 198 + 4, 148)


# --------------------------------------------------------------------------- errors


def test_missing_image_names_the_file(sequence, results, tmp_path):
    (sequence / "img1" / "000004.png").unlink()
    with pytest.raises(InputError, match=r"000004\.png"):
        render_sequence(results, read_seqinfo(sequence), tmp_path / "a.gif", progress=False)
    # A plain image folder finds out only when it reaches the file: no partial output is left.
    source = ImageFolderSource(sequence / "img1")
    (sequence / "img1" / "000006.png").unlink()
    for out in (tmp_path / "b.mp4", tmp_path / "c.gif", tmp_path / "d"):
        with pytest.raises(InputError, match=r"000006\.png"):
            render_sequence(results, source, out, progress=False)
        assert not out.exists()
    assert leftovers(tmp_path) == []


def test_bad_outputs_and_ranges(sequence, results, tmp_path):
    with pytest.raises(PolyceptaError, match=r"\.webp"):
        render_sequence(results, sequence, tmp_path / "x.webp", progress=False)
    with pytest.raises(PolyceptaError, match="frame range"):
        render_sequence(results, sequence, tmp_path / "x.gif", progress=False, frame_range=(5, 2))
    with pytest.raises(PolyceptaError, match="frames end at 10"):
        render_sequence(results, sequence, tmp_path / "x.gif", progress=False, frame_range=(11, 12))
    (tmp_path / "file").write_text("x")
    with pytest.raises(PolyceptaError, match="not a folder"):
        render_sequence(results, sequence, tmp_path / "file", progress=False)
    with pytest.raises(ValueError, match="thickness"):
        RenderConfig(thickness=0)


def test_real_sequence_renders(shared_data, tmp_path):
    from polycepta.io import load_sequence

    folder = shared_data / "MOT15" / "train-first500" / "PETS09-S2L1"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    seq = load_sequence(folder, with_det=False)
    out = render_sequence(
        seq.gt, seq.info, tmp_path / "pets.gif", progress=False, frame_range=(1, 5)
    )
    gif = Image.open(out)
    assert gif.n_frames == 5 and gif.size == (768, 576)
    assert gif.info["duration"] == 140  # 7 frames/s, in the GIF's 10 ms steps
