"""`polycepta eval` end to end: exit codes, printed table, CSV / JSON files, error messages."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from polycepta.cli import main
from polycepta.commands import eval as eval_command
from polycepta.eval import metrics

SEQINFO = (
    "[Sequence]\nname={name}\nimDir=img1\nframeRate=30\nseqLength={length}\n"
    "imWidth=640\nimHeight=480\nimExt=.jpg\n"
)
# Two walkers over 3 frames as frame,id,left,top,w,h: MOT17 gt appends consider,class,visibility,
# results append score,-1,-1,-1.
WALKERS = [f"{f},{i},{x},100,50,100" for f in (1, 2, 3) for i, x in ((1, 100), (2, 400))]


def make_dataset(root: Path, names=("CLI-01", "CLI-02")) -> Path:
    for name in names:
        folder = root / "train" / name
        (folder / "gt").mkdir(parents=True)
        (folder / "seqinfo.ini").write_text(SEQINFO.format(name=name, length=3))
        (folder / "gt" / "gt.txt").write_text("".join(f"{row},1,1,1\n" for row in WALKERS))
    return root


def make_results(folder: Path, names=("CLI-01", "CLI-02"), rows=WALKERS) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        (folder / f"{name}.txt").write_text("".join(f"{row},1,-1,-1,-1\n" for row in rows))
    return folder


def test_eval_end_to_end_prints_the_table_and_writes_csv_and_json(tmp_path, capsys):
    data = make_dataset(tmp_path / "data")
    perfect = make_results(tmp_path / "runs" / "perfect")
    first_frame_only = make_results(tmp_path / "runs" / "short", rows=WALKERS[:2])
    out_csv, out_json = tmp_path / "out" / "scores.csv", tmp_path / "out" / "scores.json"
    argv = ["eval", str(data), str(perfect), str(first_frame_only)]
    code = main([*argv, "--csv", str(out_csv), "--json", str(out_json)])
    printed = capsys.readouterr()
    assert code == 0 and printed.err == ""
    table = [line.split() for line in printed.out.splitlines() if line.startswith(("perf", "sho"))]
    assert [row[:2] for row in table] == [
        ["perfect", "CLI-01"],
        ["perfect", "CLI-02"],
        ["perfect", "COMBINED"],
        ["short", "CLI-01"],
        ["short", "CLI-02"],
        ["short", "COMBINED"],
    ]
    assert f"wrote {out_csv}" in printed.out and f"wrote {out_json}" in printed.out

    rows = {(r["result_set"], r["sequence"]): r for r in csv.DictReader(out_csv.open())}
    assert float(rows["perfect", "COMBINED"]["HOTA"]) == pytest.approx(100.0)
    # "short" keeps frame 1 of 3: 2 of 6 boxes per sequence, 8 misses over both.
    assert int(rows["short", "COMBINED"]["FN"]) == 8
    assert float(rows["short", "CLI-01"]["MOTA"]) == pytest.approx(100 * 2 / 6)
    document = json.loads(out_json.read_text())
    assert document["protocols"] == {"CLI-01": "MOT17", "CLI-02": "MOT17"}
    assert document["results"]["short"]["COMBINED"]["TP"] == 4


def test_eval_of_one_sequence_against_a_single_result_file(tmp_path, capsys):
    data = make_dataset(tmp_path / "data", names=("CLI-03",))
    result_file = make_results(tmp_path / "runs", names=("CLI-03",)) / "CLI-03.txt"
    sequence = data / "train" / "CLI-03"
    assert main(["eval", str(sequence), str(result_file), "--metrics", "CLEAR"]) == 0
    out = capsys.readouterr().out
    assert "MOTA" in out and "HOTA" not in out
    assert any(line.split()[:2] == ["CLI-03", "COMBINED"] for line in out.splitlines())


def test_a_bad_result_line_exits_2_naming_file_and_line_without_traceback(tmp_path, capsys):
    data = make_dataset(tmp_path / "data")
    runs = make_results(tmp_path / "runs" / "broken")
    bad = runs / "CLI-02.txt"
    lines = bad.read_text().splitlines()
    lines[3] = "2,2,400,100,fifty,100,1,-1,-1,-1"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["eval", str(data), str(runs)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:4:" in err and "'fifty'" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_missing_result_file_exits_2_unless_allowed(tmp_path, capsys):
    data = make_dataset(tmp_path / "data")
    runs = make_results(tmp_path / "runs" / "partial", names=("CLI-01",))
    assert main(["eval", str(data), str(runs)]) == 2
    err = capsys.readouterr().err
    assert str(runs / "CLI-02.txt") in err and "no result file for sequence CLI-02" in err
    assert main(["eval", str(data), str(runs), "--allow-missing"]) == 0
    out = capsys.readouterr().out
    header = out.splitlines()[0].replace("result set", "result_set").split()
    row = next(r for r in map(str.split, out.splitlines()) if r[:2] == ["partial", "CLI-02"])
    assert row[header.index("FN")] == "6"


def test_help_explains_every_argument(capsys):
    with pytest.raises(SystemExit) as done:
        main(["eval", "--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for word in ("GT_DATASET_OR_SEQ", "RESULTS", "--benchmark", "--metrics", "--csv", "--json"):
        assert word in text
    for explained in ("seqLength", "COMBINED", "--allow-missing", "consider=0", "--kitti-class"):
        assert explained in text


def test_command_choices_match_the_library():
    assert eval_command.BENCHMARK_CHOICES == metrics.BENCHMARKS
    assert eval_command.METRIC_CHOICES == metrics.METRIC_FAMILIES
    assert eval_command.KITTI_CLASS_CHOICES == metrics.KITTI_EVAL_CLASSES


def test_kitti_benchmark_from_the_command_line(tmp_path, capsys):
    labels = tmp_path / "training" / "label_02"
    labels.mkdir(parents=True)
    row = "{f} 0 Car 0 0 -10 100 100 200 180 0 0 0 0 0 0 0\n"
    (labels / "0007.txt").write_text("".join(row.format(f=f) for f in range(3)))
    runs = tmp_path / "runs" / "mine"
    runs.mkdir(parents=True)
    (runs / "0007.txt").write_text(row.format(f=0) + row.format(f=2))
    assert main(["eval", str(tmp_path / "training"), str(runs), "--benchmark", "KITTI"]) == 0
    out = capsys.readouterr().out
    header = out.splitlines()[0].replace("result set", "result_set").split()
    line = next(r for r in map(str.split, out.splitlines()) if r[:2] == ["mine", "0007"])
    assert line[header.index("protocol")] == "KITTI-car"
    assert (line[header.index("FN")], line[header.index("FP")]) == ("1", "0")
    # the car is tracked in 2 of its 3 frames: partly tracked (MT needs 80 %, ML is < 20 %)
    assert [line[header.index(c)] for c in ("MT", "PT", "ML")] == ["0", "1", "0"]
