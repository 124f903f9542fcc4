"""MOTChallenge readers and writers: real files, hand-made bad cases, fuzzing, round trips."""

from __future__ import annotations

import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import error_of
from polycepta.io import (
    BoxesOutsideImageWarning,
    ScoreRule,
    apply_score_rule,
    auto_score_rule,
    find_sequences,
    load_sequence,
    read_detections,
    read_gt,
    read_results,
    read_seqinfo,
    write_detections,
    write_gt,
    write_results,
)
from polycepta.structures import BoxTable, InputError, PolyceptaError, SequenceInfo

SEQINFO = """[Sequence]
name=TEST-01
imDir=img1
frameRate=30
seqLength=50
imWidth=100
imHeight=80
imExt=.jpg
"""
INFO = SequenceInfo("TEST-01", 30.0, 50, 100, 80)


def write(tmp_path: Path, text: str, name: str = "file.txt") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- real data

REAL = {
    "MOT16/train/MOT16-09": (8830, 5976),
    "MOT15/train-first500/PETS09-S2L1": (2712, 2560),
    "MOT15/train-annotations-only/ADL-Rundle-6": (5009, 4902),
}


@pytest.mark.parametrize("folder", sorted(REAL))
def test_real_row_counts(shared_data, folder):
    root = shared_data / folder
    if not root.is_dir():
        pytest.skip(f"{root} not present")
    info = read_seqinfo(root / "seqinfo.ini")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no box of these files lies outside the image
        gt = read_gt(root / "gt" / "gt.txt", info)
        det = read_detections(root / "det" / "det.txt", info)
    assert (len(gt), len(det)) == REAL[folder]
    assert gt.frame.min() >= 1 and gt.frame.max() <= info.length
    assert (gt.box[:, 2:] > gt.box[:, :2]).all()
    assert (gt.box >= 0).all() and (gt.box[:, [0, 2]] <= info.width).all()


def test_real_mot16_values(shared_data):
    root = shared_data / "MOT16/train/MOT16-09"
    if not root.is_dir():
        pytest.skip(f"{root} not present")
    gt = read_gt(root / "gt" / "gt.txt")
    # First line: 1,1,260,450,102,262,1,1,1
    assert gt.frame[0] == 1 and gt.track_id[0] == 1
    np.testing.assert_allclose(gt.box[0], [260, 450, 362, 712])
    assert (gt.score[0], gt.cls[0], gt.visibility[0]) == (1, 1, 1)
    assert set(np.unique(gt.score)) == {0.0, 1.0}
    det = read_detections(root / "det" / "det.txt")
    # First line: 1,-1,1716.5,364.89,128.96,388.88,2.0587,-1,-1,-1
    np.testing.assert_allclose(det.box[0], [1716.5, 364.89, 1845.46, 753.77])
    assert det.score[0] == pytest.approx(2.0587)
    assert (det.track_id == -1).all()


def test_real_auto_score_rule_matches_peer_baselines(shared_data):
    """MOT16-09 keeps all 5976 DPM detections through the logistic (peers.md cut at raw 0,
    keeping 3866: the rows above 0.5 after the map); PETS09 keeps all 2560 unchanged."""
    mot16 = shared_data / "MOT16/train/MOT16-09"
    pets = shared_data / "MOT15/train-first500/PETS09-S2L1"
    if not (mot16.is_dir() and pets.is_dir()):
        pytest.skip("MOT16-09 or PETS09-S2L1 not present")
    seq = load_sequence(mot16)
    assert len(seq.det) == 5976
    assert int((seq.det.score >= 0.5).sum()) == 3866
    assert seq.det.score.min() > 0.0 and seq.det.score.max() <= 1.0
    raw = read_detections(mot16 / "det" / "det.txt")
    assert auto_score_rule(raw.score) == ScoreRule(min_score=None, transform="logistic")
    seq = load_sequence(pets)
    np.testing.assert_array_equal(seq.det.score, read_detections(pets / "det/det.txt").score)


