"""polycepta.eval.metrics / report: TrackEval scores against hand-computed values and real data."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import data_root
from polycepta.eval import metrics, report
from polycepta.eval.metrics import evaluate, evaluate_tables
from polycepta.eval.results import COMBINED
from polycepta.io.mot import read_gt, read_seqinfo
from polycepta.structures import BoxTable, InputError, PolyceptaError, Sequence

DATA = data_root()
MOT16_09 = DATA / "MOT16" / "train" / "MOT16-09"
PETS09 = DATA / "MOT15" / "train-first500" / "PETS09-S2L1"

SEQINFO = (
    "[Sequence]\nname={name}\nimDir=img1\nframeRate=30\nseqLength={length}\n"
    "imWidth=640\nimHeight=480\nimExt=.jpg\n"
)
A = (100.0, 100.0, 50.0, 100.0)  # left, top, w, h of object A: far from B, so IoU(A, B) = 0
B = (400.0, 100.0, 50.0, 100.0)
FAR = (10.0, 300.0, 40.0, 80.0)  # overlaps nothing


def write_sequence(root: Path, name: str, gt_rows: list[tuple], length: int) -> Path:
    """A MOTChallenge sequence folder; gt rows are tuples written comma-separated."""
    folder = root / name
    (folder / "gt").mkdir(parents=True)
    (folder / "seqinfo.ini").write_text(SEQINFO.format(name=name, length=length))
    (folder / "gt" / "gt.txt").write_text("".join(",".join(map(str, r)) + "\n" for r in gt_rows))
    return folder


def write_results(folder: Path, name: str, rows: list[tuple]) -> Path:
    """A result file ``folder/name.txt``: rows (frame, id, box) -> frame,id,l,t,w,h,1,-1,-1,-1."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.txt"
    path.write_text("".join(f"{f},{i},{','.join(map(str, b))},1,-1,-1,-1\n" for f, i, b in rows))
    return path


def mot17_gt(rows: list[tuple]) -> list[tuple]:
    """(frame, id, box[, consider, class]) -> 9-column MOT17 gt rows (pedestrian by default)."""
    out = []
    for row in rows:
        frame, track, box = row[:3]
        consider, cls = row[3:5] if len(row) > 3 else (1, 1)
        out.append((frame, track, *box, consider, cls, 1))
    return out


def two_walkers(frames: int = 4) -> list[tuple]:
    return [(f, 1, A) for f in range(1, frames + 1)] + [(f, 2, B) for f in range(1, frames + 1)]


def only_pedestrians(gt_file: Path) -> list[tuple]:
    """The rows a perfect tracker would output: scored gt (consider=1, class 1)."""
    table = read_gt(gt_file)
    keep = (table.score == 1) & (table.cls == 1)
    return [
        (int(f), int(i), tuple(b))
        for f, i, b in zip(table.frame[keep], table.track_id[keep], table.xywh[keep], strict=True)
    ]


# --- perfect results --------------------------------------------------------------------------


def assert_perfect(result, name: str, sequence: str) -> None:
    for column in ("HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1", "IDP", "IDR"):
        assert result.get(name, sequence, column) == pytest.approx(100.0), column
    for column in ("IDSW", "FP", "FN"):
        assert result.get(name, sequence, column) == 0, column


def test_hand_made_ground_truth_against_itself_is_perfect(tmp_path):
    seq = write_sequence(tmp_path, "HAND-01", mot17_gt(two_walkers()), length=4)
    results = tmp_path / "res"
    write_results(results, "HAND-01", two_walkers())
    result = evaluate([seq], {"gt": results})
    assert result.protocols == {"HAND-01": "MOT17"}
    assert_perfect(result, "gt", "HAND-01")
    assert_perfect(result, "gt", COMBINED)
    assert result.get("gt", "HAND-01", "TP") == 8
    assert result.get("gt", "HAND-01", "MT") == 2
    assert isinstance(result.get("gt", "HAND-01", "IDSW"), int)
    assert isinstance(result.get("gt", "HAND-01", "HOTA"), float)


