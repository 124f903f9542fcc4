"""`polycepta track` end to end: result files TrackEval accepts, and appearance cues that cut
identity switches where objects of clearly different appearance cross."""

from __future__ import annotations

import dataclasses

import pytest

from polycepta.appearance.checkpoint import save_checkpoint
from polycepta.appearance.model import Polycepta
from polycepta.cli import main
from polycepta.data.synthetic import crossing_scenario, write_sequence
from polycepta.embedding.backbone import backbone_fingerprint, load_backbone
from polycepta.eval.metrics import evaluate
from polycepta.io.mot import read_results

# Crossings with clean detections (no false positives, little jitter) that are mostly missed at
# the meeting point: motion alone must guess who is who, appearance can tell.
SEEDS = (0, 2)


def _crossing(root, seed):
    config = dataclasses.replace(
        crossing_scenario(seed),
        name=f"X{seed}",
        n_frames=150,
        fp_rate=0.0,
        det_noise_std=0.02,
        miss_rate=0.02,
    )
    return write_sequence(root, config, overwrite=True)


def test_track_motion_only_writes_results_trackeval_accepts(synthetic_sequence, tmp_path):
    out = tmp_path / "res"
    assert (
        main(["track", str(synthetic_sequence), "--cue", "none", "--out", str(out), "--quiet"]) == 0
    )
    table = read_results(out / f"{synthetic_sequence.name}.txt")
    assert len(table) > 0
    result = evaluate([synthetic_sequence], {"none": out})
    assert result.combined("none")["MOTA"] > 30


def test_appearance_cues_cut_identity_switches_at_crossings(tmp_path, shared_weights):
    model_path = tmp_path / "model.pt"
    fingerprint = backbone_fingerprint(load_backbone(shared_weights))
    save_checkpoint(model_path, Polycepta(), backbone_fingerprint=fingerprint)
    sequences = [_crossing(tmp_path / "data", seed) for seed in SEEDS]
    switches = {}
    for cue in ("none", "reid", "polycepta"):
        out = tmp_path / cue
        for seq in sequences:
            argv = [
                "track",
                str(seq),
                "--cue",
                "reid-last" if cue == "reid" else cue,
                "--out",
                str(out),
                "--weights",
                str(shared_weights),
                "--model",
                str(model_path),
                "--quiet",
            ]
            assert main(argv) == 0
        switches[cue] = evaluate(sequences, {cue: out}).combined(cue)["IDSW"]
    assert switches["reid"] < switches["none"], switches
    assert switches["polycepta"] < switches["none"], switches


def test_track_real_sequence_gives_valid_results(shared_data, tmp_path):
    seq = shared_data / "MOT15" / "train-first500" / "PETS09-S2L1"
    out = tmp_path / "res"
    assert main(["track", str(seq), "--cue", "none", "--out", str(out), "--quiet"]) == 0
    result = evaluate([seq], {"ours": out})
    combined = result.combined("ours")
    assert combined["HOTA"] > 30 and combined["IDSW"] < 100


def test_track_errors_are_one_line(tmp_path, capsys):
    assert main(["track", str(tmp_path / "missing"), "--cue", "none"]) == 2
    err = capsys.readouterr().err
    assert "missing" in err and "Traceback" not in err
    config = tmp_path / "bad.json"
    config.write_text('{"no_such_field": 1}')
    assert main(["track", str(tmp_path), "--cue", "none", "--tracker-config", str(config)]) == 2
    assert "no_such_field" in capsys.readouterr().err


@pytest.mark.parametrize("cue", ["reid", "polycepta"])
def test_appearance_cues_need_no_weights_file(tmp_path, cue, monkeypatch, synthetic_sequence):
    """A fresh machine (empty cache, no variable): the shipped backbone does the embedding."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("POLYCEPTA_BACKBONE_WEIGHTS", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    out = tmp_path / "r"
    argv = ["track", str(synthetic_sequence), "--cue", cue, "--out", str(out), "--quiet"]
    assert main(argv) == 0
    assert (out / f"{synthetic_sequence.name}.txt").stat().st_size > 0


def test_diagnostics_of_a_dataset_are_one_csv_per_sequence(tmp_path, capsys):
    import numpy as np

    from polycepta.data.synthetic import SyntheticConfig

    root = tmp_path / "data"
    for name in ("A", "B"):
        write_sequence(root, SyntheticConfig(name=name, n_frames=8, width=320, height=240))
    out, diag = tmp_path / "res", tmp_path / "diag"
    assert main(["track", str(root), "--cue", "none", "--out", str(out),
                 "--diagnostics", str(diag), "--quiet"]) == 0  # fmt: skip
    for name in ("A", "B"):
        rows = np.genfromtxt(diag / f"{name}.csv", delimiter=",", names=True)
        results = read_results(out / f"{name}.txt")
        assert len(rows) > 0 and rows["frame"].max() <= 8
        # every match of frames after the first is a result row of that sequence's tracks
        assert set(rows["track_id"].astype(int)) <= set(results.track_id.tolist())
    capsys.readouterr()
    one_file = ["track", str(root), "--cue", "none", "--out", str(tmp_path / "r2"),
                "--diagnostics", str(tmp_path / "d.csv"), "--quiet"]  # fmt: skip
    assert main(one_file) == 2
    assert "give a folder" in capsys.readouterr().err