def test_real_mot15_annotations_only(shared_data):
    root = shared_data / "MOT15/train-annotations-only/ADL-Rundle-6"
    if not root.is_dir():
        pytest.skip(f"{root} not present")
    seq = load_sequence(root)
    assert seq.info.image_dir is None
    assert len(seq.gt) == 5009
    assert (seq.gt.cls == 1).all() and (seq.gt.visibility == 1).all()
    images = shared_data / "MOT16/train/MOT16-09/img1"
    if images.is_dir():
        seq = load_sequence(root, image_dir=images)
        assert seq.info.image_path(525).is_file()
    assert "image folder not found" in str(error_of(load_sequence, root, image_dir=root / "nope"))


def test_real_find_and_load_all(shared_data):
    folders = find_sequences(shared_data)
    assert folders == sorted(folders)
    assert any(f.name == "MOT16-09" for f in folders)
    for folder in folders:
        seq = load_sequence(folder)
        assert seq.gt.frame.max() <= seq.info.length
        assert seq.det.score.min() >= 0 and seq.det.score.max() <= 1
    one = folders[0]
    assert find_sequences(one) == [one]
    assert find_sequences(one / "seqinfo.ini") == [one]


# --------------------------------------------------------------------------- seqinfo.ini


def test_seqinfo_reads_values(tmp_path):
    path = write(tmp_path, SEQINFO, "seqinfo.ini")
    info = read_seqinfo(path)
    assert info == SequenceInfo("TEST-01", 30.0, 50, 100, 80, tmp_path / "img1", ".jpg")
    assert read_seqinfo(tmp_path) == info
    assert info.image_path(3) == tmp_path / "img1" / "000003.jpg"


@pytest.mark.parametrize(
    ("change", "line", "message"),
    [
        (("seqLength=50\n", ""), 1, "missing key 'seqLength'"),
        (("seqLength=50", "seqLength=fifty"), 5, "seqLength must be an integer"),
        (("seqLength=50", "seqLength=1_0"), 5, "seqLength must be an integer"),
        (("seqLength=50", "seqLength=0"), 5, "seqLength must be >= 1"),
        (("imWidth=100", "imWidth=12.5"), 6, "imWidth must be an integer"),
        (("frameRate=30", "frameRate=nan"), 4, "frameRate must be a number"),
        (("frameRate=30", "frameRate=0"), 4, "frameRate must be > 0"),
        (("frameRate=30", "frameRate=1e999"), 4, "frameRate must be a finite number"),
        (("imExt=.jpg", "imExt=.jpg\nimExt=.png"), 9, "given twice"),
        (("name=TEST-01", "name TEST-01"), 2, "expected key=value"),
        (("[Sequence]\n", "garbage\n[Sequence]\n"), 1, "expected a [Sequence] header"),
    ],
)
def test_seqinfo_errors(tmp_path, change, line, message):
    path = write(tmp_path, SEQINFO.replace(*change), "seqinfo.ini")
    err = error_of(read_seqinfo, path)
    assert err.line == line
    assert message in str(err)
    assert str(path) in str(err)


def test_seqinfo_without_section(tmp_path):
    err = error_of(read_seqinfo, write(tmp_path, "", "seqinfo.ini"))
    assert "no [Sequence] section" in str(err)
    assert "file not found" in str(error_of(read_seqinfo, tmp_path / "missing.ini"))


# --------------------------------------------------------------------------- ground truth

MOT16_GT = "1,1,10,20,30,40,1,1,0.5\n2,1,12,20,30,40,0,7,1\n"
MOT15_GT = "1,3,10,20,30,40,1,-4.1,-7.3,0\n2,3,12,20,30,40,0,-1,-1,-1\n"


