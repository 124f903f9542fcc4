"""Load once, build many: one TrackerFactory per command reads the checkpoint once and makes a
fresh tracker per sequence; one parser of cue spellings for commands, grids and the library."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

import polycepta.tracking.build as build
from polycepta.cli import main
from polycepta.structures import PolyceptaError
from polycepta.tracking.build import AppearanceOptions, TrackerFactory, build_tracker
from polycepta.tracking.config import CUE_SPELLINGS, TrackerConfig, parse_cue
from polycepta.tracking.cues import NoAppearance, PolyceptaCue, ReidCue, make_cue


def test_every_spelling_parses_and_others_fail_alike():
    assert parse_cue("reid-last") == ("reid", "last")
    assert parse_cue("reid-ema") == ("reid", "ema")
    assert [parse_cue(s)[0] for s in ("none", "reid", "polycepta")] == ["none", "reid", "polycepta"]
    assert parse_cue("reid-adaptive") == ("reid", "adaptive")
    assert parse_cue("reid-gallery") == ("reid", "gallery")
    assert len(CUE_SPELLINGS) == 7
    messages = []
    for call in (parse_cue, make_cue, lambda s: AppearanceOptions(cue=s)):
        with pytest.raises(PolyceptaError) as caught:
            call("reid-mean")
        messages.append(str(caught.value))
    assert len(set(messages)) == 1 and "reid-mean" in messages[0]


def test_options_take_the_mode_from_the_cue_spelling():
    options = AppearanceOptions(cue="reid-last")
    assert (options.cue, options.reid_mode) == ("reid", "last")
    assert make_cue("reid-last", embedder=object()).config.mode == "last"


def test_cli_rejects_an_unknown_cue_with_the_library_message(synthetic_sequence, capsys):
    with pytest.raises(SystemExit) as caught:  # argparse's exit, with the library's message
        main(["track", str(synthetic_sequence), "--cue", "reid-mean"])
    assert caught.value.code == 2
    err = capsys.readouterr().err
    assert "unknown appearance cue 'reid-mean'" in err and "reid-last" in err


def _dataset(root, sequence, n=2):
    for i in range(n):
        shutil.copytree(sequence, root / f"SYN-{i}")
    return root


def test_track_reads_the_checkpoint_once_for_a_dataset(
    synthetic_sequence, tmp_path, random_backbone, monkeypatch, capsys
):
    calls = []
    real = build.load_polycepta_with_backbone

    def counting(path=None):
        calls.append(path)
        return real(path)

    monkeypatch.setattr(build, "load_polycepta_with_backbone", counting)
    data = _dataset(tmp_path / "data", synthetic_sequence, n=3)
    code = main(
        ["track", str(data), "--cue", "polycepta", "--out", str(tmp_path / "out"), "--quiet"]
    )
    assert code == 0
    assert len(calls) == 1
    out = capsys.readouterr().out
    # The weight in use at the sequence's frame rate is printed beside the configured ones.
    assert out.count("fusion: alpha") == 3 and "alpha_high 0.7" in out
    tables = [(tmp_path / "out" / f"SYN-{i}.txt").read_text() for i in range(3)]
    assert tables[0] and tables[0] == tables[1] == tables[2]  # fresh state per sequence


def test_factory_trackers_start_fresh(synthetic_sequence):
    from polycepta.io.mot import load_sequence
    from polycepta.tracking.sequence import track_sequence

    seq = load_sequence(synthetic_sequence, with_gt=False)
    factory = TrackerFactory(TrackerConfig(), AppearanceOptions(cue="none"))
    assert isinstance(factory.cue, NoAppearance) and factory.embedder is None
    first = track_sequence(seq, factory.tracker(seq.info.frame_rate), progress=False)
    second = track_sequence(seq, factory.tracker(seq.info.frame_rate), progress=False)
    np.testing.assert_array_equal(first.box, second.box)
    np.testing.assert_array_equal(first.track_id, second.track_id)


@pytest.mark.parametrize(("cue", "kind"), [("reid-last", ReidCue), ("polycepta", PolyceptaCue)])
def test_factory_wires_the_cue(cue, kind):
    options = AppearanceOptions(cue=cue, random_backbone=True, backend="torch", threads=1)
    factory = TrackerFactory(TrackerConfig(), options)
    tracker = factory.tracker(14.0)
    assert isinstance(tracker.appearance, kind) and tracker.appearance is factory.cue
    assert tracker.frame_rate == 14.0
    assert 0.3 < tracker.fusion.alpha < 0.7  # between alpha (10 fps) and alpha_high (25 fps)
    assert isinstance(build_tracker(TrackerConfig(), options, 14.0).appearance, kind)


@pytest.mark.parametrize("read", ["memory", "readout"])
def test_factory_hands_the_polycepta_read_to_the_bank(read):
    options = AppearanceOptions(
        cue="polycepta", random_backbone=True, backend="torch", threads=1, polycepta_read=read
    )
    assert TrackerFactory(TrackerConfig(), options).cue.bank.read == read
    with pytest.raises(PolyceptaError, match="polycepta_read"):
        AppearanceOptions(cue="polycepta", polycepta_read="last")


def test_the_reid_momentum_reaches_the_cue_from_options_and_the_command_line():
    from polycepta.cli import build_parser
    from polycepta.commands.track import appearance_options_from

    options = AppearanceOptions(
        random_backbone=True, backend="torch", threads=1, reid_momentum=0.95
    )
    assert TrackerFactory(TrackerConfig(), options).cue.config.momentum == 0.95
    assert AppearanceOptions().reid_momentum == 0.9  # BoT-SORT's, ReidConfig's default
    with pytest.raises(PolyceptaError, match="momentum"):
        AppearanceOptions(reid_momentum=1.0)
    args = build_parser().parse_args(["track", "SEQ", "--reid-momentum", "0.8"])
    assert appearance_options_from(args).reid_momentum == 0.8


def test_a_reid_head_trained_on_other_backbone_weights_is_refused(tmp_path):
    from polycepta.appearance.checkpoint import save_checkpoint
    from polycepta.appearance.reid import ReidHead

    head = save_checkpoint(tmp_path / "head.pt", ReidHead(), kind="reid",
                           backbone_fingerprint="b" * 64)  # fmt: skip
    options = AppearanceOptions(reid_model=head, backend="torch", threads=1)
    with pytest.raises(PolyceptaError, match=r"the ReID head .*head\.pt was trained on backbone"):
        TrackerFactory(TrackerConfig(), options)
