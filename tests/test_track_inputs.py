"""`polycepta track`'s inputs are checked before any model loads; videos of any suffix OpenCV
reads; detections past a video's end; model-file errors that name the file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from polycepta.cli import main
from polycepta.io.mot import read_results

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")  # the legacy exporter
FRAME_H, FRAME_W = 64, 128


def _video(path, n=3):
    """An MJPG AVI of ``n`` black frames, named ``path`` whatever its suffix."""
    avi = path.with_name("written.avi")
    writer = cv2.VideoWriter(str(avi), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (FRAME_W, FRAME_H))
    for _ in range(n):
        writer.write(np.zeros((FRAME_H, FRAME_W, 3), np.uint8))
    writer.release()
    return avi.rename(path)


def _det(path, frames):
    path.write_text("".join(f"{f},-1,40,10,20,40,0.9,-1,-1,-1\n" for f in frames))
    return path


def _run_fresh(tmp_path, argv):
    """`polycepta ARGV` in a fresh interpreter with an empty cache folder: (exit status,
    stderr, whether torch was imported, seconds, files written in the cache)."""
    cache = tmp_path / "cache"
    cache.mkdir()
    code = (
        "import sys, json; from polycepta.cli import main; rc = main(json.loads(sys.argv[1])); "
        "print(json.dumps([rc, 'torch' in sys.modules]))"
    )
    env = {**os.environ, "XDG_CACHE_HOME": str(cache)}
    env.pop("ORT_DISABLE_TELEMETRY", None)
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", code, json.dumps(argv)], capture_output=True, text=True, env=env
    )
    seconds = time.perf_counter() - start
    rc, torch_loaded = json.loads(done.stdout.strip().splitlines()[-1])
    return rc, done.stderr, torch_loaded, seconds, sorted(cache.rglob("*"))


def test_a_missing_input_is_refused_at_once_with_nothing_cached(tmp_path):
    rc, err, torch_loaded, seconds, written = _run_fresh(tmp_path, ["track", "/nonexistent"])
    assert rc == 2 and "/nonexistent: no such file or folder" in err
    assert not torch_loaded and written == []  # no backbone loaded, no ONNX export cached
    assert seconds < 10  # 0.7 s on the 2-core development machine (under 2 s asked)


def test_a_bad_detections_file_is_refused_before_the_backbone_loads(tmp_path, synthetic_sequence):
    bad = tmp_path / "det.txt"
    bad.write_text("1,-1,10,10,20,40,0.9\n2,-1,10,10,twenty,40,0.9\n")
    argv = ["track", str(synthetic_sequence), "--det", str(bad), "--out", str(tmp_path / "r")]
    rc, err, torch_loaded, _, written = _run_fresh(tmp_path, argv)
    assert rc == 2 and f"{bad}:2:" in err
    assert not torch_loaded and written == []


def test_onnxruntime_writes_nothing_into_the_cache_folder(tmp_path):
    pytest.importorskip("onnxruntime")
    video = _video(tmp_path / "clip.avi")
    model = tmp_path / "not_a_detector.onnx"
    model.write_bytes(b"not an onnx model")
    argv = ["track", str(video), "--detector", str(model), "--cue", "none", "--quiet"]
    rc, err, _, _, written = _run_fresh(tmp_path, argv)
    assert rc == 2 and str(model) in err  # onnxruntime was loaded to read it
    assert written == []  # no Microsoft/DeveloperTools/... device id


@pytest.mark.parametrize("name", ["clip.m4v", "clip.MOV", "clip.data"])
def test_a_video_of_any_suffix_opencv_reads_is_tracked(tmp_path, name, capsys):
    video, out = _video(tmp_path / name), tmp_path / "r.txt"
    det = _det(tmp_path / "det.txt", [1, 2, 3])
    argv = ["track", str(video), "--det", str(det), "--cue", "none", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    assert list(read_results(out).frame) == [1, 2, 3]
    # The score rule is printed for a video as for a sequence.
    assert "clip: detection scores: no score cut; scores unchanged" in capsys.readouterr().out


def test_a_file_that_is_no_video_lists_what_is_accepted(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("hello\n")
    assert main(["track", str(notes), "--cue", "none"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(notes) in err
    assert ".mp4" in err and ".m4v" in err and "any format OpenCV reads" in err
    assert "seqinfo.ini" in err


def test_detections_past_the_videos_end_are_dropped_with_a_warning(tmp_path, capsys):
    video, out = _video(tmp_path / "clip.avi", n=3), tmp_path / "r.txt"
    det = _det(tmp_path / "det.txt", [1, 2, 3, 4, 5, 5])
    argv = ["track", str(video), "--det", str(det), "--cue", "none", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    assert list(read_results(out).frame) == [1, 2, 3]
    err = capsys.readouterr().err
    assert "3 detection rows of frames 4..5 lie past the video's last frame 3" in err


def test_a_non_yolo_onnx_detector_is_refused_naming_the_file(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    pytest.importorskip("onnxruntime")

    class Flat(torch.nn.Module):
        def forward(self, x):
            return x.mean(dim=(2, 3))  # (1, 3): no YOLO layout

    model = tmp_path / "classifier.onnx"
    torch.onnx.export(Flat(), (torch.zeros(1, 3, 32, 32),), str(model), dynamo=False)
    video = _video(tmp_path / "clip.avi")
    assert main(["track", str(video), "--detector", str(model), "--cue", "none"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(model) in err


def test_a_missing_model_file_is_named(tmp_path, synthetic_sequence, capsys):
    missing = tmp_path / "head.pt"
    argv = ["track", str(synthetic_sequence), "--reid-model", str(missing)]
    assert main(argv) == 2
    assert f"{missing}: --reid-model: no such file" in capsys.readouterr().err
