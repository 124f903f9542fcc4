"""The appearance-quality study: windows, percentiles, co-present cosines by hand, row
selection, fair training of every row, tables, plots, cross-category support, and the command
end to end on a synthetic sequence."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from helpers.objects import fake_objects
from polycepta.appearance.checkpoint import save_checkpoint
from polycepta.appearance.model import Polycepta
from polycepta.appearance.reid import ReidHead
from polycepta.cli import main
from polycepta.data.quality import GapQuality, gap_quality, raw_estimates
from polycepta.data.sequences import ObjectSequence
from polycepta.structures import PolyceptaError
from polycepta.study.cross import (
    CategoryData,
    CrossCategoryConfig,
    check_support,
    class_counts,
    run_cross_category,
    transfer_gaps,
)
from polycepta.study.metrics import (
    Windows,
    copresent_pairs,
    lifetime_curve,
    long_lived,
    pair_similarity,
    summarize_gap,
    window_quality,
)
from polycepta.study.plots import write_plots
from polycepta.study.report import (
    cross_markdown,
    csv_text,
    format_markdown,
    format_table,
    write_reports,
)
from polycepta.study.rows import ROW_BY_KEY, ROWS, select_rows
from polycepta.study.table import StudyConfig, Trainers, run_study
from polycepta.train.loop import EpochLog, TrainConfig

REPO = Path(__file__).resolve().parents[1]
WEIGHTS = REPO.parent / "shared" / "weights" / "mobilenet_v3_small_features_imagenet1k_v1.pt"


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """As `polycepta study` runs: the cell's tiny ops only lose from more threads (on a loaded
    2-core machine, 2 threads made them an order of magnitude slower)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def quality(similarity, lifetime, gap=1) -> GapQuality:
    similarity = np.asarray(similarity, float)
    n = len(similarity)
    return GapQuality(
        gap=gap,
        similarity=similarity,
        margin=np.linspace(-0.1, 0.3, n),
        switched=np.arange(n) % 4 == 0,
        frame=np.arange(n),
        lifetime=np.asarray(lifetime, np.int64),
    )


# ----------------------------------------------------------------------------- statistics


def test_windows_take_start_below_and_end_at_or_above_their_lifetimes():
    rng = np.random.default_rng(0)
    lifetime = np.array([0, 5, 9, 10, 50, 99, 100, 101, 150, 200])
    sim = rng.random(len(lifetime))
    q = quality(sim, lifetime)
    m = summarize_gap(q, q, Windows(start_lifetime=10, end_lifetime=100), window_objects=4)
    start, end = sim[:3], sim[6:]  # lifetimes 0, 5, 9 | 100, 101, 150, 200
    assert (m.start.pairs, m.end.pairs) == (3, 4)
    assert m.start.p50 == pytest.approx(np.percentile(start, 50))
    assert m.start.p10 == pytest.approx(np.percentile(start, 10))
    assert m.end.p50 == pytest.approx(np.percentile(end, 50))
    assert m.end.p10 == pytest.approx(np.percentile(end, 10))
    assert m.switches == 3 and m.switch_rate == pytest.approx(0.3)
    assert m.margin == pytest.approx(0.1) and m.window_objects == 4


def test_an_empty_window_gives_nan_not_an_error():
    q = quality([0.5, 0.6], [0, 1])
    m = summarize_gap(q, q, Windows(10, 100), 1)
    assert m.end.pairs == 0 and math.isnan(m.end.p50) and math.isnan(m.end.p10)


def test_windows_reject_an_end_before_the_start():
    with pytest.raises(ValueError):
        Windows(start_lifetime=20, end_lifetime=10)


def objects_with_spans(spans, d=8, seed=0):
    rng = np.random.default_rng(seed)
    return [
        ObjectSequence("s", i + 1, np.arange(3, 3 + n + 1), rng.random((n + 1, d), np.float32))
        for i, n in enumerate(spans)
    ]


