"""Bad input through `polycepta track` / `polycepta eval` and the library: every case ends in a
result or in one line on stderr naming the file (and the line, where there is one), exit 2.

Hand-made cases cover each kind of damage once; hypothesis corrupts valid detection, ground
truth and result files at random. Images are only read with an appearance cue: those cases use
the ``reid`` cue on a random-init backbone with small crops (no weights needed).
"""

from __future__ import annotations

import contextlib
import io
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from polycepta.cli import main
from polycepta.embedding.crops import CropConfig
from polycepta.embedding.embedder import make_embedder
from polycepta.io.mot import (
    BoxesOutsideImageWarning,
    load_sequence,
    read_detections,
    read_gt,
    read_results,
    read_seqinfo,
)
from polycepta.structures import InputError, SequenceInfo
from polycepta.tracking.cues import make_cue
from polycepta.tracking.sequence import track_sequence
from polycepta.tracking.tracker import Tracker

SMALL_CROP = CropConfig(64, 32)  # the random backbone only has to run, not to see well
DENSE_BOXES = 3_000
DENSE_SECONDS_LIMIT = 60.0  # generous on a shared 2-core machine; about 1 s when idle
ERROR_PREFIX = "polycepta {}: error: "
ROW_TAIL = "-1,5,5,20,40,0.9,-1,-1,-1"  # a valid detection row after its frame


# --------------------------------------------------------------------------- helpers


def run_cli(argv, capsys) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code, err, path, line=None, fragment="", command="track"):
    """Exit 2 and exactly one stderr line ``polycepta CMD: error: PATH[:LINE]: ...``."""
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(ERROR_PREFIX.format(command)), err
    where = f"{path}:{line}:" if line is not None else f"{path}"
    assert where in lines[0], err
    assert fragment in lines[0], err


def assert_valid_result(path: Path, info: SequenceInfo) -> None:
    """The strict reader accepts it: frames in range, ids unique per frame, finite boxes."""
    table = read_results(path, info)
    assert np.isfinite(table.box).all() and np.isfinite(table.score).all()


def track_none(seq: Path, out: Path, *extra) -> list:
    return ["track", seq, "--cue", "none", "--out", out, "--quiet", *extra]


pytestmark = pytest.mark.usefixtures("restore_torch_threads")


@pytest.fixture(scope="module")
def clean(synthetic_sequence, tmp_path_factory):
    """The result of the undamaged inputs, to compare with."""
    out = tmp_path_factory.mktemp("clean") / "result.txt"
    assert main([str(a) for a in track_none(synthetic_sequence, out)]) == 0
    return out.read_bytes()


@pytest.fixture(scope="module")
def det_lines(synthetic_sequence) -> list[str]:
    return (synthetic_sequence / "det" / "det.txt").read_text().splitlines()


def _replace_field(lines, row, column, value):
    fields = lines[row].split(",")
    fields[column] = value
    return [*lines[:row], ",".join(fields), *lines[row + 1 :]]


def _text(lines):
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- detections