def test_gt_mot16_layout(tmp_path):
    gt = read_gt(write(tmp_path, MOT16_GT))
    np.testing.assert_array_equal(gt.frame, [1, 2])
    np.testing.assert_array_equal(gt.track_id, [1, 1])
    np.testing.assert_allclose(gt.box, [[10, 20, 40, 60], [12, 20, 42, 60]])
    np.testing.assert_array_equal(gt.score, [1, 0])
    np.testing.assert_array_equal(gt.cls, [1, 7])
    np.testing.assert_array_equal(gt.visibility, [0.5, 1])


def test_gt_mot15_layout(tmp_path):
    gt = read_gt(write(tmp_path, MOT15_GT))
    np.testing.assert_allclose(gt.box, [[10, 20, 40, 60], [12, 20, 42, 60]])
    np.testing.assert_array_equal(gt.score, [1, 0])
    np.testing.assert_array_equal(gt.cls, [1, 1])
    np.testing.assert_array_equal(gt.visibility, [1, 1])


def test_empty_files_are_empty_tables(tmp_path):
    for reader in (read_gt, read_detections, read_results):
        assert len(reader(write(tmp_path, ""))) == 0
        assert len(reader(write(tmp_path, "\n  \n"))) == 0


def test_blank_lines_and_crlf_keep_line_numbers(tmp_path):
    text = "\r\n1,1,10,20,30,40,1,1,1\r\n\r\n2,1,10,20,30,x,1,1,1\r\n"
    err = error_of(read_gt, write(tmp_path, text))
    assert err.line == 4
    assert "column 6: expected a number, got 'x'" in str(err)


GOOD_GT_LINE = "3,9,10,20,30,40,1,1,1"


@pytest.mark.parametrize(
    ("bad_line", "message"),
    [
        ("3,5,10,20,30,40,1,1", "8 columns, expected 9 like line 1"),
        ("3,5,10,20,30,40,1,1,1,0", "10 columns, expected 9 like line 1"),
        ("3,5,10,abc,30,40,1,1,1", "column 4: expected a number, got 'abc'"),
        ("3,5,10,,30,40,1,1,1", "column 4: expected a number, got ''"),
        ("3,5,10,20,nan,40,1,1,1", "column 5: 'nan' is not a finite number"),
        ("3,5,10,20,30,-inf,1,1,1", "column 6: '-inf' is not a finite number"),
        ("3,5,1_0,20,30,40,1,1,1", "column 3: expected a number, got '1_0'"),
        ("3,5,10,20,-30,40,1,1,1", "box width and height must be > 0, got -30 x 40"),
        ("3,5,10,20,30,0,1,1,1", "box width and height must be > 0, got 30 x 0"),
        ("0,5,10,20,30,40,1,1,1", "frame 0 out of range 1..50"),
        ("51,5,10,20,30,40,1,1,1", "frame 51 out of range 1..50"),
        ("2.5,5,10,20,30,40,1,1,1", "frame must be an integer, got 2.5"),
        ("3,5.5,10,20,30,40,1,1,1", "id must be an integer, got 5.5"),
        ("3,-1,10,20,30,40,1,1,1", "ground truth id must be >= 0, got -1"),
        ("3,5,10,20,30,40,1,1,1.5", "visibility must lie in [0, 1], got 1.5"),
        ("3,5,10,20,30,40,2,1,1", "consider flag) must be 0 or 1, got 2"),
        ("3,5,10,20,30,40,1,1.5,1", "class must be an integer, got 1.5"),
        ("3,1,10,20,30,40,1,1,1", "id 1 appears twice in frame 3 (first on line 2)"),
    ],
)
def test_gt_errors_name_file_and_line(tmp_path, bad_line, message):
    text = f"1,1,1,1,5,5,1,1,1\n3,1,1,1,5,5,1,1,1\n{GOOD_GT_LINE}\n{bad_line}\n"
    path = write(tmp_path, text, "gt.txt")
    err = error_of(read_gt, path, INFO)
    assert str(err).startswith(f"{path}:4: ")
    assert message in str(err)


def test_gt_wrong_first_line_column_count(tmp_path):
    err = error_of(read_gt, write(tmp_path, "1,1,10,20,30,40,1\n"))
    assert err.line == 1 and "7 columns, expected 9 or 10" in str(err)