def test_window_pairs_come_from_long_lived_objects_with_their_own_similarities():
    objects = objects_with_spans([5, 30, 12, 40])
    assert long_lived(objects, 12).tolist() == [False, True, True, True]
    est = raw_estimates(objects)
    windowed, n = window_quality(objects, est, 1, Windows(2, 12))
    # A pair's similarity is its own object's cos(X_t, X_t+1), whoever else is present.
    expected = []
    for o in objects[1:]:
        x = o.embeddings / np.linalg.norm(o.embeddings, axis=1, keepdims=True)
        expected += np.einsum("td,td->t", x[:-1], x[1:]).tolist()
    assert n == 3
    np.testing.assert_allclose(np.sort(windowed.similarity), np.sort(expected), rtol=1e-6)
    everyone, n_all = window_quality(objects, est, 1, Windows(2, 12, long_lived_only=False))
    assert n_all == 4 and everyone.pairs == gap_quality(objects, est, 1).pairs == 5 + 30 + 12 + 40


def test_no_long_lived_object_gives_empty_windows():
    objects = objects_with_spans([5, 6])
    windowed, n = window_quality(objects, raw_estimates(objects), 1, Windows(2, 12))
    assert (windowed.pairs, n) == (0, 0)
    m = summarize_gap(gap_quality(objects, raw_estimates(objects), 1), windowed, Windows(2, 12), n)
    assert m.pairs == 11 and m.start.pairs == 0 and math.isnan(m.start.p50)


def test_lifetime_curve_bins_by_hand():
    lifetime = np.array([0, 1, 2, 3, 4, 5, 6, 12])
    sim = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.9])
    c = lifetime_curve(sim, lifetime, bin_width=5, min_pairs=2)
    assert c.lifetime.tolist() == [0, 5] and c.pairs.tolist() == [5, 2]  # bin 10 has 1 pair
    assert c.p50.tolist() == pytest.approx([0.3, 0.65])
    assert c.p10[0] == pytest.approx(np.percentile(sim[:5], 10))
    assert c.p75[1] == pytest.approx(np.percentile([0.6, 0.7], 75))


def test_copresent_similarity_by_hand():
    # Objects 1 and 2 share frames 2-3, object 3 is alone in another scene.
    a = ObjectSequence("s", 1, np.array([1, 2, 3]), np.array([[1, 0], [1, 0], [0, 1]], np.float32))
    b = ObjectSequence("s", 2, np.array([2, 3]), np.array([[1, 1], [0, 2]], np.float32))
    c = ObjectSequence("t", 3, np.array([2, 3]), np.array([[1, 0], [1, 0]], np.float32))
    pairs = copresent_pairs([a, b, c])
    assert len(pairs.a) == 2 and pairs.lifetime.tolist() == [0, 1]
    vectors = raw_estimates([a, b, c])
    s = pair_similarity(vectors, pairs, at=2)
    cosines = [1 / math.sqrt(2), 1.0]  # frame 2: (1,0)·(1,1); frame 3: (0,1)·(0,2)
    assert s.pairs == 2
    assert s.mean == pytest.approx(np.mean(cosines)) and s.std == pytest.approx(np.std(cosines))
    assert (s.min, s.max) == (pytest.approx(cosines[0]), pytest.approx(1.0))
    assert s.at_frame == pytest.approx(1.0)  # the pair's 2nd shared frame


# ----------------------------------------------------------------------------- rows


def test_row_groups_expand_in_table_order():
    keys = [r.key for r in select_rows(["learning", "raw"])]
    assert keys == ["raw", "full", "no_orth", "no_erasure"]
    assert [r.key for r in select_rows("raw,ema,reid,ablations,learning".split(","))] == [
        r.key for r in ROWS
    ]
    with pytest.raises(PolyceptaError, match="unknown study row 'vrr2'"):
        select_rows(["vrr2"])