@pytest.mark.parametrize(("folder", "protocol"), [(MOT16_09, "MOT17"), (PETS09, "MOT15")])
def test_real_ground_truth_against_itself_is_perfect(tmp_path, folder, protocol):
    if not (folder / "gt" / "gt.txt").is_file():
        pytest.skip(f"{folder} not present (set POLYCEPTA_DATA to the shared data folder)")
    write_results(tmp_path, folder.name, only_pedestrians(folder / "gt" / "gt.txt"))
    result = evaluate([folder], {"gt": tmp_path})
    assert result.protocols == {folder.name: protocol}
    assert_perfect(result, "gt", folder.name)
    assert result.get("gt", folder.name, "GT_Dets") == len(
        only_pedestrians(folder / "gt" / "gt.txt")
    )


def test_pets09_consider_zero_rows_are_not_scored_and_boxes_on_them_are_false_positives(tmp_path):
    if not (PETS09 / "gt" / "gt.txt").is_file():
        pytest.skip(f"{PETS09} not present (set POLYCEPTA_DATA to the shared data folder)")
    gt = read_gt(PETS09 / "gt" / "gt.txt")
    every_row = [
        (int(f), int(i), tuple(b)) for f, i, b in zip(gt.frame, gt.track_id, gt.xywh, strict=True)
    ]
    write_results(tmp_path, PETS09.name, every_row)
    result = evaluate([PETS09], {"all": tmp_path})
    scored = int((gt.score == 1).sum())
    unscored = len(gt) - scored  # 174 rows with consider=0
    assert result.get("all", PETS09.name, "FP") == unscored > 0
    assert result.get("all", PETS09.name, "FN") == 0
    assert result.get("all", PETS09.name, "MOTA") == pytest.approx(100.0 * (1 - unscored / scored))


# peers.md, "Input detections alone" (each box its own id). The peers wrote result boxes rounded
# to 0.01 px, so do we here: on PETS09 that moves LocA from 72.449 (raw boxes) to 72.450, which
# the table prints as 72.5. With that, every printed digit must agree.
PEERS_DETECTIONS = [
    (MOT16_09, 0.0, {"TP": 3032, "FP": 486, "FN": 2225, "DetA": 40.0, "LocA": 77.6}),
    (PETS09, None, {"TP": 1966, "FP": 594, "FN": 572, "DetA": 47.8, "LocA": 72.5}),
]
PEERS_BOX_DECIMALS = 2


@pytest.mark.parametrize(("folder", "min_score", "expected"), PEERS_DETECTIONS)
def test_detections_alone_match_the_peers_table(tmp_path, folder, min_score, expected):
    if not (folder / "det" / "det.txt").is_file():
        pytest.skip(f"{folder} not present (set POLYCEPTA_DATA to the shared data folder)")
    det = np.loadtxt(folder / "det" / "det.txt", delimiter=",", ndmin=2)
    if min_score is not None:
        det = det[det[:, 6] >= min_score]
    boxes = np.round(det[:, 2:6], PEERS_BOX_DECIMALS)
    write_results(
        tmp_path,
        folder.name,
        [(int(r[0]), k + 1, tuple(b)) for k, (r, b) in enumerate(zip(det, boxes, strict=True))],
    )
    value = evaluate([folder], {"det": tmp_path}).values["det"][folder.name]
    assert {c: round(value[c], 1) for c in expected} == expected


# --- hand-computed errors ---------------------------------------------------------------------


def test_one_identity_switch_gives_hand_computed_clear_identity_and_hota(tmp_path):
    """A: id 10 in frames 1-2, id 11 in 3-4 (one switch); B: id 20 in frames 1-3 (one miss);
    one box on nothing in frame 1 (one false positive). 8 gt boxes, every match IoU 1."""
    seq = write_sequence(tmp_path, "HAND-02", mot17_gt(two_walkers()), length=4)
    rows = [(1, 10, A), (2, 10, A), (3, 11, A), (4, 11, A), (1, 20, B), (2, 20, B), (3, 20, B)]
    write_results(tmp_path / "res", "HAND-02", [*rows, (1, 30, FAR)])
    value = evaluate([seq], {"t": tmp_path / "res"}).values["t"]["HAND-02"]
    assert (value["IDSW"], value["FP"], value["FN"], value["TP"]) == (1, 1, 1, 7)
    assert value["MOTA"] == pytest.approx(100 * (1 - (1 + 1 + 1) / 8))  # 62.5
    # Best one-to-one id pairing: A-10 (2 boxes), B-20 (3): IDTP 5 of 8 gt and 8 result boxes.
    assert value["IDF1"] == pytest.approx(100 * 2 * 5 / (8 + 8))  # 62.5
    assert value["IDR"] == pytest.approx(100 * 5 / 8)
    # HOTA: DetA = 7 / (7 + 1 + 1); AssA averages TPA/(TPA+FNA+FPA) over the 7 matches:
    # 2/(2+2+0) each on 2 matches, B-20: 3/(3+1+0) on 3 matches.
    det_a, ass_a = 7 / 9, (2 * 0.5 + 2 * 0.5 + 3 * 0.75) / 7
    assert value["DetA"] == pytest.approx(100 * det_a)
    assert value["AssA"] == pytest.approx(100 * ass_a)
    assert value["HOTA"] == pytest.approx(100 * math.sqrt(det_a * ass_a))
    assert (value["MT"], value["PT"], value["ML"]) == (1, 1, 0)  # B tracked 3/4 < 80%