# name -> (make the file's text from the clean lines, expected). expected: "same" (byte-identical
# result), "empty" (a valid, empty result) or (line, message fragment) of the error.
DET_CASES = {
    "windows line endings": (lambda L: _text(L).replace("\n", "\r\n"), "same"),
    "utf-8 byte-order mark": (lambda L: "\ufeff" + _text(L), "same"),
    "blank lines between rows": (lambda L: _text(L[:5]) + "\n \t\n\r\n" + _text(L[5:]), "same"),
    "no final newline": (lambda L: _text(L).rstrip("\n"), "same"),
    "spaces around fields": (lambda L: _text(L).replace(",", " , "), "same"),
    "empty file": (lambda L: "", "empty"),
    "only blank lines": (lambda L: "\n\n   \n\t\n", "empty"),
    "cut mid-line": (lambda L: _text(L[:5]) + L[5][: L[5].index(",", 6) + 1], (6, "columns")),
    "wrong column count": (lambda L: _text([*L[:3], "1,-1,10,10,20", *L[3:]]), (4, "5 columns")),
    "text in a number": (lambda L: _text(_replace_field(L, 2, 2, "abc")), (3, "got 'abc'")),
    "nan": (lambda L: _text(_replace_field(L, 2, 4, "nan")), (3, "'nan' is not a finite")),
    "inf": (lambda L: _text(_replace_field(L, 2, 6, "-inf")), (3, "'-inf' is not a finite")),
    "beyond float64": (lambda L: _text(_replace_field(L, 2, 3, "1e999")), (3, "float64 range")),
    "edge overflows": (
        lambda L: _text(_replace_field(_replace_field(L, 2, 2, "1e308"), 2, 4, "1e308")),
        (3, "overflows"),
    ),
    "zero width": (lambda L: _text(_replace_field(L, 7, 4, "0")), (8, "must be > 0")),
    "negative height": (lambda L: _text(_replace_field(L, 7, 5, "-12")), (8, "must be > 0")),
    "frame past seqLength": (lambda L: _text([*L, f"31,{ROW_TAIL}"]), (None, "1..30")),
    "frame zero": (lambda L: _text(_replace_field(L, 0, 0, "0")), (1, "out of range 1..30")),
    "fractional frame": (lambda L: _text(_replace_field(L, 1, 0, "1.5")), (2, "integer")),
    "semicolons": (lambda L: _text(L).replace(",", ";"), (1, "1 columns")),
    "NUL byte": (lambda L: _text(_replace_field(L, 3, 2, "1\x002")), (4, "expected a number")),
}


@pytest.mark.parametrize("case", list(DET_CASES))
def test_damaged_detection_file(case, synthetic_sequence, det_lines, clean, tmp_path, capsys):
    make, expected = DET_CASES[case]
    det = tmp_path / "det.txt"
    det.write_text(make(det_lines), encoding="utf-8", newline="")
    out = tmp_path / "result.txt"
    code, _, err = run_cli(track_none(synthetic_sequence, out, "--det", det), capsys)
    if expected == "same":
        assert code == 0 and err == ""
        assert out.read_bytes() == clean
    elif expected == "empty":  # tracked (nothing), and said so in one line
        assert code == 0 and err == "warning: SYN-TEST: the detections file has no rows\n"
        assert out.read_bytes() == b""
    else:
        line, fragment = expected
        if line is None:  # the appended row
            line = len(det_lines) + 1
        assert_one_line_error(code, err, det, line, fragment)
        assert not out.exists()


def test_non_utf8_detection_file(synthetic_sequence, det_lines, tmp_path, capsys):
    det = tmp_path / "det.txt"
    det.write_bytes(_text(det_lines[:4]).encode() + b"1,-1,caf\xe9\n")
    code, _, err = run_cli(track_none(synthetic_sequence, tmp_path / "r.txt", "--det", det), capsys)
    assert_one_line_error(code, err, det, 5, "not UTF-8")


def test_tiny_and_outside_boxes(synthetic_sequence, det_lines, clean, tmp_path, capsys):
    """A one-pixel box is tracked like any other; boxes entirely outside the image are dropped
    with a warning naming the file and line, and change nothing."""
    det = tmp_path / "det.txt"
    outside = ["1,-1,400,10,20,40,0.99,-1,-1,-1", "2,-1,-60,-90,20,40,0.99,-1,-1,-1"]
    det.write_text(_text([*det_lines, *outside]))
    out = tmp_path / "r.txt"
    first = len(det_lines) + 1
    with pytest.warns(BoxesOutsideImageWarning, match=rf"{det}: dropped 2 boxes.*line {first}\)"):
        code, _, _ = run_cli(track_none(synthetic_sequence, out, "--det", det), capsys)
    assert code == 0 and out.read_bytes() == clean

    tiny = [f"{f},-1,{300 + 0.5 * f},200,1,1,0.99" for f in range(1, 31)]
    det.write_text(_text(tiny))
    code, _, err = run_cli(track_none(synthetic_sequence, out, "--det", det), capsys)
    assert code == 0 and err == ""
    result = read_results(out)
    assert set(result.track_id.tolist()) == {1} and len(result) == 30
    np.testing.assert_allclose(result.xywh[:, 2:], 1.0, atol=0.05)