class RecordingTrainer:
    """Stands in for train_polycepta / train_reid: records its inputs, keeps epoch 0 (the
    identity initialisation) as best and saves it where the real trainer would."""

    def __init__(self, kind: str):
        self.kind, self.calls = kind, []

    def __call__(self, model, train, validation, config, out, metadata=None, progress=True):
        initial = {k: v.clone() for k, v in model.state_dict().items()}
        self.calls.append(
            {
                "train": train,
                "validation": validation,
                "config": config,
                "initial": initial,
                "progress": progress,
            }
        )
        save_checkpoint(
            out, model, kind=self.kind, best_epoch=0, train_config=dataclasses.asdict(config)
        )
        nan = float("nan")
        return [EpochLog(0, 0, nan, nan, 0.0, {}, 0.0)] + [
            EpochLog(e, 1, 1.0, 1.0, 0.0, {}, -1.0) for e in range(1, config.epochs + 1)
        ]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    train = fake_objects(8, 25, seed=1)
    validation = fake_objects(8, 25, seed=2)
    trainers = Trainers(RecordingTrainer("polycepta"), RecordingTrainer("reid"))
    config = StudyConfig(
        gaps=(1, 5), windows=Windows(5, 15), train=TrainConfig(epochs=3, seed=11), rows=("all",)
    )
    workdir = tmp_path_factory.mktemp("study")
    result = run_study(
        train, validation, config, workdir / "models", trainers=trainers, progress=False
    )
    return result, trainers, train, validation, workdir


def test_every_trained_row_gets_the_same_data_epochs_seed_and_initialisation(study):
    _, trainers, train, validation, _ = study
    calls = trainers.polycepta.calls
    assert len(calls) == 6 and len(trainers.reid.calls) == 1
    for call in [*calls, *trainers.reid.calls]:
        assert call["train"] is train and call["validation"] is validation
        assert (call["config"].epochs, call["config"].seed) == (3, 11)
        assert call["progress"] is False
    by_change = {tuple(sorted(dataclasses.asdict(c["config"]).items())): c for c in calls}
    assert len(by_change) == 3  # default, without L_orth, without erasure
    changed = [c["config"] for c in calls if c["config"] != TrainConfig(epochs=3, seed=11)]
    assert sorted((c.use_orthogonality, c.state_erasure) for c in changed) == [
        (False, True),
        (True, False),
    ]
    # full, no_orth and no_erasure share the architecture and start from the same parameters.
    same_arch = calls[3:]
    for other in same_arch[1:]:
        for name, value in same_arch[0]["initial"].items():
            assert torch.equal(value, other["initial"][name]), name


def test_a_row_whose_best_epoch_is_0_says_so_and_equals_raw(study):
    result, *_ = study
    rows = {r.key: r for r in result.rows}
    assert [r.key for r in result.rows] == [r.key for r in ROWS]
    for key in ("plain", "vrr", "gate", "full", "no_orth", "no_erasure"):
        assert rows[key].epoch_note == "0/3 = raw"
        for gap in (1, 5):
            assert rows[key].gaps[gap] == rows["raw"].gaps[gap]
        assert "state" in rows[key].similarity
    assert rows["raw"].epoch_note == "-" and "state" not in rows["raw"].similarity


def test_tables_have_every_row_and_gap(study):
    result, *_ = study
    table = format_table(result)
    md = format_markdown(result)
    for row in ROWS:
        assert table.count(row.label) == 2  # one block per gap
        assert md.count(f"| {row.label} |") >= 2
    assert "gap 1 frame " in table and "gap 5 frames" in table
    assert "0/3 = raw" in md and "orthogonality table" in md
    lines = csv_text(result).strip().splitlines()
    assert len(lines) == 1 + len(ROWS) * 2