def test_frame_range_needs_info(tmp_path):
    path = write(tmp_path, "900,1,10,20,30,40,1,1,1\n")
    assert len(read_gt(path)) == 1
    assert "frame 900 out of range 1..50" in str(error_of(read_gt, path, INFO))


def test_non_utf8_file(tmp_path):
    path = tmp_path / "gt.txt"
    path.write_bytes(b"1,1,10,20,30,40,1,1,1\n2,1,\xff,20,30,40,1,1,1\n")
    err = error_of(read_gt, path)
    assert err.line == 2 and "not UTF-8" in str(err)


# --------------------------------------------------------------------------- detections


@pytest.mark.parametrize("columns", [7, 8, 9, 10])
def test_detections_7_to_10_columns(tmp_path, columns):
    row = ["4", "-1", "10.5", "20", "30", "40", "0.75", "-1", "-1", "-1"][:columns]
    det = read_detections(write(tmp_path, ",".join(row) + "\n"))
    np.testing.assert_allclose(det.box, [[10.5, 20, 40.5, 60]])
    assert (det.frame[0], det.track_id[0], det.score[0], det.cls[0]) == (4, -1, 0.75, -1)


@pytest.mark.parametrize("columns", [6, 11])
def test_detections_bad_column_count(tmp_path, columns):
    row = ",".join(["1"] * columns)
    err = error_of(read_detections, write(tmp_path, row + "\n"))
    assert err.line == 1 and f"{columns} columns, expected 7 to 10" in str(err)


def test_detections_errors(tmp_path):
    path = write(tmp_path, "1,-1,10,20,30,40,0.5\n1,-1.5,10,20,30,40,0.5\n")
    assert error_of(read_detections, path).line == 2
    path = write(tmp_path, "1,-1,10,20,30,40,0.5\n1,-1,10,20,0,40,0.5\n")
    err = error_of(read_detections, path)
    assert err.line == 2 and "must be > 0" in str(err)


# --------------------------------------------------------------------------- score rules


def test_auto_score_rule():
    assert auto_score_rule(np.array([0.0, 0.3, 1.0])) == ScoreRule(None, "identity")
    assert auto_score_rule(np.zeros(0)) == ScoreRule(None, "identity")
    assert auto_score_rule(np.array([-0.4, 0.3, 2.0])) == ScoreRule(None, "logistic")
    assert auto_score_rule(np.array([0.2, 1.5])) == ScoreRule(None, "logistic")
    assert ScoreRule.auto(np.array([0.5])) == ScoreRule(None, "identity")


def test_auto_score_rule_with_a_cut_chooses_the_mapping_from_the_rows_kept():
    # Kept: 0.5, 20, 30; two of three saturate the plain logistic: the median 20 maps to 0.9.
    rule = auto_score_rule(np.array([-1.0, 0.5, 20.0, 30.0]), min_score=0.0)
    assert (rule.min_score, rule.transform) == (0.0, "logistic")
    assert rule.scale == pytest.approx(20.0 / math.log(9.0))
    # Scores already in [0, 1] once the cut is made stay as they are.
    assert auto_score_rule(np.array([-3.0, 0.2, 0.9]), min_score=0.0) == ScoreRule(0.0, "identity")