def test_mot17_protocol_ignores_distractors_but_counts_boxes_on_other_unscored_gt(tmp_path):
    gt = mot17_gt(
        [
            (1, 1, A),
            (1, 2, B, 0, 8),  # distractor: a box on it is dropped
            (1, 3, FAR, 0, 9),  # occluder (not a distractor class): a box on it is an FP
        ]
    )
    seq = write_sequence(tmp_path, "HAND-03", gt, length=1)
    write_results(tmp_path / "res", "HAND-03", [(1, 1, A), (1, 2, B), (1, 3, FAR)])
    result = evaluate([seq], {"t": tmp_path / "res"})
    assert result.protocols == {"HAND-03": "MOT17"}
    assert (result.get("t", "HAND-03", "TP"), result.get("t", "HAND-03", "FP")) == (1, 1)
    assert result.get("t", "HAND-03", "GT_Dets") == 1
    # Forcing MOT15 drops the class logic: both unscored boxes become false positives.
    forced = evaluate([seq], {"t": tmp_path / "res"}, benchmark="MOT15")
    assert forced.protocols == {"HAND-03": "MOT15"}
    assert forced.get("t", "HAND-03", "FP") == 2


def test_mot15_gt_is_detected_and_consider_zero_rows_are_unscored(tmp_path):
    gt = [(1, 1, *A, 1, -1, -1, -1), (1, 2, *B, 0, -1, -1, -1), (2, 1, *A, 1, 5.5, -2.0, 0)]
    seq = write_sequence(tmp_path, "HAND-04", gt, length=2)
    write_results(tmp_path / "res", "HAND-04", [(1, 7, A), (1, 8, B), (2, 7, A)])
    result = evaluate([seq], {"t": tmp_path / "res"})
    assert result.protocols == {"HAND-04": "MOT15"}
    value = result.values["t"]["HAND-04"]
    assert (value["TP"], value["FP"], value["FN"], value["GT_Dets"]) == (2, 1, 0, 2)


def test_frames_beyond_seqlength_in_gt_are_an_error_naming_the_line(tmp_path):
    seq = write_sequence(tmp_path, "HAND-05", mot17_gt(two_walkers(frames=4)), length=3)
    write_results(tmp_path / "res", "HAND-05", [])
    with pytest.raises(InputError, match=r"gt\.txt:4: frame 4 out of range 1\.\.3"):
        evaluate([seq], {"t": tmp_path / "res"})


def test_combined_row_sums_two_sequences_of_different_protocols(tmp_path):
    seq17 = write_sequence(tmp_path / "gt", "S17", mot17_gt(two_walkers()), length=4)
    seq15 = write_sequence(tmp_path / "gt", "S15", [(1, 1, *A, 1, -1, -1, -1)], length=2)
    results = tmp_path / "res"
    write_results(results, "S17", [(1, 1, A), (2, 1, A), (3, 2, A), (4, 2, A)])  # 1 IDSW, 4 FN
    write_results(results, "S15", [(1, 1, A), (2, 1, FAR)])  # 1 FP
    result = evaluate([seq17, seq15], {"t": results})
    assert result.protocols == {"S15": "MOT15", "S17": "MOT17"}
    total = result.combined("t")
    assert (total["TP"], total["FP"], total["FN"], total["IDSW"]) == (5, 1, 4, 1)
    assert total["MOTA"] == pytest.approx(100 * (1 - (1 + 4 + 1) / 9))
    assert total["GT_IDs"] == 3