def test_gaps_of_zero_detections_and_a_dense_frame(synthetic_sequence, tmp_path, capsys):
    """Frames without detections are fine; 3,000 boxes in one frame (twice) finish in time."""
    rng = np.random.default_rng(0)
    rows = []
    for frame in (1, 2, 29, 30):  # nothing in frames 3..28
        n = DENSE_BOXES if frame in (1, 2) else 5
        left_top = rng.uniform(0, [300, 220], (n, 2))
        size = rng.uniform(1, 40, (n, 2))
        score = rng.uniform(0, 1, (n, 1))
        table = np.column_stack([np.full(n, frame), np.full(n, -1), left_top, size, score])
        rows += [
            f"{int(r[0])},-1,{r[2]:.2f},{r[3]:.2f},{r[4]:.2f},{r[5]:.2f},{r[6]:.3f}" for r in table
        ]
    det = tmp_path / "dense.txt"
    det.write_text(_text(rows))
    out = tmp_path / "r.txt"
    started = time.perf_counter()
    code, _, err = run_cli(track_none(synthetic_sequence, out, "--det", det), capsys)
    seconds = time.perf_counter() - started
    print(f"{2 * DENSE_BOXES} boxes in 2 frames tracked in {seconds:.2f} s")
    assert code == 0 and err == ""
    assert seconds < DENSE_SECONDS_LIMIT
    result = read_results(out, read_seqinfo(synthetic_sequence))
    assert set(np.unique(result.frame).tolist()) <= {1, 2, 29, 30}
    assert (result.frame == 1).sum() > DENSE_BOXES // 4


def test_library_tracker_ignores_non_finite_and_empty_boxes():
    good = np.array([[100.0, 100.0, 130.0, 180.0, 0.9]])
    junk = np.array(
        [
            [np.nan, 0, 10, 10, 0.9],
            [0, 0, np.inf, 10, 0.9],
            [0, 0, 10, 10, np.nan],
            [0, 0, 10, 10, np.inf],
            [50, 50, 40, 60, 0.9],  # negative width
            [50, 50, 50, 60, 0.9],  # zero width
        ]
    )
    tracker = Tracker()
    for step in range(5):
        moved = good + np.array([step, 0, step, 0, 0])
        out = tracker.update(np.vstack([moved, junk]))
        assert out[:, 4].tolist() == [1.0] and np.isfinite(out).all()
        assert len(tracker) == 1
    assert len(tracker.update(np.zeros((0, 5)))) == 0


# --------------------------------------------------------------------------- seqinfo.ini


def _copy_sequence(src: Path, dst: Path, images: bool = True) -> Path:
    shutil.copytree(src, dst, ignore=None if images else shutil.ignore_patterns("img1"))
    return dst


SEQINFO_CASES = {
    # name -> (edit of the seqinfo text, expected for --cue none)
    "windows line endings": (lambda s: s.replace("\n", "\r\n"), "same"),
    "utf-8 byte-order mark": (lambda s: "\ufeff" + s, "same"),
    "more frames than images": (lambda s: s.replace("seqLength=30", "seqLength=45"), "same"),
    "fewer frames than detections": (
        lambda s: s.replace("seqLength=30", "seqLength=10"),
        ("det/det.txt", None, "out of range 1..10"),
    ),
    "missing key": (
        lambda s: s.replace("frameRate=25\n", ""),
        ("seqinfo.ini", 1, "missing key 'frameRate'"),
    ),
    "non-numeric seqLength": (
        lambda s: s.replace("seqLength=30", "seqLength=thirty"),
        ("seqinfo.ini", 5, "seqLength must be an integer"),
    ),
    "zero frame rate": (
        lambda s: s.replace("frameRate=25", "frameRate=0"),
        ("seqinfo.ini", 4, "frameRate must be > 0"),
    ),
    "empty": (lambda s: "", ("seqinfo.ini", None, "no [Sequence] section")),
}


