"""polycepta bench: the throughput report on a tiny synthetic sequence (no weights, no timing
thresholds: only that every stage was measured, counted and written out)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from polycepta.appearance.checkpoint import save_checkpoint
from polycepta.appearance.model import Polycepta
from polycepta.cli import main
from polycepta.data.synthetic import SyntheticConfig, write_sequence
from polycepta.embedding.crops import CropConfig
from polycepta.io.mot import load_sequence
from polycepta.profiling import measure as tp
from polycepta.profiling import report as tr
from polycepta.profiling.states import RecordingBank, state_pairs
from polycepta.structures import PolyceptaError

FRAMES = 12
WARMUP = 2
SMALL_CROP = CropConfig(64, 32)  # same code path as 256x128, a fraction of the backbone work
# One thread: on a shared 2-core machine two busy threads per process slow torch down by an
# order of magnitude, and these tests check bookkeeping, not speed.
THREADS = 1

ALL_STAGES = {
    "decode",
    "features/torch-eager",
    "features/torch-channels-last",
    "features/onnxruntime",
    "states/bank",
    "states/step-eager",
    "states/step-torchscript",
    "association/tracker",
    "association/fusion-assignment",
    "association/motion-only",
    "full/onnxruntime",
    "full/torch-channels-last",
    "full/onnxruntime-read-ahead",
    "full/stages-summed",
}


@pytest.fixture(scope="module")
def sequence_dir(tmp_path_factory):
    config = SyntheticConfig(n_frames=FRAMES, width=320, height=240)
    return write_sequence(tmp_path_factory.mktemp("bench"), config)


@pytest.fixture(scope="module")
def sequence(sequence_dir):
    return load_sequence(sequence_dir, with_gt=False)


@pytest.fixture(scope="module")
def report(sequence, tmp_path_factory):
    config = tp.ThroughputConfig(
        warmup_frames=WARMUP,
        threads=THREADS,
        random_backbone=True,
        crop=SMALL_CROP,
        onnx_cache_dir=tmp_path_factory.mktemp("onnx"),
    )
    return tp.measure_throughput(sequence, config)


def test_every_stage_has_a_positive_finite_rate(report):
    assert {s.key for s in report.stages} == ALL_STAGES
    for stage in report.stages:
        assert stage.frames == FRAMES - WARMUP
        assert math.isfinite(stage.hz) and stage.hz > 0, stage.key
        assert stage.median_ms <= stage.p95_ms
        if stage.items is not None:
            assert math.isfinite(stage.items_per_s) and stage.items_per_s > 0, stage.key


def test_counts_match_the_detections(report, sequence):
    det = sequence.det
    timed = range(WARMUP + 1, FRAMES + 1)
    counts = [len(det.rows_at(f)) for f in timed]
    assert report.frames == len(counts)
    assert report.mean_detections == pytest.approx(np.mean(counts))
    # The tracker embeds high-score detections only, and not all of them (clear pairs skip).
    high = [int((det.score[det.rows_at(f)] > 0.5).sum()) for f in timed]
    assert 0 < report.mean_embedded <= np.mean(high)
    # Every state update is one matched or new track with an embedded detection.
    assert 0 < report.mean_state_updates <= report.mean_embedded
    features = report.stage("features/onnxruntime")
    assert 0 < features.items <= report.mean_embedded * report.frames


def test_the_feature_stage_times_the_crops_the_tracker_asked_for(sequence):
    """RecordingEmbedder logs exactly the boxes a full-system tracker embeds; the bench's
    feature stage and crop count come from that log."""
    from polycepta.appearance.states import AppearanceStateBank
    from polycepta.embedding.backbone import load_backbone
    from polycepta.embedding.embedder import TorchEmbedder
    from polycepta.profiling.pipeline import RecordingEmbedder, full_system
    from polycepta.tracking.cues import make_cue
    from polycepta.tracking.tracker import Tracker

    embedder = TorchEmbedder(load_backbone(None, random_init=True), SMALL_CROP)
    calls = []

    class Counting:
        dim, crop, fingerprint = embedder.dim, embedder.crop, embedder.fingerprint

        def __call__(self, image, boxes):
            calls.append(len(boxes))
            return embedder(image, boxes)

    recording = RecordingEmbedder(Counting())
    bank = AppearanceStateBank(Polycepta())
    tracker = Tracker(appearance=make_cue("polycepta", recording, bank=bank))
    frames = tp._prepare_frames(sequence, tp.ThroughputConfig(max_frames=6, decode_reduce=2))
    assert frames.reduce == 2 and frames.image(0).shape[:2] == (120, 160)
    seconds = full_system(frames, tracker, recording)
    assert len(seconds) == len(recording.boxes) == 6
    assert sum(len(b) for b in recording.boxes) == sum(calls) > 0
    for boxes, dets in zip(recording.boxes, frames.dets, strict=True):
        assert len(boxes) <= len(dets)
        # In decoded-image pixels: each one half of a detection's box.
        half = dets[:, :4] / 2
        assert all(np.isclose(half, b).all(axis=1).any() for b in boxes)


def test_recording_bank_changes_nothing_and_times_every_frame(sequence):
    """The association stage times the tracker with its bank wrapped in a RecordingBank: the
    wrapper must pass every operation through unchanged (same tracks as a plain bank) and
    hold one time per frame, positive where the bank was used."""
    from polycepta.appearance.states import AppearanceStateBank
    from polycepta.tracking.build import PrecomputedEmbedder
    from polycepta.tracking.config import TrackerConfig
    from polycepta.tracking.cues import make_cue
    from polycepta.tracking.tracker import Tracker

    det = sequence.det
    dets = [
        np.column_stack([det.box[r], det.score[r], det.cls[r]])
        for r in map(det.rows_at, range(1, FRAMES + 1))
    ]
    boxes = np.concatenate([d[:, :4] for d in dets])
    rng = np.random.default_rng(0)
    table = tp.EmbeddingTable(
        frame=np.repeat(np.arange(1, FRAMES + 1), [len(d) for d in dets]),
        track_id=np.full(len(boxes), -1),
        box=boxes,
        visibility=np.ones(len(boxes)),
        embedding=rng.standard_normal((len(boxes), 576)).astype(np.float32),
        valid=np.ones(len(boxes), dtype=bool),
    )
    model = Polycepta().eval()
    outputs = {}
    for name in ("plain", "recorded"):
        bank = AppearanceStateBank(model)
        if name == "recorded":
            bank = recording = RecordingBank(bank)
        embedder = PrecomputedEmbedder(table, SMALL_CROP, "test")
        # Every high detection embedded: the bank works on every frame.
        config = TrackerConfig(embed_when_clear=True)
        tracker = Tracker(config, make_cue("polycepta", embedder, bank=bank))
        outputs[name] = []
        for d in dets:
            if name == "recorded":
                recording.next_frame()
            outputs[name].append(tracker.update(d))
    for plain, recorded in zip(outputs["plain"], outputs["recorded"], strict=True):
        np.testing.assert_array_equal(plain, recorded)
    assert len(recording.seconds) == FRAMES == len(recording.frames)
    used = np.array([len(ops) > 0 for ops in recording.frames])
    assert used.sum() >= FRAMES - 1 and (np.array(recording.seconds)[used] > 0).all()


def test_stages_summed_is_the_sum_of_its_parts(report):
    summed = report.stage("full/stages-summed").seconds
    parts = ("decode", "features/onnxruntime", "association/tracker")
    expected = sum(report.stage(k).seconds for k in parts)
    assert summed == pytest.approx(expected, rel=1e-9)


def test_markdown_and_json_carry_the_paper_column(report, tmp_path):
    text = tr.format_markdown(report)
    header = next(line for line in text.splitlines() if line.startswith("| component"))
    assert "paper" in header
    for value in ("124.78", "377.16", "2,713.25", "90.57"):
        assert value in text
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    assert len(rows) == 1 + len(ALL_STAGES)
    assert report.model in text and report.weights in text

    data = json.loads(tr.write_json(report, tmp_path / "r.json").read_text())
    assert data["paper_hz"]["full"] == 90.57
    by_key = {s["key"]: s for s in data["stages"]}
    full = by_key["full/onnxruntime"]
    assert full["ratio_to_paper"] == pytest.approx(full["hz"] / 90.57)
    assert "ratio_to_paper" not in by_key["decode"]
    assert data["machine"]["torch"]
    assert tr.write_markdown(report, tmp_path / "r.md").read_text() == text


def test_plain_table_lists_every_stage(report):
    text = tr.format_table(report)
    for stage in report.stages:
        assert stage.label in text


def test_torch_backend_leaves_out_onnxruntime(sequence):
    config = tp.ThroughputConfig(
        max_frames=4,
        warmup_frames=1,
        threads=THREADS,
        backend="torch",
        random_backbone=True,
        crop=SMALL_CROP,
    )
    report = tp.measure_throughput(sequence, config)
    keys = {s.key for s in report.stages}
    assert not any("onnx" in k for k in keys)
    assert "full/torch-channels-last" in keys
    assert report.frames == 3


def test_too_few_frames_for_the_warmup(sequence):
    config = tp.ThroughputConfig(max_frames=3, warmup_frames=3, random_backbone=True)
    with pytest.raises(PolyceptaError, match="warm-up"):
        tp.measure_throughput(sequence, config)


def test_cli_reports_missing_weights(sequence_dir, tmp_path, capsys):
    code = main(["bench", str(sequence_dir), "--weights", str(tmp_path / "none.pt")])
    assert code == 2
    assert "none.pt" in capsys.readouterr().err


def test_model_description(tmp_path, monkeypatch):
    path = save_checkpoint(tmp_path / "m.pt", Polycepta())
    _, described, _ = tp.resolve_model(path)
    assert str(path) in described
    monkeypatch.setattr(tp, "DEFAULT_MODEL", tmp_path / "not_shipped.pt")
    model, described, meta = tp.resolve_model(None)
    assert "untrained" in described and meta == {}
    assert isinstance(model, Polycepta) and not model.training


def test_step_pairs_carry_the_real_states():
    """The bare-step timing runs on the very (x, h) the bank steps: stepping them by hand
    gives the bank's new states."""
    import torch

    from polycepta.appearance.states import AppearanceStateBank

    rng = np.random.default_rng(0)
    torch.manual_seed(0)  # the cell's initial weights: not whatever earlier tests left
    model = Polycepta().eval()
    recording = RecordingBank(AppearanceStateBank(model))
    ids = np.array([3, 5, 8])
    for frame in range(3):
        recording.next_frame()
        if frame == 0:
            recording.add(ids)
        recording.predict(ids)
        recording.update(ids, rng.standard_normal((3, 576)).astype(np.float32))
    replay = AppearanceStateBank(model)
    for ops in recording.frames:
        pairs = state_pairs(replay, ops)
        for name, args in ops:
            getattr(replay, name)(*args)
        ((x, h),) = pairs
        with torch.inference_mode():
            _, h_new = model.step(x, h)
        # The bank runs the fused onnxruntime step: the same numbers up to float rounding,
        # which three steps grow to about 1e-5 for some initial weights (a wrong pair of
        # states would differ by the states' own size).
        np.testing.assert_allclose(h_new.numpy(), replay.states(ids), rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(replay.states(ids), recording.bank.states(ids))


def test_cli_writes_json_and_markdown(sequence_dir, tmp_path, capsys):
    out_json, out_md = tmp_path / "bench.json", tmp_path / "bench.md"
    code = main(
        [
            "bench",
            str(sequence_dir),
            "--random-backbone",
            "--backend",
            "torch",
            "--frames",
            "4",
            "--warmup",
            "1",
            "--threads",
            str(THREADS),
            "--json",
            str(out_json),
            "--markdown",
            str(out_md),
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "Full system" in printed and "paper" in printed
    data = json.loads(out_json.read_text())
    assert data["frames"] == 3 and data["threads"] == THREADS
    assert "124.78" in out_md.read_text()


def test_cli_measures_only_the_polycepta_cue(sequence_dir, capsys):
    """bench has no cue to choose, nor the reid cue's options (they would be ignored)."""
    with pytest.raises(SystemExit) as exited:
        main(["bench", str(sequence_dir), "--cue", "none", "--random-backbone"])
    assert exited.value.code == 2
    assert "unrecognized arguments: --cue none" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    listed = capsys.readouterr().out
    assert "--polycepta-read" in listed
    assert not any(option in listed for option in ("--cue {", "--reid-mode", "--reid-onnx"))


@pytest.mark.parametrize("read", ["memory", "readout"])
def test_cli_hands_the_polycepta_read_to_the_measured_trackers(sequence_dir, monkeypatch, read):
    seen = {}

    def fake_measure(sequence, config):
        seen["read"] = config.polycepta_read
        never_called = object()  # the tracker is only built, never run
        tracker = tp._tracker(config, Polycepta(), embedder=never_called, frame_rate=30.0)
        seen["bank"] = tracker.appearance.bank.read
        raise PolyceptaError("stop after the configuration")

    monkeypatch.setattr(tp, "measure_throughput", fake_measure)
    argv = ["bench", str(sequence_dir), "--random-backbone", "--polycepta-read", read]
    assert main(argv) == 2
    assert seen == {"read": read, "bank": read}


def test_the_bench_crops_as_track_does_unless_told():
    """The shipped backbone was trained on 128 x 64 crops: bench times those, as track runs."""
    from polycepta.tracking.build import AppearanceOptions, build_embedder

    assert tp.ThroughputConfig().crop is None
    _, resolved = tp.backbone_and_crop(tp.ThroughputConfig())
    track_embedder = build_embedder(AppearanceOptions(backend="torch", threads=1))
    assert resolved.crop == track_embedder.crop == CropConfig(128, 64)
    _, given = tp.backbone_and_crop(tp.ThroughputConfig(crop=SMALL_CROP, random_backbone=True))
    assert given.crop == SMALL_CROP