def test_allow_missing_scores_a_missing_file_as_empty(tmp_path):
    seq = write_sequence(tmp_path, "HAND-06", mot17_gt(two_walkers()), length=4)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"empty/HAND-06\.txt: result set 'e' has no result"):
        evaluate([seq], {"e": tmp_path / "empty"})
    result = evaluate([seq], {"e": tmp_path / "empty"}, allow_missing=True)
    assert (result.get("e", "HAND-06", "FN"), result.get("e", "HAND-06", "TP")) == (8, 0)
    assert result.get("e", "HAND-06", "HOTA") == 0.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "1,1,100,100,50,100,1,-1,-1,-1\n1,1,400,100,50,100,1,-1,-1,-1\n",
            ":2: id 1 appears twice",
        ),
        ("1,1,100,100,50,100,1,-1,-1,-1\n\n2,1,100,abc,50,100,1,-1,-1,-1\n", ":3: column 4"),
        ("1,1,100,100,50\n", ":1: 5 columns"),
        ("9,1,100,100,50,100,1,-1,-1,-1\n", ":1: frame 9 out of range 1..4"),
    ],
)
def test_malformed_result_file_is_an_input_error_naming_file_and_line(tmp_path, text, message):
    seq = write_sequence(tmp_path, "HAND-07", mot17_gt(two_walkers()), length=4)
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "HAND-07.txt").write_text(text)
    with pytest.raises(InputError) as error:
        evaluate([seq], {"bad": tmp_path / "res"})
    assert str(error.value).startswith(str(tmp_path / "res" / "HAND-07.txt"))
    assert message in str(error.value)


def test_result_columns_eight_to_ten_do_not_reach_trackeval(tmp_path):
    """MOT15-style results carry world x,y,z in columns 8-10; TrackEval would read column 8 as
    a class and refuse anything above 1, so they are written as -1."""
    seq = write_sequence(tmp_path, "HAND-08", mot17_gt(two_walkers(frames=1)), length=1)
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "HAND-08.txt").write_text(
        "1,1,100,100,50,100,1,7.5,3,0\n1,2,400,100,50,100,1,12,3,0\n"
    )
    assert evaluate([seq], {"t": tmp_path / "res"}).get("t", "HAND-08", "MOTA") == 100.0


def test_bad_calls_are_polycepta_errors(tmp_path):
    seq = write_sequence(tmp_path / "a", "HAND-09", mot17_gt(two_walkers()), length=4)
    twin = write_sequence(tmp_path / "b", "HAND-09", mot17_gt(two_walkers()), length=4)
    single = write_results(tmp_path / "res", "HAND-09", two_walkers())
    with pytest.raises(PolyceptaError, match="two ground-truth sequences are named HAND-09"):
        evaluate([seq, twin], {"t": tmp_path / "res"})
    with pytest.raises(InputError, match="a single result file fits one sequence"):
        evaluate([seq, write_sequence(tmp_path, "EMPTY", [], 1)], {"t": single})
    with pytest.raises(PolyceptaError, match="unknown metric 'MOTX'"):
        evaluate([seq], {"t": single}, metrics=["MOTX"])
    with pytest.raises(PolyceptaError, match="unknown benchmark 'MOT99'"):
        evaluate([seq], {"t": single}, benchmark="MOT99")
    with pytest.raises(InputError, match="not a sequence folder with ground truth"):
        evaluate([tmp_path / "res"], {"t": single})


def test_a_metric_subset_only_reports_its_columns_and_counts(tmp_path):
    seq = write_sequence(tmp_path, "HAND-10", mot17_gt(two_walkers()), length=4)
    single = write_results(tmp_path / "res", "HAND-10", two_walkers())
    result = evaluate([seq], {"t": single}, metrics=["hota"])
    assert "HOTA" in result.columns and "GT_Dets" in result.columns
    assert "MOTA" not in result.columns and "IDF1" not in result.columns