@pytest.mark.parametrize("case", list(SEQINFO_CASES))
def test_damaged_seqinfo(case, synthetic_sequence, clean, tmp_path, capsys):
    edit, expected = SEQINFO_CASES[case]
    seq = _copy_sequence(synthetic_sequence, tmp_path / "SYN-TEST", images=False)
    ini = seq / "seqinfo.ini"
    ini.write_text(edit(ini.read_text()), newline="")
    out = tmp_path / "r.txt"
    code, _, err = run_cli(track_none(seq, out), capsys)
    if expected == "same":
        assert code == 0 and err == "" and out.read_bytes() == clean
        return
    name, line, fragment = expected
    if name == "det/det.txt" and line is None:  # the first row past frame 10
        det = read_detections(seq / "det" / "det.txt")
        line = int(np.flatnonzero(det.frame > 10)[0]) + 1
    assert_one_line_error(code, err, seq / name, line, fragment)


# --------------------------------------------------------------------------- images


def _damage_image(path: Path, how: str) -> None:
    import cv2

    if how == "missing":
        path.unlink()
    elif how == "truncated JPEG":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif how == "not an image":
        path.write_text("frame,id\n1,2\n")
    elif how == "empty file":
        path.write_bytes(b"")
    elif how == "a folder":
        path.unlink()
        path.mkdir()
    elif how == "other size":
        path.write_bytes(cv2.imencode(".jpg", np.zeros((100, 80, 3), np.uint8))[1].tobytes())


IMAGE_CASES = {
    "missing": "1 of those images are missing (first: 000004.jpg)",
    "truncated JPEG": "truncated JPEG",
    "not an image": "not a readable image",
    "empty file": "empty image file",
    "a folder": "cannot read image",
    "other size": "image is 80x100, seqinfo.ini says 320x240",
}


@pytest.mark.parametrize("case", list(IMAGE_CASES))
def test_damaged_image_with_an_appearance_cue(
    case, synthetic_sequence, tmp_path, capsys, random_backbone
):
    seq = _copy_sequence(synthetic_sequence, tmp_path / "SYN-TEST")
    image = seq / "img1" / "000004.jpg"
    _damage_image(image, case)
    out = tmp_path / "r.txt"
    code, _, err = run_cli(["track", seq, "--cue", "reid", "--out", out, "--quiet"], capsys)
    # A missing image is found before any tracking, by the folder check against seqinfo.ini.
    where = image.parent if case == "missing" else image
    assert_one_line_error(code, err, where, None, IMAGE_CASES[case])
    # Without an appearance cue the images are never read.
    code, _, err = run_cli(track_none(seq, out), capsys)
    assert code == 0 and err == ""


def test_seqinfo_size_disagreeing_with_the_images(
    synthetic_sequence, tmp_path, capsys, random_backbone
):
    seq = _copy_sequence(synthetic_sequence, tmp_path / "SYN-TEST")
    ini = seq / "seqinfo.ini"
    ini.write_text(ini.read_text().replace("imWidth=320", "imWidth=640"))
    out = tmp_path / "r.txt"
    code, _, err = run_cli(["track", seq, "--cue", "reid", "--out", out, "--quiet"], capsys)
    assert_one_line_error(
        code, err, seq / "img1" / "000001.jpg", None, "image is 320x240, seqinfo.ini says 640x240"
    )


def test_missing_image_folder_with_an_appearance_cue(
    synthetic_sequence, tmp_path, capsys, random_backbone
):
    seq = _copy_sequence(synthetic_sequence, tmp_path / "SYN-TEST", images=False)
    code, _, err = run_cli(["track", seq, "--cue", "reid", "--out", tmp_path / "r.txt"], capsys)
    assert_one_line_error(code, err, seq, None, "no image folder")
    code, _, err = run_cli(track_none(seq, tmp_path / "r.txt", "--render", tmp_path / "v"), capsys)
    assert_one_line_error(code, err, seq, None, "no image folder")