def test_command_line_score_rules():
    from polycepta.cli import build_parser
    from polycepta.commands.track import score_rule_from
    from polycepta.io.scores import resolve_score_rule

    margins = np.array([-1.0, 0.5, 20.0, 30.0])

    def rule(*options):
        args = build_parser().parse_args(["track", "SEQ", *options])
        return resolve_score_rule(score_rule_from(args), margins)

    assert rule() == auto_score_rule(np.array([-1.0, 0.5, 20.0, 30.0]))
    assert rule("--min-score", "0") == auto_score_rule(np.array([0.5, 20.0, 30.0]), 0.0)
    assert rule("--min-score", "0").transform == "logistic"  # not "identity": auto still maps
    assert rule("--score-map", "logistic", "--score-scale", "4") == ScoreRule(None, "logistic", 4)
    assert rule("--score-map", "identity", "--min-score", "0.3") == ScoreRule(0.3, "identity")
    with pytest.raises(PolyceptaError, match="--score-scale is for --score-map logistic"):
        rule("--score-scale", "4")
    with pytest.raises(PolyceptaError, match="score scale must be > 0"):
        rule("--score-map", "logistic", "--score-scale", "0")
    with pytest.raises(ValueError, match="'auto', a ScoreRule or a function"):
        resolve_score_rule("logistic", np.zeros(1))


def test_apply_score_rule_cut_then_logistic():
    n = 4
    table = BoxTable(
        np.arange(1, n + 1), np.full(n, -1), np.tile([0, 0, 1, 1], (n, 1)),
        np.array([-1.0, 0.0, 2.0, -0.1]), np.full(n, -1), np.ones(n),
    )  # fmt: skip
    out = apply_score_rule(table, ScoreRule(min_score=0.0, transform="logistic"))
    np.testing.assert_array_equal(out.frame, [2, 3])
    np.testing.assert_allclose(out.score, [0.5, 1 / (1 + math.exp(-2.0))])
    same = apply_score_rule(table, ScoreRule())
    np.testing.assert_array_equal(same.score, table.score)
    assert ScoreRule(0.0, "logistic").describe() == ("raw score >= 0; score -> 1/(1+exp(-score))")
    with pytest.raises(ValueError, match="unknown score transform"):
        ScoreRule(transform="sigmoid")


def test_read_detections_with_rule(tmp_path):
    path = write(tmp_path, "1,-1,10,20,30,40,-0.5\n1,-1,10,20,30,40,1.5\n")
    det = read_detections(path, score_rule=ScoreRule(0.0, "logistic"))
    np.testing.assert_allclose(det.score, [1 / (1 + math.exp(-1.5))])


# --------------------------------------------------------------------------- clipping


def test_boxes_are_clipped_and_outside_ones_dropped_with_warning(tmp_path):
    text = (
        "1,-1,-10,5,30,10,0.9\n"  # reaches past the left border: clipped
        "1,-1,200,5,30,10,0.9\n"  # entirely right of the 100 px wide image: dropped
        "2,-1,90,70,30,30,0.8\n"  # past the right and bottom borders: clipped
        "2,-1,-50,-50,20,20,0.8\n"  # entirely above-left: dropped
    )
    path = write(tmp_path, text, "det.txt")
    with pytest.warns(BoxesOutsideImageWarning, match=r"dropped 2 boxes .* \(first on line 2\)"):
        det = read_detections(path, INFO)
    np.testing.assert_allclose(det.box, [[0, 5, 20, 15], [90, 70, 100, 80]])
    np.testing.assert_array_equal(det.frame, [1, 2])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        raw = read_detections(path, INFO, clip=False)
    assert len(raw) == 4 and raw.box[0, 0] == -10


def test_results_are_not_clipped(tmp_path):
    path = write(tmp_path, "1,3,-10,5,30,10,0.9,-1,-1,-1\n")
    assert read_results(path, INFO).box[0, 0] == -10


# --------------------------------------------------------------------------- results


def results_table() -> BoxTable:
    return BoxTable(
        frame=[2, 1, 2, 1],
        track_id=[7, 9, 3, 2],
        box=[[10.456, 20, 30.5, 60], [0, 0, 5, 5], [-0.001, 1, 2, 3], [1, 1, 1, 4]],
        score=[0.98765, 1, 0.5, 0.25],
        cls=[-1, -1, -1, -1],
        visibility=[1, 1, 1, 1],
    )


