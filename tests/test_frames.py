"""Frame sources and image checks."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import error_of
from polycepta.io import (
    ImageFolderSource,
    VideoSource,
    check_images,
    open_frames,
    read_image,
    read_seqinfo,
)
from polycepta.structures import InputError, SequenceInfo

W, H = 32, 24


def rgb_image(value: int) -> np.ndarray:
    """(H, W, 3) RGB image: red = value, green = 100, blue = 200."""
    image = np.empty((H, W, 3), np.uint8)
    image[..., 0], image[..., 1], image[..., 2] = value, 100, 200
    return image


def save(path: Path, rgb: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return path


def make_sequence(root: Path, n: int, length: int | None = None, ext: str = ".png") -> SequenceInfo:
    """A sequence folder with n images and a seqinfo.ini saying ``length`` frames."""
    for f in range(1, n + 1):
        save(root / "img1" / f"{f:06d}{ext}", rgb_image(10 * f))
    (root / "seqinfo.ini").write_text(
        f"[Sequence]\nname=S\nimDir=img1\nframeRate=25\nseqLength={length or n}\n"
        f"imWidth={W}\nimHeight={H}\nimExt={ext}\n"
    )
    return read_seqinfo(root / "seqinfo.ini")


# --------------------------------------------------------------------------- read_image


@pytest.mark.parametrize("ext", [".png", ".jpg"])
def test_read_image_is_rgb_uint8(tmp_path, ext):
    image = read_image(save(tmp_path / f"a{ext}", rgb_image(250)))
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    np.testing.assert_allclose(image[H // 2, W // 2], [250, 100, 200], atol=4)  # JPEG loss


def test_read_image_errors(tmp_path):
    assert "image not found" in str(error_of(read_image, tmp_path / "none.jpg"))
    (tmp_path / "empty.jpg").write_bytes(b"")
    assert "empty image file" in str(error_of(read_image, tmp_path / "empty.jpg"))
    (tmp_path / "text.jpg").write_text("not an image at all")
    err = error_of(read_image, tmp_path / "text.jpg")
    assert str(err) == f"{tmp_path / 'text.jpg'}: not a readable image"


@pytest.mark.parametrize(
    ("ext", "message"), [(".jpg", "truncated JPEG"), (".png", "truncated PNG")]
)
def test_truncated_images(tmp_path, ext, message):
    rng = np.random.default_rng(0)
    noisy = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)  # incompressible: long file
    path = save(tmp_path / f"full{ext}", noisy)
    data = path.read_bytes()
    cut = tmp_path / f"cut{ext}"
    cut.write_bytes(data[: len(data) * 2 // 3])
    err = error_of(read_image, cut)
    assert str(cut) in str(err) and message in str(err)
    padded = tmp_path / f"padded{ext}"
    padded.write_bytes(data + (b"\x00" * 16 if ext == ".jpg" else b""))
    assert read_image(padded).shape == (H, W, 3)


# --------------------------------------------------------------------------- folder sources


def test_image_folder_source_from_folder(tmp_path):
    for name, value in (("b.png", 2), ("a.png", 1), ("c.jpg", 3)):
        save(tmp_path / name, rgb_image(value * 50))
    (tmp_path / "notes.txt").write_text("ignored")
    source = ImageFolderSource(tmp_path)
    assert len(source) == 3
    frames = list(source)
    assert [f for f, _ in frames] == [1, 2, 3]
    np.testing.assert_allclose([im[0, 0, 0] for _, im in frames], [50, 100, 150], atol=4)


def test_image_folder_source_errors(tmp_path):
    (tmp_path / "empty").mkdir()
    assert "no images" in str(error_of(ImageFolderSource, tmp_path / "empty"))
    assert "image folder not found" in str(error_of(ImageFolderSource, tmp_path / "nope"))
    (tmp_path / "bad").mkdir()
    save(tmp_path / "bad" / "000001.png", rgb_image(1))
    (tmp_path / "bad" / "000002.png").write_text("garbage")
    source = ImageFolderSource(tmp_path / "bad")
    with pytest.raises(InputError, match=r"000002\.png: not a readable image"):
        list(source)


def test_image_folder_source_from_sequence(tmp_path):
    info = make_sequence(tmp_path, 4)
    source = ImageFolderSource(info)
    assert len(source) == 4
    assert source.read(3)[0, 0, 0] == 30
    with pytest.raises(IndexError):
        source.read(5)
    (tmp_path / "img1" / "000003.png").unlink()
    err = error_of(ImageFolderSource, info)
    assert err.path == tmp_path / "img1" / "000003.png" and "1 of 4 missing" in str(err)


def test_sequence_source_checks_image_size(tmp_path):
    info = make_sequence(tmp_path, 2)
    save(tmp_path / "img1" / "000002.png", np.zeros((H + 1, W, 3), np.uint8))
    with pytest.raises(InputError, match=rf"000002\.png: image is {W}x{H + 1}, seqinfo\.ini says"):
        list(ImageFolderSource(info))


def test_sequence_without_image_folder():
    info = SequenceInfo("S", 25.0, 3, W, H, image_dir=None)
    assert "no image folder" in str(error_of(ImageFolderSource, info))
    assert "no image folder" in str(error_of(check_images, info))


# --------------------------------------------------------------------------- check_images


def test_check_images_agreement(tmp_path):
    check_images(make_sequence(tmp_path, 3))


def test_check_images_missing_frame(tmp_path):
    info = make_sequence(tmp_path, 3, length=4)
    err = error_of(check_images, info)
    assert "seqLength=4 but 1 of those images are missing (first: 000004.png)" in str(err)


def test_check_images_extra_images(tmp_path):
    info = make_sequence(tmp_path, 4, length=2)
    assert "holds 4 .png images but seqinfo.ini says seqLength=2" in str(
        error_of(check_images, info)
    )
    check_images(info, allow_extra=True)  # a sequence cut short on purpose


def test_check_images_size(tmp_path):
    info = replace(make_sequence(tmp_path, 2), width=W + 8)
    err = error_of(check_images, info)
    assert err.path.name == "000001.png"
    assert f"image is {W}x{H}, seqinfo.ini says {W + 8}x{H}" in str(err)


def test_check_images_real(shared_data):
    root = shared_data / "MOT16/train/MOT16-09"
    if not root.is_dir():
        pytest.skip(f"{root} not present")
    info = read_seqinfo(root)
    check_images(info)
    assert read_image(info.image_path(1)).shape == (1080, 1920, 3)
    err = error_of(check_images, replace(info, length=600))
    assert "seqLength=600 but 75 of those images are missing (first: 000526.jpg)" in str(err)


# --------------------------------------------------------------------------- video


def write_video(path: Path, n: int) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (W, H))
    assert writer.isOpened()
    for f in range(n):
        writer.write(cv2.cvtColor(rgb_image(40 * f), cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def test_video_source(tmp_path):
    source = VideoSource(write_video(tmp_path / "clip.avi", 4))
    assert len(source) == 4 and source.frame_rate == pytest.approx(10.0)
    assert (source.width, source.height) == (W, H)
    frames = list(source)
    assert [f for f, _ in frames] == [1, 2, 3, 4]
    assert frames[0][1].shape == (H, W, 3) and frames[0][1].dtype == np.uint8
    np.testing.assert_allclose(
        [im[H // 2, W // 2, 0] for _, im in frames], [0, 40, 80, 120], atol=8
    )
    assert len(list(source)) == 4  # iterable again


def test_video_source_errors(tmp_path):
    assert "video file not found" in str(error_of(VideoSource, tmp_path / "none.mp4"))
    (tmp_path / "fake.mp4").write_text("not a video")
    assert "OpenCV cannot open this video" in str(error_of(VideoSource, tmp_path / "fake.mp4"))


# --------------------------------------------------------------------------- open_frames


def test_open_frames_dispatch(tmp_path):
    info = make_sequence(tmp_path / "seq", 2)
    assert isinstance(open_frames(info), ImageFolderSource)
    by_folder = open_frames(tmp_path / "seq")
    assert isinstance(by_folder, ImageFolderSource) and by_folder.info == info
    assert open_frames(tmp_path / "seq" / "img1").info is None
    assert isinstance(open_frames(write_video(tmp_path / "v.avi", 2)), VideoSource)
    (tmp_path / "x.txt").write_text("")
    assert "expected a sequence or image folder or a video" in str(
        error_of(open_frames, tmp_path / "x.txt")
    )
    assert "no such file" in str(error_of(open_frames, tmp_path / "missing.avi"))


def test_broken_video_gives_one_line_and_no_ffmpeg_log(tmp_path):
    import subprocess
    import sys

    video = tmp_path / "broken.mp4"
    video.write_bytes(b"not a video at all")
    code = (
        "from polycepta.io.frames import VideoSource\n"
        f"try:\n    VideoSource({str(video)!r})\nexcept Exception as exc:\n    print(exc)\n"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k != "OPENCV_FFMPEG_LOGLEVEL"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert "cannot open this video" in done.stdout
    assert done.stderr == ""  # FFmpeg's "moov atom not found" would land here


def test_read_ahead_keeps_order_overlaps_work_and_raises_at_the_item():
    import threading
    import time

    from polycepta.io.frames import read_ahead

    assert [(i, v) for i, v in read_ahead(range(6), lambda i: i * i)] == [
        (i, i * i) for i in range(6)
    ]
    started = time.perf_counter()
    for _ in read_ahead(range(8), lambda i: time.sleep(0.05)):
        time.sleep(0.05)  # the caller's work on the previous frame
    assert time.perf_counter() - started < 0.7  # serial: 0.8 s; overlapped: about 0.45 s

    def load(i):
        if i == 3:
            raise ValueError("bad frame 3")
        return i

    seen = []
    with pytest.raises(ValueError, match="bad frame 3"):
        for item, _ in read_ahead(range(10), load):
            seen.append(item)
    assert seen == [0, 1, 2]
    before = threading.active_count()
    for item, _ in read_ahead(range(1000), lambda i: i):
        if item == 2:
            break  # leaving early stops the reader
    time.sleep(0.05)
    assert threading.active_count() <= before


def test_read_image_decodes_smaller_on_request(tmp_path):
    path = save(tmp_path / "a.jpg", rgb_image(250))
    half = read_image(path, reduce=2)
    assert half.shape == (-(-H // 2), -(-W // 2), 3)
    np.testing.assert_allclose(half[H // 4, W // 4], [250, 100, 200], atol=6)
    with pytest.raises(ValueError, match="reduce"):
        read_image(path, reduce=3)