def test_library_track_sequence_reports_a_truncated_jpeg(synthetic_sequence, tmp_path):
    seq_dir = _copy_sequence(synthetic_sequence, tmp_path / "SYN-TEST")
    image = seq_dir / "img1" / "000003.jpg"
    _damage_image(image, "truncated JPEG")
    embedder = make_embedder("torch", crop=SMALL_CROP, threads=1, random_init=True)
    tracker = Tracker(appearance=make_cue("reid", embedder))
    sequence = load_sequence(seq_dir, with_gt=False)
    with pytest.raises(InputError, match="truncated JPEG") as raised:
        track_sequence(sequence, tracker, progress=False)
    assert raised.value.path == image


# --------------------------------------------------------------------------- other options


def test_unwritable_outputs_and_bad_tracker_config(synthetic_sequence, tmp_path, capsys):
    a_file = tmp_path / "a_file"  # a file where a folder is expected
    a_file.write_text("x")
    for target, options in (
        (a_file / "r.txt", []),
        (a_file / "d.csv", ["--diagnostics"]),
        (a_file / "v.mp4", ["--render"]),
    ):
        out = target if not options else tmp_path / "r.txt"
        argv = [*track_none(synthetic_sequence, out), *options, *([target] if options else [])]
        code, _, err = run_cli(argv, capsys)
        assert_one_line_error(code, err, target, None, "cannot write")
    for text, fragment in (
        ("[1, 2]", "not a JSON object"),
        ('{"fusion": "strong"}', "not a JSON object"),
        ('{"min_hits": "two"}', "bad TrackerConfig value"),
        ('{"fusion": {"gamma": 1}}', "gamma"),
        ('{"fusion": {"alpha": 2}}', "alpha must be in [0, 1]"),
        ('{"fusion": {"center": 0.5}}', "measured and removed"),
        ('{"high_thresh": 0.1, "low_thresh": 0.5}', "must not exceed"),
        ('{"buffer_seconds": 1e400}', "buffer_seconds: a finite number, got inf"),
        ('{"fuse_score": "no"}', "fuse_score: true or false, got 'no'"),
        ('{"min_hits": 2.5}', "min_hits: a whole number"),
        ('{"max_age": null, "fusion": {"alpha": "0.3"}}', "fusion alpha: a finite number"),
        ('{"fusion": {"frame_rates": [10]}}', "frame_rates: two numbers"),
        ("{", "not a JSON object"),
    ):
        config = tmp_path / "tracker.json"
        config.write_text(text)
        argv = track_none(synthetic_sequence, tmp_path / "r.txt", "--tracker-config", config)
        code, _, err = run_cli(argv, capsys)
        assert_one_line_error(code, err, config, None, fragment)


# --------------------------------------------------------------------------- eval


@pytest.fixture
def gt_sequence(synthetic_sequence, tmp_path) -> Path:
    return _copy_sequence(synthetic_sequence, tmp_path / "SYN-TEST", images=False)


def _eval(gt: Path, result: Path, capsys):
    return run_cli(["eval", gt, result, "--metrics", "CLEAR"], capsys)


def _table(printed: str) -> list[str]:
    return [line for line in printed.splitlines() if "SYN-TEST" in line or "COMBINED" in line]


GT_CASES = {
    "windows line endings": (lambda L: _text(L).replace("\n", "\r\n"), "same"),
    "utf-8 byte-order mark": (lambda L: "\ufeff" + _text(L), "same"),
    "empty": (lambda L: "", "ok"),
    "only blank lines": (lambda L: " \n\n", "ok"),
    "cut mid-line": (lambda L: _text(L[:9]) + L[9][:7], (10, "columns")),
    "text in a number": (lambda L: _text(_replace_field(L, 4, 3, "x1")), (5, "got 'x1'")),
    "nan": (lambda L: _text(_replace_field(L, 4, 8, "NaN")), (5, "not a finite")),
    "zero height": (lambda L: _text(_replace_field(L, 6, 5, "0")), (7, "must be > 0")),
    "id twice in a frame": (lambda L: _text([*L[:3], L[0], *L[3:]]), (4, "appears twice")),
    "detection file as gt": (lambda L: _text(_replace_field(L, 0, 1, "-1")), (1, "id must be")),
}