def test_write_results_format_and_order(tmp_path):
    path = tmp_path / "out" / "res.txt"
    write_results(path, results_table())
    assert path.read_text().splitlines() == [
        "1,2,1.00,1.00,0.00,3.00,0.250,-1,-1,-1",
        "1,9,0.00,0.00,5.00,5.00,1.000,-1,-1,-1",
        "2,3,0.00,1.00,2.00,2.00,0.500,-1,-1,-1",
        "2,7,10.46,20.00,20.04,40.00,0.988,-1,-1,-1",
    ]
    assert sorted(p.name for p in path.parent.iterdir()) == ["res.txt"]  # no temporary left


def test_results_round_trip_and_determinism(tmp_path):
    table = results_table()
    write_results(tmp_path / "a.txt", table)
    write_results(tmp_path / "b.txt", table.select(np.array([3, 1, 0, 2])))
    assert (tmp_path / "a.txt").read_bytes() == (tmp_path / "b.txt").read_bytes()
    back = read_results(tmp_path / "a.txt")
    order = np.lexsort((table.track_id, table.frame))
    np.testing.assert_array_equal(back.frame, table.frame[order])
    np.testing.assert_array_equal(back.track_id, table.track_id[order])
    np.testing.assert_allclose(back.box, table.box[order], atol=0.01)
    np.testing.assert_allclose(back.score, table.score[order], atol=0.001)


def test_results_allow_zero_size_but_not_negative(tmp_path):
    assert len(read_results(write(tmp_path, "1,1,5,5,0,0,1\n"))) == 1
    err = error_of(read_results, write(tmp_path, "1,1,5,5,1,1,1\n1,2,5,5,-1,0,1\n"))
    assert err.line == 2 and "must be >= 0" in str(err)