def test_reports_and_plots_are_written(study):
    result, *_, workdir = study
    files = write_reports(workdir, result) + write_plots(workdir, result)
    names = sorted(p.name for p in files)
    assert names == [
        "study.csv",
        "study.json",
        "study.md",
        "study_lifetime_gap1.png",
        "study_switches.png",
    ]
    for path in files:
        assert path.stat().st_size > 0
    for png in (p for p in files if p.suffix == ".png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads((workdir / "study.json").read_text())
    assert [r["key"] for r in doc["rows"]] == [r.key for r in ROWS]
    assert doc["rows"][0]["gaps"]["1"]["pairs"] == result.rows[0].gaps[1].pairs


# ----------------------------------------------------------------------------- cross-category

SEQINFO = (
    "[Sequence]\nname={name}\nimDir=img1\nframeRate=30\nseqLength=20\n"
    "imWidth=640\nimHeight=480\nimExt=.jpg\n"
)


def write_mot16(root: Path) -> Path:
    """A 20-frame MOT16 gt: 3 pedestrians everywhere, 2 cars (consider 0) in the second half
    only, one car of which is half the time too occluded."""
    folder = root / "CROSS-01"
    (folder / "gt").mkdir(parents=True)
    (folder / "img1").mkdir()
    (folder / "seqinfo.ini").write_text(SEQINFO.format(name="CROSS-01"))
    lines = []
    for f in range(1, 21):
        for i in (1, 2, 3):
            lines.append(f"{f},{i},{50 * i},100,40,90,1,1,1.0")
        if f > 10:
            lines.append(f"{f},7,300,200,80,40,0,3,0.9")
            lines.append(f"{f},8,400,200,80,40,0,3,{0.1 if f > 11 else 0.9}")
    (folder / "gt" / "gt.txt").write_text("\n".join(lines) + "\n")
    return root


def test_class_counts_per_half_and_refusal_with_the_counts(tmp_path):
    counts = class_counts([write_mot16(tmp_path)])
    # Car 8 is visible in frame 11 only: one appearance, fewer than min_length = 2.
    assert counts == {1: {"train": 3, "validation": 3}, 3: {"train": 0, "validation": 1}}
    with pytest.raises(PolyceptaError) as info:
        check_support(counts, CrossCategoryConfig(1, 3, min_objects=2))
    message = str(info.value)
    assert "cannot support --cross-category 1 3" in message
    assert "class 3 (car) has 1 held-out objects" in message
    assert "1 (pedestrian)" in message and "3 (car)" in message
    enough = {1: {"train": 10, "validation": 10}, 3: {"train": 1, "validation": 10}}
    check_support(enough, CrossCategoryConfig(1, 3, min_objects=10))  # no error
    with pytest.raises(PolyceptaError, match="two different classes"):
        CrossCategoryConfig(3, 3)


def test_cross_category_trains_on_a_and_tests_on_both(tmp_path):
    a = CategoryData(1, fake_objects(6, 20, d=576, seed=3), fake_objects(6, 20, d=576, seed=4))
    b = CategoryData(3, fake_objects(6, 20, d=576, seed=5), fake_objects(6, 20, d=576, seed=6))
    trainers = Trainers(RecordingTrainer("polycepta"), RecordingTrainer("reid"))
    config = StudyConfig(gaps=(1,), windows=Windows(5, 10), train=TrainConfig(epochs=1))
    cross = CrossCategoryConfig(1, 3, min_objects=5)
    counts = {1: {"train": 6, "validation": 6}, 3: {"train": 6, "validation": 6}}
    result = run_cross_category(
        a, b, config, cross, counts, tmp_path, trainers=trainers, progress=False
    )
    calls = trainers.polycepta.calls
    assert [c["train"] is a.train for c in calls] == [True, True, False]  # full, no_erasure, ref
    assert calls[2]["train"] is b.train and calls[1]["config"].state_erasure is False
    # Selection on A never sees B's held-out objects.
    assert all(c["validation"] is a.validation for c in calls[:2])
    cells = [(e.row.key, e.trained_on, e.tested_on) for e in result.entries]
    assert cells == [
        ("raw", None, 1),
        ("full", 1, 1),
        ("no_erasure", 1, 1),
        ("full", 3, 1),
        ("raw", None, 3),
        ("full", 1, 3),
        ("no_erasure", 1, 3),
        ("full", 3, 3),
    ]
    assert transfer_gaps(result)[1]["margin_drop"] == pytest.approx(0.0)  # both are raw here
    md = cross_markdown(result)
    table = [line for line in md.splitlines() if line.startswith("|")]
    assert len(table) == 2 + len(cells)
    assert {line.count("|") for line in table} == {table[0].count("|")}  # no missing cell
    assert "| Polycepta w/o state erasure | 1 (pedestrian) | 0/1 = raw | 3 (car) |" in md


# ----------------------------------------------------------------------------- command


def test_study_command_end_to_end(synthetic_sequence, tmp_path, capsys):
    if not WEIGHTS.is_file():
        pytest.skip(f"no backbone weights at {WEIGHTS}")
    out = tmp_path / "study"
    args = [
        "study",
        str(synthetic_sequence),
        "--out",
        str(out),
        "--epochs",
        "1",
        "--rows",
        "raw,ema,full",
        "--gaps",
        "1",
        "5",
        "--crop",
        "64",
        "32",
        "--start-lifetime",
        "3",
        "--end-lifetime",
        "8",
        "--weights",
        str(WEIGHTS),
        "--cache-dir",
        str(tmp_path / "cache"),
        "--quiet",
    ]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "MobileNetV3 EMA (BoT-SORT)" in printed and "gap 5 frames" in printed
    for name in (
        "study.md",
        "study.json",
        "study.csv",
        "study_lifetime_gap1.png",
        "study_switches.png",
        "models/full.pt",
    ):
        assert (out / name).is_file(), name
    doc = json.loads((out / "study.json").read_text())
    assert [r["key"] for r in doc["rows"]] == ["raw", "ema", "full"]
    assert doc["config"]["train"]["epochs"] == 1


def test_study_command_refuses_an_unsupported_cross_category(synthetic_sequence, tmp_path, capsys):
    if not WEIGHTS.is_file():
        pytest.skip(f"no backbone weights at {WEIGHTS}")
    code = main(
        [
            "study",
            str(synthetic_sequence),
            "--out",
            str(tmp_path / "s"),
            "--cross-category",
            "1",
            "3",
            "--weights",
            str(WEIGHTS),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert "cannot support --cross-category 1 3" in err and "1 (pedestrian)" in err
    assert not (tmp_path / "s").exists()  # refused before any training


def test_rows_are_checked_against_and_stamped_with_the_embeddings_backbone(tmp_path):
    from polycepta.study.table import load_row_model, train_row

    full, reid = ROW_BY_KEY["full"], ROW_BY_KEY["reid"]
    other = tmp_path / "other.pt"
    save_checkpoint(other, Polycepta(), backbone_fingerprint="b" * 64)
    with pytest.raises(PolyceptaError, match="trained on backbone weights bbbbbbbbbbbb"):
        load_row_model(full, other, fingerprint="a" * 64)
    _, info = load_row_model(full, other, fingerprint="b" * 64)
    assert info.source.startswith("loaded")
    head = tmp_path / "head.pt"
    save_checkpoint(head, ReidHead(), kind="reid", backbone_fingerprint="b" * 64)
    with pytest.raises(PolyceptaError, match="ReID"):
        load_row_model(reid, head, fingerprint="a" * 64)

    class StampRecorder(RecordingTrainer):
        def __call__(self, model, train, validation, config, out, metadata=None, progress=True):
            self.metadata = metadata
            return super().__call__(model, train, validation, config, out, metadata, progress)

    recorder = StampRecorder("polycepta")
    config = StudyConfig(train=TrainConfig(epochs=1), backbone_fingerprint="a" * 64)
    objects = fake_objects(4, 12)
    train_row(full, objects, objects, config, tmp_path / "f.pt", Trainers(recorder, recorder))
    assert recorder.metadata["backbone_fingerprint"] == "a" * 64


def test_a_mismatched_loaded_row_is_refused_before_any_row_trains(tmp_path):
    other = tmp_path / "other.pt"
    save_checkpoint(other, Polycepta(), backbone_fingerprint="b" * 64)
    trainers = Trainers(RecordingTrainer("polycepta"), RecordingTrainer("reid"))
    config = StudyConfig(train=TrainConfig(epochs=1), rows=("all",), backbone_fingerprint="a" * 64)
    objects = fake_objects(4, 12)
    with pytest.raises(PolyceptaError, match="trained on backbone weights bbbbbbbbbbbb"):
        run_study(objects, objects, config, tmp_path / "models", preloaded={"full": other},
                  trainers=trainers, progress=False)  # fmt: skip
    assert trainers.polycepta.calls == [] and trainers.reid.calls == []