@pytest.mark.parametrize("case", list(GT_CASES))
def test_damaged_ground_truth_through_eval(case, gt_sequence, clean, tmp_path, capsys):
    result = tmp_path / "result.txt"
    result.write_bytes(clean)
    gt = gt_sequence / "gt" / "gt.txt"
    lines = gt.read_text().splitlines()
    code, reference, _ = _eval(gt_sequence, result, capsys)
    assert code == 0
    make, expected = GT_CASES[case]
    gt.write_text(make(lines), newline="")
    code, printed, err = _eval(gt_sequence, result, capsys)
    if expected == "same":
        assert code == 0 and _table(printed) == _table(reference)
    elif expected == "ok":
        assert code == 0 and _table(printed)
    else:
        assert_one_line_error(code, err, gt, expected[0], expected[1], command="eval")


RESULT_CASES = {
    "utf-8 byte-order mark": (lambda L: "\ufeff" + _text(L), "same"),
    "empty": (lambda L: "", "ok"),
    "cut mid-line": (lambda L: _text(L[:9]) + L[9][:9], (10, "columns")),
    "negative width": (lambda L: _text(_replace_field(L, 2, 4, "-3")), (3, ">= 0")),
    "frame past seqLength": (lambda L: _text([*L, "31,1,5,5,20,40,0.9,-1,-1,-1"]), (-1, "1..30")),
    "id twice in a frame": (lambda L: _text([*L[:1], L[0], *L[1:]]), (2, "appears twice")),
    "inf": (lambda L: _text(_replace_field(L, 3, 2, "inf")), (4, "not a finite")),
}


@pytest.mark.parametrize("case", list(RESULT_CASES))
def test_damaged_result_through_eval(case, gt_sequence, clean, tmp_path, capsys):
    result = tmp_path / "result.txt"
    result.write_bytes(clean)
    code, reference, _ = _eval(gt_sequence, result, capsys)
    lines = clean.decode().splitlines()
    make, expected = RESULT_CASES[case]
    result.write_text(make(lines), newline="")
    code, printed, err = _eval(gt_sequence, result, capsys)
    if expected == "same":
        assert code == 0 and _table(printed) == _table(reference)
    elif expected == "ok":
        assert code == 0 and _table(printed)
    else:
        line = len(lines) + 1 if expected[0] == -1 else expected[0]
        assert_one_line_error(code, err, result, line, expected[1], command="eval")


def test_missing_result_file(gt_sequence, tmp_path, capsys):
    missing = tmp_path / "nothing.txt"
    code, _, err = _eval(gt_sequence, missing, capsys)
    assert_one_line_error(code, err, missing, None, "no such file", command="eval")


# --------------------------------------------------------------------------- subprocess