def test_temporary_folders_are_removed_also_after_errors(tmp_path, monkeypatch):
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    seq = write_sequence(tmp_path, "HAND-11", mot17_gt(two_walkers()), length=4)
    good = write_results(tmp_path / "good", "HAND-11", two_walkers())
    evaluate([seq], {"t": good})
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "HAND-11.txt").write_text(
        "1,1,1,1,1,1,1,-1,-1,-1\n1,1,1,1,1,1,1,-1,-1,-1\n"
    )
    with pytest.raises(InputError):
        evaluate([seq], {"t": good, "u": tmp_path / "bad"})
    evaluate_tables(seq, {"t": BoxTable.empty()})
    assert list(scratch.iterdir()) == []


def test_evaluation_prints_nothing(tmp_path, capfd):
    seq = write_sequence(tmp_path, "HAND-12", mot17_gt(two_walkers()), length=4)
    evaluate([seq], {"t": write_results(tmp_path / "res", "HAND-12", two_walkers())})
    with pytest.raises(InputError):
        evaluate([seq], {"t": tmp_path / "nothing"})
    assert capfd.readouterr() == ("", "")


def test_importing_the_metrics_module_prints_nothing():
    """TrackEval's package import prints a BURST/pycocotools error unless it is contained."""
    done = subprocess.run(
        [sys.executable, "-c", "import polycepta.eval.metrics"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert (done.stdout, done.stderr) == ("", "")


# --- in-memory tables ---------------------------------------------------------------------------


def table(rows: list[tuple]) -> BoxTable:
    """(frame, id, left-top-w-h box) rows -> BoxTable."""
    if not rows:
        return BoxTable.empty()
    xywh = np.array([r[2] for r in rows], dtype=np.float64)
    n = len(rows)
    return BoxTable(
        frame=[r[0] for r in rows],
        track_id=[r[1] for r in rows],
        box=np.column_stack([xywh[:, :2], xywh[:, :2] + xywh[:, 2:]]),
        score=np.ones(n),
        cls=np.ones(n, np.int64),
        visibility=np.ones(n),
    )


def test_evaluate_tables_on_an_in_memory_sequence(tmp_path):
    gt = table(two_walkers())
    info = read_seqinfo(write_sequence(tmp_path, "MEM-01", [], length=4))
    sequence = Sequence(info=info, root=tmp_path / "nowhere", gt=gt)
    switched = table(
        [(1, 10, A), (2, 10, A), (3, 11, A), (4, 11, A), *[(f, 20, B) for f in range(1, 5)]]
    )
    result = evaluate_tables(sequence, {"perfect": gt, "switch": switched})
    assert_perfect(result, "perfect", "MEM-01")
    assert result.get("switch", "MEM-01", "IDSW") == 1
    assert result.get("switch", "MEM-01", "MOTA") == pytest.approx(100 * (1 - 1 / 8))


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    permutation_seed=st.integers(0, 2**31 - 1),
    extra_frames=st.lists(st.integers(1, 6), max_size=4, unique=True),
)
def test_metrics_ignore_id_values_and_each_stray_box_is_one_false_positive(
    tmp_path, permutation_seed, extra_frames
):
    """Renaming result ids changes nothing; a box overlapping nothing adds exactly one FP."""
    seq = tmp_path / "PROP-01"
    if not seq.exists():
        write_sequence(tmp_path, "PROP-01", mot17_gt(two_walkers(frames=6)), length=6)
    rows = [
        (1, 1, A),
        (2, 1, A),
        (3, 1, A),
        (4, 2, A),
        (5, 2, A),
        *[(f, 3, B) for f in range(1, 6)],
    ]
    ids = np.random.default_rng(permutation_seed).permutation(1000)[:4] + 1
    renamed = [(f, int(ids[i]), b) for f, i, b in rows]
    strays = [(f, int(ids[0]) + 5000 + f, FAR) for f in extra_frames]
    result = evaluate_tables(seq, {"base": table(rows), "renamed": table(renamed + strays)})
    base, other = result.values["base"]["PROP-01"], result.values["renamed"]["PROP-01"]
    assert other["FP"] == base["FP"] + len(extra_frames)
    unchanged = ("TP", "FN", "IDSW", "MT", "Frag") if extra_frames else result.columns
    for column in unchanged:
        assert other[column] == pytest.approx(base[column]), column


# --- KITTI --------------------------------------------------------------------------------------

KITTI_TAIL = "0 0 0 0 0 0 0"  # h w l x y z ry: unused in 2D


def kitti_row(frame, track, kind, box, truncated=0, occluded=0, score=None):
    x1, y1, x2, y2 = box
    end = "" if score is None else f" {score}"
    return (
        f"{frame} {track} {kind} {truncated} {occluded} -10 {x1} {y1} {x2} {y2} {KITTI_TAIL}{end}\n"
    )


CAR1 = (100, 100, 200, 180)
CAR2 = (300, 100, 420, 190)
DONTCARE = (500, 50, 600, 150)


def write_kitti(tmp_path: Path) -> Path:
    labels = tmp_path / "training" / "label_02"
    labels.mkdir(parents=True)
    rows = [kitti_row(f, 0, "Car", CAR1) for f in range(3)]
    rows += [kitti_row(f, 1, "Car", CAR2) for f in range(3)]
    rows += [kitti_row(f, -1, "DontCare", DONTCARE) for f in range(3)]
    rows += [kitti_row(0, 2, "Pedestrian", (20, 200, 60, 300))]
    (labels / "0000.txt").write_text("".join(rows))
    return labels / "0000.txt"


def test_kitti_ground_truth_against_itself_and_its_ignore_rules(tmp_path):
    label = write_kitti(tmp_path)
    perfect = tmp_path / "perfect"
    perfect.mkdir()
    (perfect / "0000.txt").write_text(label.read_text())
    noisy = tmp_path / "noisy"
    noisy.mkdir()
    extra = [
        kitti_row(1, 7, "Car", (510, 60, 590, 140)),  # inside DontCare: dropped
        kitti_row(1, 8, "Car", (10, 10, 60, 30)),  # 20 px high, unmatched: dropped
        kitti_row(2, 9, "Car", (700, 200, 800, 300)),  # a real false positive
    ]
    (noisy / "0000.txt").write_text(label.read_text() + "".join(extra))
    result = evaluate([label], {"gt": perfect, "noisy": noisy}, kitti=True)
    assert result.protocols == {"0000": "KITTI-car"}
    assert_perfect(result, "gt", "0000")
    assert result.get("gt", "0000", "GT_Dets") == 6
    assert result.get("noisy", "0000", "FP") == 1
    pedestrians = evaluate([label], {"gt": perfect}, benchmark="KITTI", kitti_class="pedestrian")
    assert pedestrians.get("gt", "0000", "GT_Dets") == 1
    assert pedestrians.get("gt", "0000", "HOTA") == pytest.approx(100.0)


def test_kitti_sequence_length_comes_from_its_image_folder(tmp_path):
    label = write_kitti(tmp_path)
    images = tmp_path / "training" / "image_02" / "0000"
    images.mkdir(parents=True)
    for frame in range(2):  # fewer images than labelled frames
        (images / f"{frame:06d}.png").write_bytes(b"")
    with pytest.raises(InputError, match=r"0000\.txt:3: frame 2 out of range 0\.\.1"):
        evaluate([label], {"gt": label}, kitti=True)


def test_malformed_kitti_result_names_file_and_line(tmp_path):
    label = write_kitti(tmp_path)
    bad = tmp_path / "bad" / "0000.txt"
    bad.parent.mkdir()
    bad.write_text(kitti_row(0, 0, "Car", CAR1) + kitti_row(1, 0, "Bus", CAR1))
    with pytest.raises(InputError, match=r"bad/0000\.txt:2: object type 'Bus' \(column 3\)"):
        evaluate([label], {"t": bad.parent}, kitti=True)


def test_inverted_kitti_boxes_name_file_and_line(tmp_path):
    label = write_kitti(tmp_path)
    bad = tmp_path / "bad" / "0000.txt"
    bad.parent.mkdir()
    bad.write_text(kitti_row(0, 0, "Car", CAR1) + kitti_row(1, 0, "Car", (50, 50, 10, 10)))
    with pytest.raises(InputError, match=r"bad/0000\.txt:2: box needs right > left"):
        evaluate([label], {"t": bad.parent}, kitti=True)
    label.write_text(label.read_text() + kitti_row(2, 5, "Car", (80, 90, 80, 120)))  # empty
    lines = len(label.read_text().splitlines())
    with pytest.raises(InputError, match=rf"0000\.txt:{lines}: box needs right > left"):
        evaluate([label], {"t": bad.parent}, kitti=True)


# --- discovery and naming -----------------------------------------------------------------------


def test_find_gt_sequences_and_result_set_names(tmp_path):
    write_sequence(tmp_path / "data" / "train", "S1", mot17_gt(two_walkers()), length=4)
    write_sequence(tmp_path / "data" / "train", "S2", mot17_gt(two_walkers()), length=4)
    (tmp_path / "data" / "test" / "S3").mkdir(parents=True)  # no gt: not scored
    (tmp_path / "data" / "test" / "S3" / "seqinfo.ini").write_text(
        SEQINFO.format(name="S3", length=1)
    )
    found = metrics.find_gt_sequences(tmp_path / "data")
    assert [p.name for p in found] == ["S1", "S2"]
    runs = [
        tmp_path / "a" / "run",
        tmp_path / "b" / "run",
        tmp_path / "c" / "x",
        tmp_path / "c" / "x",
    ]
    for path in runs:
        path.mkdir(parents=True, exist_ok=True)
    assert list(metrics.name_result_sets(runs)) == ["a/run", "b/run", "x", "x#2"]
    assert list(metrics.name_result_sets([write_results(tmp_path, "S1", [])])) == ["S1"]


# --- report -------------------------------------------------------------------------------------


def two_set_result(tmp_path):
    seq = write_sequence(tmp_path, "HAND-13", mot17_gt(two_walkers()), length=4)
    perfect = write_results(tmp_path / "perfect", "HAND-13", two_walkers())
    half = write_results(tmp_path / "half", "HAND-13", two_walkers(frames=2))
    return evaluate([seq], {"perfect": perfect, "half": half})


def test_report_table_has_a_row_per_set_and_sequence_plus_combined(tmp_path):
    text = report.format_table(two_set_result(tmp_path))
    lines = text.splitlines()
    assert lines[0].split()[:5] == ["result", "set", "sequence", "protocol", "HOTA"]
    data = [line.split() for line in lines if line and line[0] not in "-r"]
    assert [(d[0], d[1]) for d in data] == [
        ("perfect", "HAND-13"),
        ("perfect", COMBINED),
        ("half", "HAND-13"),
        ("half", COMBINED),
    ]
    header = lines[0].replace("result set", "result_set").split()
    fn_column = header.index("FN")
    assert [d[fn_column] for d in data] == ["0", "0", "4", "4"]
    assert data[0][header.index("MOTA")] == "100.0"
    assert len({len(line) for line in lines if line[0] not in "-"}) == 1  # fixed width


def test_report_csv_and_json_round_trip_and_write_atomically(tmp_path):
    result = two_set_result(tmp_path)
    out = tmp_path / "out"
    report.write_csv(result, out / "scores.csv")
    report.write_json(result, out / "scores.json")
    assert sorted(p.name for p in out.iterdir()) == ["scores.csv", "scores.json"]
    table_rows = list(csv.DictReader(io.StringIO((out / "scores.csv").read_text())))
    assert [(r["result_set"], r["sequence"]) for r in table_rows] == [
        ("perfect", "HAND-13"),
        ("perfect", COMBINED),
        ("half", "HAND-13"),
        ("half", COMBINED),
    ]
    assert float(table_rows[2]["MOTA"]) == pytest.approx(result.get("half", "HAND-13", "MOTA"))
    assert int(table_rows[2]["FN"]) == 4
    document = json.loads((out / "scores.json").read_text())
    assert document["protocols"] == {"HAND-13": "MOT17"}
    assert document["results"]["half"][COMBINED] == result.combined("half")
    assert document["columns"] == list(result.columns)


def test_trackeval_exceptions_become_one_line_polycepta_errors(tmp_path, capfd):
    """io.mot accepts any integer class; TrackEval refuses classes outside MOTChallenge's 1-13."""
    seq = write_sequence(tmp_path, "HAND-14", mot17_gt([(1, 1, A), (1, 2, B, 0, 14)]), length=1)
    single = write_results(tmp_path / "res", "HAND-14", [(1, 1, A)])
    with pytest.raises(
        PolyceptaError, match=r"TrackEval could not score HAND-14: .*invalid gt cl"
    ) as e:
        evaluate([seq], {"t": single})
    assert not isinstance(e.value, InputError) and "\n" not in str(e.value)
    assert capfd.readouterr() == ("", "")