def test_write_rejects_non_finite(tmp_path):
    table = results_table()
    table.box[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        write_results(tmp_path / "r.txt", table)
    assert not (tmp_path / "r.txt").exists()


def test_gt_and_detection_writers_round_trip(tmp_path):
    gt = BoxTable([1, 1, 2], [4, 2, 4], [[1, 2, 11, 22], [5, 5, 9, 9], [2, 2, 12, 22]],
                  [1, 0, 1], [1, 7, 1], [0.25, 1.0, 0.123])  # fmt: skip
    write_gt(tmp_path / "gt.txt", gt)
    assert (tmp_path / "gt.txt").read_text().splitlines()[0] == "1,2,5.00,5.00,4.00,4.00,0,7,1.000"
    back = read_gt(tmp_path / "gt.txt")
    order = np.lexsort((gt.track_id, gt.frame))
    for name in ("frame", "track_id", "box", "score", "cls", "visibility"):
        np.testing.assert_allclose(getattr(back, name), getattr(gt, name)[order])
    det = BoxTable([2, 1], [5, 5], [[1, 2, 11, 22], [5, 5, 9, 9]], [0.4, 0.9], [-1, -1], [1, 1])
    write_detections(tmp_path / "det.txt", det)
    back = read_detections(tmp_path / "det.txt")
    np.testing.assert_array_equal(back.frame, [1, 2])
    np.testing.assert_array_equal(back.track_id, [-1, -1])
    np.testing.assert_allclose(back.box, det.box[::-1])


# --------------------------------------------------------------------------- sequences


def make_sequence(root: Path, gt: str, det: str, seqinfo: str = SEQINFO) -> Path:
    (root / "gt").mkdir(parents=True)
    (root / "det").mkdir()
    (root / "img1").mkdir()
    (root / "seqinfo.ini").write_text(seqinfo)
    (root / "gt" / "gt.txt").write_text(gt)
    (root / "det" / "det.txt").write_text(det)
    return root


def test_load_sequence(tmp_path):
    seq_dir = make_sequence(tmp_path / "TEST-01", MOT16_GT, "1,-1,10,20,30,40,0.3\n")
    seq = load_sequence(seq_dir)
    assert seq.info.name == "TEST-01" and seq.info.image_dir == seq_dir / "img1"
    assert len(seq.gt) == 2 and seq.det.score.tolist() == [0.3]
    assert seq.root == seq_dir and seq.source_format == "mot"
    assert load_sequence(seq_dir, with_gt=False, with_det=False).gt is None
    raw = load_sequence(seq_dir, score_rule=ScoreRule(0.5, "identity"))
    assert len(raw.det) == 0
    assert find_sequences(tmp_path) == [seq_dir]


def test_load_sequence_cut_short(tmp_path):
    """seqLength lowered to 1 while gt still has frame 2: an error naming that line."""
    short = SEQINFO.replace("seqLength=50", "seqLength=1")
    seq_dir = make_sequence(tmp_path / "TEST-01", MOT16_GT, "")
    (seq_dir / "seqinfo.ini").write_text(short)
    err = error_of(load_sequence, seq_dir)
    assert str(err).startswith(f"{seq_dir / 'gt' / 'gt.txt'}:2: frame 2 out of range 1..1")


def test_load_sequence_missing_parts(tmp_path):
    seq_dir = make_sequence(tmp_path / "TEST-01", MOT16_GT, "")
    (seq_dir / "gt" / "gt.txt").unlink()
    assert "file not found" in str(error_of(load_sequence, seq_dir))
    assert load_sequence(seq_dir, with_gt=False).gt is None
    (seq_dir / "img1").rmdir()
    assert load_sequence(seq_dir, with_gt=False).info.image_dir is None
    assert "no seqinfo.ini" in str(error_of(find_sequences, tmp_path / "TEST-01" / "det"))
    assert "no such file" in str(error_of(find_sequences, tmp_path / "nowhere"))


# --------------------------------------------------------------------------- fuzzing

NUMBER_TEXT = st.floats(0, 500, allow_nan=False).map(lambda v: f"{v:.3f}")
BAD_FIELDS = ["abc", "nan", "inf", "-inf", "", " ", "1_0", "\u0661", "0x1", "1e", "--1", "1.2.3"]
READERS = {"gt": read_gt, "det": read_detections, "results": read_results}


@st.composite
def valid_rows(draw, kind: str) -> list[list[str]]:
    n = draw(st.integers(2, 8))
    rows = []
    for k in range(n):
        frame = str(draw(st.integers(1, INFO.length)))
        ident = "-1" if kind == "det" else str(k + 1)  # unique ids: no accidental duplicates
        box = [draw(NUMBER_TEXT), draw(NUMBER_TEXT)]
        box += [draw(st.floats(1, 300).map(lambda v: f"{v:.2f}")) for _ in range(2)]
        if kind == "gt":
            tail = [draw(st.sampled_from("01")), draw(st.sampled_from(["1", "2", "7"]))]
            tail.append(draw(st.floats(0, 1).map(lambda v: f"{v:.3f}")))
        else:
            tail = [draw(st.floats(0, 1).map(lambda v: f"{v:.3f}")), "-1", "-1", "-1"]
        rows.append([frame, ident, *box, *tail])
    return rows


MUTATIONS = ["field", "drop", "extra", "negative", "zero", "frame0", "frame_big", "fraction",
             "spaces", "none"]  # fmt: skip


@st.composite
def mutated_file(draw, kind: str):
    rows = draw(valid_rows(kind))
    mutation = draw(st.sampled_from(MUTATIONS))
    # Column-count changes only below the first row, which fixes the file's count.
    low = 1 if mutation in ("drop", "extra") else 0
    target = draw(st.integers(low, len(rows) - 1))
    row = rows[target]
    if mutation == "field":
        row[draw(st.integers(0, len(row) - 1))] = draw(st.sampled_from(BAD_FIELDS))
    elif mutation == "drop":
        row.pop()
    elif mutation == "extra":
        row.append("0")
    elif mutation == "negative":
        row[draw(st.sampled_from([4, 5]))] = "-3"
    elif mutation == "zero":
        row[draw(st.sampled_from([4, 5]))] = "0"
    elif mutation == "frame0":
        row[0] = "0"
    elif mutation == "frame_big":
        row[0] = str(INFO.length + draw(st.integers(1, 5)))
    elif mutation == "fraction":
        row[draw(st.sampled_from([0, 1]))] = "2.5"
    elif mutation == "spaces":
        k = draw(st.integers(0, len(row) - 1))
        row[k] = f" {row[k]}\t"
    blank_before = draw(st.lists(st.integers(0, len(rows)), max_size=3))
    lines, target_line = [], None
    for i, r in enumerate(rows):
        lines += [""] * blank_before.count(i)
        lines.append(",".join(r))
        if i == target:
            target_line = len(lines)
    return "\n".join(lines) + "\n", target_line, mutation, len(rows)


@pytest.mark.parametrize("kind", sorted(READERS))
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_files_give_a_table_or_an_exact_error(kind, data):
    text, target_line, mutation, n_rows = data.draw(mutated_file(kind))
    reader = READERS[kind]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"{kind}.txt"
        path.write_text(text)
        try:
            table = reader(path, INFO, clip=False) if kind != "results" else reader(path, INFO)
        except InputError as err:
            assert str(path) in str(err)
            assert err.line == target_line, (str(err), mutation)
            assert str(err).startswith(f"{path}:{target_line}: ")
            return
    # Only harmless edits may load (a zero-size box is valid in results), with every row.
    assert mutation in ("spaces", "none") or (mutation, kind) == ("zero", "results"), mutation
    assert len(table) == n_rows


@settings(max_examples=200, deadline=None)
@given(text=st.text(alphabet="0123456789,.-e \n\tnaxi", max_size=200))
def test_arbitrary_text_never_crashes(text):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "det.txt"
        path.write_text(text)
        for reader in (read_gt, read_detections, read_results):
            try:
                reader(path, INFO)
            except InputError as err:
                assert str(err).startswith(f"{path}:")
                assert err.line is not None and 1 <= err.line <= text.count("\n") + 1


def test_auto_score_rule_recognises_flags_and_saturated_margins():
    flags = auto_score_rule(np.array([0.0, 1.0, 1.0, 0.0]))
    assert flags == ScoreRule(None, "constant") and "flags" in flags.describe()
    assert auto_score_rule(np.array([1.0, 1.0])).transform == "constant"
    acf = np.array([0.5, 20.0, 40.0, 60.0, 120.0])  # 4 of 5 rows map above 0.99 at scale 1
    rule = auto_score_rule(acf)
    assert rule.transform == "logistic" and rule.scale == pytest.approx(40.0 / np.log(9.0))
    ones = np.ones(5, np.int64)
    table = BoxTable(
        frame=ones, track_id=-ones, box=np.tile([0.0, 0.0, 1.0, 1.0], (5, 1)),
        score=acf, cls=-ones, visibility=np.ones(5),
    )  # fmt: skip
    mapped = apply_score_rule(table, rule).score
    assert mapped[2] == pytest.approx(0.9) and np.all(np.diff(mapped) > 0)
    assert (apply_score_rule(table, flags).score == 1.0).all()
    dpm = np.array([-0.5, -0.4, 0.3, 2.1, 4.6])  # DPM-like margins stay at scale 1
    assert auto_score_rule(dpm) == ScoreRule(None, "logistic")


def test_track_prints_the_score_rule_it_used(tmp_path, synthetic_sequence, capsys):
    from polycepta.cli import main

    assert (
        main(["track", str(synthetic_sequence), "--cue", "none", "--out", str(tmp_path), "--quiet"])
        == 0
    )
    assert "detection scores: no score cut; scores unchanged" in capsys.readouterr().out


def test_integers_past_float_precision_are_refused(tmp_path):
    # 2**53 + 1 parses to 2**53, so a frame or id from 2**53 on may be misread.
    path = write(tmp_path, "1,9007199254740993,10,20,30,40,1,1,1\n")
    with pytest.raises(InputError, match="id must be an integer"):
        read_gt(path)