@pytest.mark.parametrize("command", ["track", "eval"])
def test_no_traceback_reaches_stderr_of_the_real_command(command, gt_sequence, clean, tmp_path):
    """The command in its own process: one line on stderr, exit 2, no traceback."""
    result = tmp_path / "r.txt"
    result.write_bytes(clean)
    if command == "track":
        bad = gt_sequence / "det" / "det.txt"
        argv = track_none(gt_sequence, tmp_path / "out.txt")
    else:
        bad = gt_sequence / "gt" / "gt.txt"
        argv = ["eval", gt_sequence, result, "--metrics", "CLEAR"]
    lines = bad.read_text().splitlines()
    bad.write_text(_text([*lines[:2], "3,1,1,2,3"]))
    done = subprocess.run(
        [sys.executable, "-m", "polycepta.cli", *map(str, argv)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_one_line_error(done.returncode, done.stderr, bad, 3, "5 columns", command=command)


# --------------------------------------------------------------------------- hypothesis

H_INFO = SequenceInfo("HYP", 25.0, 8, 320, 240)
H_SEQINFO = (
    "[Sequence]\nname=HYP\nimDir=img1\nframeRate=25\nseqLength=8\nimWidth=320\nimHeight=240\n"
    "imExt=.jpg\n"
)
# Tokens a damaged field may hold: valid-looking numbers and every kind of junk.
TOKENS = [
    *("", " ", "nan", "NaN", "inf", "-inf", "1e999", "-1e999", "abc", "1_0", "0x1f", "\uff11"),
    *("\x00", "1..2", "--1", "+", ".", "e5", "0", "-0", "-1", "1", "2.5", "1e308", "99", "-7"),
    *("\ufeff1", "3 4"),
]
# Damage that must not change what is read at all.
HARMLESS = ("crlf", "bom", "blank lines", "trailing spaces")
DAMAGE = ("field", "drop field", "add field", "truncate", "garbage line", *HARMLESS)


@st.composite
def valid_rows(draw, n_columns: int, ids: bool) -> list[str]:
    """Lines of a valid detection (ids False; 7 or 10 columns), ground-truth (9 columns) or
    result (ids True, 10 columns) file of H_INFO; boxes lie inside the image."""
    rows = []
    for k in range(draw(st.integers(1, 12))):
        frame = draw(st.integers(1, H_INFO.length))
        left, top = draw(st.integers(0, 280)), draw(st.integers(0, 200))
        size = [draw(st.integers(1, 40)), draw(st.integers(1, 40))]
        first = [frame, k + 1 if ids else -1, left, top, *size]
        if n_columns == 9:  # consider, class, visibility
            rest = ["1", "1", draw(st.sampled_from(["1", "0.5", "0"]))]
        else:
            rest = [draw(st.sampled_from(["0.9", "0.75", "1", "0.3"]))] + ["-1"] * (n_columns - 7)
        rows.append(",".join(map(str, [*first, *rest])))
    return rows


@st.composite
def damaged(draw, n_columns: int, ids: bool) -> tuple[str, str, set[int], str]:
    """(damaged text, kind of damage, the lines an error may name, the undamaged text)."""
    lines = draw(valid_rows(n_columns, ids))
    clean_text = _text(lines)
    kind = draw(st.sampled_from(DAMAGE))
    row = draw(st.integers(0, len(lines) - 1))
    allowed = {row + 1}
    if kind == "field":
        column = draw(st.integers(0, n_columns - 1))
        lines = _replace_field(lines, row, column, draw(st.sampled_from(TOKENS)))
    elif kind in ("drop field", "add field"):
        fields = lines[row].split(",")
        fields = fields[:-1] if kind == "drop field" else [*fields, "-1"]
        lines = [*lines[:row], ",".join(fields), *lines[row + 1 :]]
    elif kind == "truncate":
        cut = draw(st.integers(1, len(clean_text)))
        text = clean_text[:cut]
        return text, kind, {text.count("\n") + 1, text[:-1].count("\n") + 1}, clean_text
    elif kind == "garbage line":
        junk = draw(st.text(st.characters(blacklist_categories=("Cs",)), max_size=20))
        lines = [*lines[:row], junk.replace("\n", " ").replace("\r", " "), *lines[row:]]
    if row == 0:  # the first row decides the column count: the next one may be the one named
        allowed.add(2)
    text = _text(lines)
    if kind == "crlf":
        text = text.replace("\n", "\r\n")
    elif kind == "bom":
        text = "\ufeff" + text
    elif kind == "blank lines":
        text = text.replace("\n", "\n \t\n", 1)
    elif kind == "trailing spaces":
        text = text.replace("\n", "  \n")
    return text, kind, allowed, clean_text


def _run_quiet(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BoxesOutsideImageWarning)
            code = main([str(a) for a in argv])
    return code, err.getvalue()


@pytest.fixture(scope="module")
def hyp_dir(tmp_path_factory) -> Path:
    """A sequence folder with only a seqinfo.ini (8 frames, 320x240): enough for --cue none."""
    folder = tmp_path_factory.mktemp("hyp") / "HYP"
    folder.mkdir()
    (folder / "seqinfo.ini").write_text(H_SEQINFO)
    return folder


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(damage=st.one_of(damaged(n_columns=10, ids=False), damaged(n_columns=7, ids=False)))
def test_hypothesis_damaged_detections_through_track(hyp_dir, damage):
    """Exit 0 with a valid result file, or exit 2 with one line naming the file and the line."""
    text, kind, allowed, clean_text = damage
    det, out = hyp_dir / "det.txt", hyp_dir / "result.txt"
    out.unlink(missing_ok=True)
    det.write_text(text, encoding="utf-8", newline="")
    code, err = _run_quiet(track_none(hyp_dir, out, "--det", det))
    if code == 0:
        assert err == ""
        assert_valid_result(out, H_INFO)
    else:
        line = next((n for n in sorted(allowed) if f"{det}:{n}:" in err), None)
        assert line is not None, (kind, allowed, err)
        assert_one_line_error(code, err, det, line)
        assert not out.exists()
    if kind in HARMLESS:
        reference = hyp_dir / "reference.txt"
        det.write_text(clean_text)
        assert _run_quiet(track_none(hyp_dir, reference, "--det", det)) == (0, "")
        assert code == 0 and out.read_bytes() == reference.read_bytes()


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(damage=damaged(n_columns=9, ids=True))
def test_hypothesis_damaged_ground_truth_reader(hyp_dir, damage):
    _check_reader(read_gt, hyp_dir / "gt.txt", damage)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(damage=damaged(n_columns=10, ids=True))
def test_hypothesis_damaged_results_reader(hyp_dir, damage):
    _check_reader(read_results, hyp_dir / "res.txt", damage)


def _check_reader(reader, path: Path, damage) -> None:
    """The reader returns a table that keeps its promises, or raises an InputError naming the
    file and an allowed line, in one line."""
    text, kind, allowed, clean_text = damage
    path.write_text(text, encoding="utf-8", newline="")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BoxesOutsideImageWarning)
            table = reader(path, H_INFO)
    except InputError as exc:
        assert exc.path == path and exc.line in allowed, (kind, allowed, str(exc))
        assert "\n" not in str(exc) and str(exc).startswith(f"{path}:{exc.line}: ")
        assert kind not in HARMLESS
        return
    assert np.isfinite(table.box).all() and np.isfinite(table.score).all()
    assert ((table.frame >= 1) & (table.frame <= H_INFO.length)).all()
    assert (table.box[:, 2:] >= table.box[:, :2]).all()
    if kind in HARMLESS:
        path.write_text(clean_text)
        reference = reader(path, H_INFO)
        for name in ("frame", "track_id", "box", "score", "cls", "visibility"):
            np.testing.assert_array_equal(getattr(table, name), getattr(reference, name))


def test_an_image_folder_numbered_from_zero_is_refused_before_tracking(
    synthetic_sequence, tmp_path, capsys, random_backbone
):
    """Frame f would get the image of frame f + 1: refused up front, not found mid-run."""
    seq = _copy_sequence(synthetic_sequence, tmp_path / "SYN-TEST")
    images = sorted((seq / "img1").glob("*.jpg"))
    for image in images:  # 000001.jpg ... -> 000000.jpg ...
        image.rename(image.with_name(f"{int(image.stem) - 1:06d}.jpg.tmp"))
    for image in sorted((seq / "img1").glob("*.tmp")):
        image.rename(image.with_suffix(""))
    last = f"{len(images):06d}.jpg"
    out = tmp_path / "r.txt"
    code, _, err = run_cli(["track", seq, "--cue", "reid", "--out", out, "--quiet"], capsys)
    assert_one_line_error(code, err, seq / "img1", None, f"missing (first: {last})")
    assert not out.exists()
