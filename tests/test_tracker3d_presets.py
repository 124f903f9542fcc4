"""Issue #26: the per-detector presets of ``track3d``, the unknown-detector score rule and the
whole-sequence ghost-track removal."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from polycepta.cli import build_parser, main
from polycepta.commands.track3d import resolve_config
from polycepta.structures import InputError
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.ghosts import remove_ghosts, track_evidence
from polycepta.tracking3d.presets import (
    GENERIC,
    load_preset,
    preset_for_folder,
    preset_names,
    score_rule,
)
from polycepta.tracking3d.tracker3d import Frame3D, Output3D, Tracker3D
from test_tracker3d import car, write_kitti_root

DETECTORS = ("pointrcnn", "pvrcnn", "second_iou", "virconv")


def test_every_preset_file_builds_a_config():
    assert set(preset_names()) == {*DETECTORS, GENERIC, "none"}
    for name in preset_names():
        preset = load_preset(name)
        config = Tracker3DConfig(**preset.settings)
        for field, value in preset.settings.items():
            assert getattr(config, field) == value
        assert preset.describe().startswith(f"preset {name} (")


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"settings": {"dist_gap": 1}}', "'dist_gap' is not a Tracker3DConfig field"),
        ('{"settings": {"max_age": 2.5}}', "max_age: 2.5 is not a int"),
        ('{"settings": {"ego_motion": 1}}', "ego_motion: 1 is not a bool"),
        ('{"settings": {}, "extra": 1}', "a preset is a JSON object with keys"),
        ('{"settings": {"dist_gate": 1}', "not JSON"),
    ],
)
def test_bad_preset_files_name_the_file(tmp_path, text, message):
    (tmp_path / "mine.json").write_text(text)
    with pytest.raises(InputError, match=message) as info:
        load_preset("mine", tmp_path)
    assert str(info.value).startswith(str(tmp_path / "mine.json"))


def test_a_folder_name_hints_at_its_preset(tmp_path):
    assert preset_for_folder(tmp_path / "det" / "PointRCNN") == "pointrcnn"
    assert preset_for_folder(tmp_path / "pvcnn" / "training") == "pvrcnn"
    assert preset_for_folder(tmp_path / "det" / "second_iou") == "second_iou"
    assert preset_for_folder(tmp_path / "det" / "casa") is None


def test_score_rule_median_and_tenth_percentile():
    scores = np.arange(11.0)  # 0 .. 10: 40th percentile 4, 20th percentile 2
    assert score_rule(scores) == {"high_score": 4.0, "new_track_score": 4.0, "low_score": 2.0}
    same = score_rule(np.full(4, 0.7))  # no spread: every detection is high
    assert same["high_score"] < 0.7 and same["low_score"] < 0.7
    assert score_rule(np.array([np.nan])) == {}


def resolved(argv: list[str]):
    """resolve_config of a track3d command line, for a run whose scores are 0 .. 10."""
    args = build_parser().parse_args(["track3d", *argv])
    return resolve_config(args, np.arange(11.0))


def test_preset_printed_and_overridden_by_one_option(tmp_path):
    config, notes = resolved(["root", "--det3d", "det", "--preset", "pvrcnn", "--low-score", "-2"])
    preset = load_preset("pvrcnn").settings
    assert config.low_score == -2.0 and preset["low_score"] != -2.0
    assert config.high_score == preset["high_score"]  # the rest stays the preset's
    assert notes[0].startswith("preset pvrcnn (") and notes[-1] == "options given: low_score=-2.0"
    assert not any("hint" in n for n in notes)
    bare, notes = resolved(["root", "--det3d", "pointrcnn", "--preset", "none", "--max-age", "3"])
    assert bare == Tracker3DConfig(max_age=3) and len(notes) == 2  # no score rule, no hint


def test_without_preset_the_score_rule_and_a_hint(tmp_path):
    config, notes = resolved(["root", "--det3d", str(tmp_path / "virconv")])
    assert (config.high_score, config.new_track_score, config.low_score) == (4.0, 4.0, 2.0)
    assert (
        config.measurement_position_std == load_preset(GENERIC).settings["measurement_position_std"]
    )
    assert notes[-1] == f"hint: --preset virconv was chosen for detections like {tmp_path}/virconv"
    config, _ = resolved(["root", "--det3d", "x", "--high-score", "7"])
    assert (config.high_score, config.new_track_score) == (7.0, 4.0)  # the option wins


def test_track3d_prints_the_preset(tmp_path, capsys):
    root = write_kitti_root(tmp_path / "kitti")
    out = tmp_path / "out"
    assert main(["track3d", str(root), "--det3d", str(root / "det"), "--out", str(out)]) == 0
    assert "score cuts from this run's scores" in capsys.readouterr().out
    argv = ["track3d", str(root), "--det3d", str(root / "det"), "--out", str(out)]
    assert main([*argv, "--preset", "virconv", "--quiet"]) == 0
    assert capsys.readouterr().out.startswith("preset virconv (")
    with pytest.raises(SystemExit):
        main([*argv, "--preset", "casa"])


def outputs_of(rows: list[list[tuple[int, float, int]]]) -> list[Output3D]:
    """Frames of (track id, score, det_index) rows -> Output3D per frame."""
    out = []
    for frame in rows:
        k = len(frame)
        ids = np.array([r[0] for r in frame], np.int64)
        scores = np.array([r[1] for r in frame], float)
        det = np.array([r[2] for r in frame], np.int64)
        out.append(Output3D(ids, np.zeros((k, 7)), scores, det, np.full((k, 4), np.nan)))
    return out


def test_evidence_hand_computed_and_ghosts_removed():
    config = Tracker3DConfig(high_score=1.0, min_track_evidence=3.0, evidence_per_logit=0.5)
    outputs = outputs_of(
        [
            [(1, 3.0, 0), (2, 0.5, 1)],  # 1: 1 + 0.5 * 2 = 2; 2: below high, 1
            [(1, 1.0, -1)],  # kept by a 2D box: adds nothing
            [(1, 2.0, 0), (2, 9.0, 1), (3, 1.0, 0)],  # 1: +1.5; 2: +5; 3: +1
        ]
    )
    assert track_evidence(outputs, config) == {1: 3.5, 2: 6.0, 3: 1.0}
    kept = remove_ghosts(outputs, config)
    assert [o.track_id.tolist() for o in kept] == [[1, 2], [1], [1, 2]]
    assert kept[1].det_index.tolist() == [-1]
    off = Tracker3DConfig(min_track_evidence=0.0)
    assert remove_ghosts(outputs, off) is outputs


def test_missed_frames_inside_a_track_cost_evidence():
    # Track 1 matched in frames 0-4 (no gap); track 2 matched in 0 and 4 only (3 misses);
    # track 3 matched in 0 and 4, kept by a 2D box in frame 2 (2 misses); track 4 matched in
    # frame 1 only, then only kept by 2D boxes (no frame between 3D matches). Scores are
    # below high_score, so every 3D match adds 1.
    config = Tracker3DConfig(high_score=5.0, evidence_per_missed_frame=0.5)
    frames = [
        [(1, 0, 0), (2, 0, 1), (3, 0, 2)],
        [(1, 0, 0), (4, 0, 1)],
        [(1, 0, 0), (3, -1, -1), (4, -1, -1)],
        [(1, 0, 0), (4, -1, -1)],
        [(1, 0, 0), (2, 0, 1), (3, 0, 2)],
    ]
    outputs = outputs_of([[(i, 1.0, d) for i, d, _ in f] for f in frames])
    for out, frame in zip(outputs, frames, strict=True):
        kept_2d = np.array([k == -1 for _, _, k in frame])
        out.box2d[kept_2d] = [10.0, 10.0, 50.0, 40.0]
    assert track_evidence(outputs, config) == {1: 5.0, 2: 0.5, 3: 1.0, 4: 1.0}
    assert track_evidence(outputs, replace(config, evidence_per_missed_frame=0.0))[2] == 2.0
    kept = remove_ghosts(outputs, replace(config, min_track_evidence=1.0))
    assert [o.track_id.tolist() for o in kept] == [[1, 3], [1, 4], [1, 3, 4], [1, 4], [1, 3]]


def test_ghost_removal_keeps_a_real_car_from_its_first_frame():
    # A car seen for 6 frames and a one-frame false detection: with min_hits 1 both are
    # reported at once; the removal drops the false one after the sequence.
    config = Tracker3DConfig(min_hits=1, min_track_evidence=3.0, evidence_per_logit=0.0)
    tracker = Tracker3D(config)
    outputs = []
    for t in range(6):
        boxes = [car(0.5 * t, 20.0)] + ([car(-8.0, 30.0)] if t == 2 else [])
        outputs.append(tracker.update(Frame3D(np.array(boxes), np.full(len(boxes), 5.0))))
    assert sorted({int(i) for o in outputs for i in o.track_id}) == [1, 2]
    kept = remove_ghosts(outputs, config)
    assert [o.track_id.tolist() for o in kept] == [[1]] * 6
    with pytest.raises(Exception, match="min_track_evidence"):
        Tracker3DConfig(min_track_evidence=-1.0)


def test_preset_json_files_are_plain(tmp_path):
    for name in preset_names():
        data = json.loads(load_preset(name).path.read_text())
        assert data["chosen"] and data["detector"]


def test_confirmed_track_reported_with_the_confirming_2d_box():
    from polycepta.tracking3d.boxes import FrameView
    from polycepta.tracking3d.config3d import Fusion2DConfig
    from test_tracker3d import P2, SIZE

    view = FrameView(np.eye(4), P2, SIZE)
    box = np.array([car(0.0, 20.0), car(6.0, 30.0)])
    box2d, valid = view.to_image(box)
    camera = np.array([[box2d[0, 0] + 3, box2d[0, 1], box2d[0, 2] + 3, box2d[0, 3]], [np.nan] * 4])
    for on in (False, True):
        config = Tracker3DConfig(min_hits=1, fusion2d=Fusion2DConfig(output_confirming_box=on))
        frame = Frame3D(box, np.array([5.0, 5.0]), view, box2d, valid, np.array([True, False]))
        frame.confirm_box = camera
        out = Tracker3D(config).update(frame)
        assert out.det_index.tolist() == [0, 1]
        # only the confirmed detection's track carries the camera box
        np.testing.assert_array_equal(out.box2d[0], camera[0] if on else [np.nan] * 4)
        assert np.isnan(out.box2d[1]).all()


def test_with_det2d_settings_apply_only_when_2d_detections_are_fused(tmp_path, monkeypatch):
    import polycepta.tracking3d.presets as presets

    text = {
        "settings": {"high_score": 1.0, "max_age": 7},
        "fusion2d": {"output_confirming_box": True},
        "with_det2d": {"high_score": 2.5},
    }
    (tmp_path / "mine.json").write_text(json.dumps(text))
    mine = load_preset("mine", tmp_path)
    assert "high_score=2.5" in mine.describe(det2d=True) and "high_score=1" in mine.describe()
    monkeypatch.setattr(presets, "load_preset", lambda name: mine)
    fused, _ = resolved(["root", "--det3d", "d", "--preset", "pvrcnn", "--det2d", "d2"])
    alone, _ = resolved(["root", "--det3d", "d", "--preset", "pvrcnn"])
    assert (fused.high_score, fused.max_age, fused.fusion2d.output_confirming_box) == (2.5, 7, True)
    assert (alone.high_score, alone.max_age) == (1.0, 7)
    bad = {"settings": {}, "with_det2d": {"fusion2d": {}}}
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(InputError, match="'fusion2d' is not a Tracker3DConfig field"):
        load_preset("bad", tmp_path)


def test_generic_preset_drops_a_four_frame_sequence_as_ghosts(tmp_path, capsys):
    # the same two cars as test_track3d_command_writes_kitti_results: 4 matched frames each,
    # evidence about 4 < the generic preset's 11.25, so nothing is written
    root = write_kitti_root(tmp_path / "kitti")
    argv = ["track3d", str(root), "--det3d", str(root / "det"), "--out", str(tmp_path / "o")]
    assert main([*argv, "--quiet"]) == 0
    assert (tmp_path / "o" / "data" / "0000.txt").read_text() == ""
    assert "min_track_evidence=11.25" in capsys.readouterr().out


def test_tracks_the_camera_hardly_confirms_are_removed():
    from polycepta.tracking3d.boxes import FrameView
    from polycepta.tracking3d.config3d import Fusion2DConfig
    from polycepta.tracking3d.ghosts import confirmed_fraction
    from test_tracker3d import P2, SIZE

    # Three cars seen in 3D for 5 frames; the camera confirms car 1 in every frame, car 2 in
    # frame 0 only (1 of 5), car 3 never. The tracker passes the flags on per output row.
    view = FrameView(np.eye(4), P2, SIZE)
    box = np.array([car(-6.0, 20.0), car(0.0, 25.0), car(6.0, 30.0)])
    box2d, valid = view.to_image(box)
    share = Fusion2DConfig(min_confirmed_fraction=0.25)
    config = Tracker3DConfig(min_hits=1, fusion2d=share)
    tracker, outputs = Tracker3D(config), []
    for t in range(5):
        flags = np.array([True, t == 0, False])
        outputs.append(tracker.update(Frame3D(box, np.full(3, 5.0), view, box2d, valid, flags)))
    assert outputs[0].confirmed.tolist() == [True, True, False]
    assert outputs[1].confirmed.tolist() == [True, False, False]
    assert confirmed_fraction(outputs) == {1: 1.0, 2: 0.2, 3: 0.0}
    kept = remove_ghosts(outputs, config)
    assert [o.track_id.tolist() for o in kept] == [[1]] * 5
    assert kept[0].confirmed.tolist() == [True]
    low = replace(config, fusion2d=Fusion2DConfig(min_confirmed_fraction=0.2))
    assert [o.track_id.tolist() for o in remove_ghosts(outputs, low)] == [[1, 2]] * 5
    # without 2D detections nothing is known about the camera: the rule removes nothing
    blind = [Output3D(o.track_id, o.boxes, o.score, o.det_index, o.box2d) for o in outputs]
    assert [o.track_id.tolist() for o in remove_ghosts(blind, config)] == [[1, 2, 3]] * 5
    with pytest.raises(Exception, match="min_confirmed_fraction"):
        Fusion2DConfig(min_confirmed_fraction=1.5)


def test_tracks_longer_than_a_car_are_removed():
    # mean box lengths: track 1 4 m (a car), track 2 6 m (a truck), track 3 (4.8 + 5.4) / 2
    # = 5.1 m; evidence is not asked for (min_track_evidence 0)
    outputs = outputs_of([[(1, 5.0, 0), (2, 5.0, 1), (3, 5.0, 2)], [(1, 5.0, 0), (3, 5.0, 1)]])
    for out, lengths in zip(outputs, ([4.0, 6.0, 4.8], [4.0, 5.4]), strict=True):
        out.boxes[:, 3] = lengths
    kept = remove_ghosts(outputs, Tracker3DConfig(max_track_length=5.0))
    assert [o.track_id.tolist() for o in kept] == [[1], [1]]
    kept = remove_ghosts(outputs, Tracker3DConfig(max_track_length=5.2))
    assert [o.track_id.tolist() for o in kept] == [[1, 3], [1, 3]]
    assert remove_ghosts(outputs, Tracker3DConfig()) is outputs
    with pytest.raises(Exception, match="max_track_length"):
        Tracker3DConfig(max_track_length=0.0)
