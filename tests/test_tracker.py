"""The tracker's life cycle, association stages and cues on small hand-made scenarios."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from polycepta.structures import BoxTable, InputError, PolyceptaError, Sequence, SequenceInfo
from polycepta.tracking.config import FusionConfig, ReidConfig, TrackerConfig
from polycepta.tracking.cues import NoAppearance, PolyceptaCue, ReidCue, make_cue
from polycepta.tracking.sequence import (
    DIAGNOSTIC_COLUMNS,
    MatchDiagnostics,
    track_sequence,
    write_diagnostics_csv,
)
from polycepta.tracking.tracker import COL_TRACK_ID, LOST, Tracker

DIM = 576


def box(cx: float, cy: float = 100.0, w: float = 20.0, h: float = 40.0) -> list[float]:
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def dets(*boxes, score: float = 0.9, cls=None) -> np.ndarray:
    if not boxes:
        return np.zeros((0, 5 if cls is None else 6))
    rows = [
        [*b, score] + ([] if cls is None else [c])
        for b, c in zip(boxes, cls if cls is not None else [None] * len(boxes), strict=True)
    ]
    return np.array(rows, dtype=float)


def ids_of(out: np.ndarray) -> list[int]:
    return out[:, COL_TRACK_ID].astype(int).tolist()


def unit(index: int) -> np.ndarray:
    e = np.zeros(DIM, np.float32)
    e[index] = 1.0
    return e


class LookupEmbedder:
    """Embeds a box by looking it up in a table {rounded box: embedding}; ignores the image."""

    def __init__(self, table: dict[tuple, np.ndarray]):
        self.table = table
        self.calls = 0

    def __call__(self, image, boxes):
        self.calls += 1
        emb = np.stack([self.table[tuple(np.round(b, 3))] for b in boxes])
        return emb.astype(np.float32), np.ones(len(boxes), dtype=bool)


class FakeBank:
    """AppearanceStateBank stand-in: the prediction is an EMA of the updates."""

    def __init__(self, momentum: float = 0.5):
        self.momentum = momentum
        self.reset()

    def reset(self):
        self.pred: dict[int, np.ndarray | None] = {}
        self.updates: dict[int, int] = {}

    def add(self, track_ids):
        for i in track_ids:
            assert int(i) not in self.pred, "add of a known id"
            self.pred[int(i)] = None
            self.updates[int(i)] = 0

    def update(self, track_ids, embeddings):
        assert embeddings.shape == (len(track_ids), DIM)
        for i, e in zip(track_ids, embeddings, strict=True):
            old = self.pred[int(i)]
            self.pred[int(i)] = e if old is None else self.momentum * old + (1 - self.momentum) * e
            self.updates[int(i)] += 1

    def predict(self, track_ids, gaps=None):
        x = np.zeros((len(track_ids), DIM), np.float32)
        has = np.zeros(len(track_ids), bool)
        for j, i in enumerate(track_ids):
            if self.pred[int(i)] is not None:
                x[j], has[j] = self.pred[int(i)], True
        return x, has

    def remove(self, track_ids):
        for i in track_ids:  # ids it does not hold are ignored, as the real bank does
            self.pred.pop(int(i), None)

    def last_update_gate(self, track_ids):
        return np.full(len(track_ids), 0.25)

    def last_memory_gate(self, track_ids):
        return np.full(len(track_ids), np.nan)  # no memory, as the paper's cell

    def last_agreement(self, track_ids):
        return np.full(len(track_ids), np.nan)

    def __contains__(self, track_id):
        return int(track_id) in self.pred

    def holds(self, track_ids):
        return np.array([int(i) in self.pred for i in track_ids], dtype=bool)

    def __len__(self):
        return len(self.pred)


# ---- life cycle -------------------------------------------------------------------------------


def test_two_objects_moving_apart_keep_two_ids():
    tracker = Tracker(TrackerConfig())
    for t in range(30):
        out = tracker.update(dets(box(100 - 5 * t), box(130 + 5 * t)))
        assert ids_of(out) == [1, 2]
        # id 1 is the left object in every frame
        assert out[0, 0] < out[1, 0]


def _disappearing(gap: int, speed: float = 8.0, before: int = 20):
    """One object at constant speed, absent for `gap` frames, then back where it would be."""
    tracker = Tracker(TrackerConfig(max_age=10))
    outs = []
    for t in range(before + gap + 3):
        present = t < before or t >= before + gap
        outs.append(tracker.update(dets(box(100 + speed * t)) if present else dets()))
    return outs, before, gap


@pytest.mark.parametrize("gap", [1, 5, 10])
def test_object_back_within_max_age_keeps_its_id(gap):
    outs, before, _ = _disappearing(gap)
    assert all(ids_of(o) == [] for o in outs[before : before + gap])
    # Moved 8 px per frame, up to 88 px (4 box widths) while unseen: only the Kalman
    # prediction of the lost track can match it again.
    assert all(ids_of(o) == [1] for o in outs[before + gap :])


def test_object_back_after_max_age_gets_a_new_id():
    outs, before, gap = _disappearing(11)
    assert ids_of(outs[before + gap]) == []  # a new, tentative track
    assert ids_of(outs[before + gap + 1]) == [2]


def test_ids_are_never_reused():
    tracker = Tracker(TrackerConfig(max_age=2))
    seen = []
    for round_ in range(4):
        for _ in range(3):
            seen += ids_of(tracker.update(dets(box(100 + 200 * round_))))
        for _ in range(4):
            tracker.update(dets())  # the track is lost and then removed
        assert len(tracker) == 0
    assert sorted(set(seen)) == [1, 2, 3, 4]


def test_lost_tracks_are_kept_then_removed():
    tracker = Tracker(TrackerConfig(max_age=3))
    tracker.update(dets(box(100)))
    for expected in (1, 1, 1, 0):
        tracker.update(dets())
        assert len(tracker) == expected
        if expected:
            assert tracker.track_states.tolist() == [LOST]


def test_buffer_seconds_scale_with_frame_rate():
    assert Tracker(TrackerConfig(), frame_rate=7).max_age == 7
    assert Tracker(TrackerConfig(), frame_rate=30).max_age == 30
    assert Tracker(TrackerConfig(buffer_seconds=2.0), frame_rate=14.5).max_age == 29
    assert TrackerConfig(buffer_seconds=0.1).max_age_frames(30) == 3
    assert TrackerConfig(max_age=5).max_age_frames(30) == 5
    # With an appearance cue a lost track is kept for the appearance buffer (3 s default).
    assert TrackerConfig().max_age_frames(25, appearance=True) == 75
    assert TrackerConfig(appearance_buffer_seconds=None).max_age_frames(25, appearance=True) == 25
    assert TrackerConfig(max_age=5).max_age_frames(25, appearance=True) == 5


def test_a_tracker_that_recognises_people_keeps_lost_tracks_longer():
    """Motion only forgets a lost track after buffer_seconds (1 s); with a ReID cue the track
    waits appearance_buffer_seconds (3 s) for re-identification to find it."""

    def embedder(image, boxes):  # every crop looks the same: appearance never decides
        return np.ones((len(boxes), 576), np.float32), np.ones(len(boxes), bool)

    for cue, kept in ((None, 10), (make_cue("reid", embedder), 30)):
        tracker = Tracker(TrackerConfig(), appearance=cue, frame_rate=10.0)
        image = np.zeros((240, 320, 3), np.uint8)
        tracker.update(dets(box(100)), image)
        for _ in range(kept):
            tracker.update(dets(), image)
        assert len(tracker) == 1  # still lost, after `kept` frames unseen
        tracker.update(dets(), image)
        assert len(tracker) == 0


def test_tentative_tracks_need_min_hits_and_die_on_a_miss():
    tracker = Tracker(TrackerConfig(min_hits=3))
    assert ids_of(tracker.update(dets(box(50)))) == [1]  # first frame: confirmed at once
    outs = [tracker.update(dets(box(50), box(300))) for _ in range(3)]
    assert [ids_of(o) for o in outs] == [[1], [1], [1, 2]]
    # A tentative track missed once is gone; its detection later starts a new one.
    tracker.update(dets(box(50), box(500)))
    tracker.update(dets(box(50)))
    assert 3 not in tracker.track_ids.tolist()


def test_low_score_detections_extend_tracks_but_never_start_them():
    tracker = Tracker(TrackerConfig())
    for t in range(5):
        assert ids_of(tracker.update(dets(box(100 + 2 * t)))) == [1]
    for t in range(5, 10):
        both = np.concatenate([dets(box(100 + 2 * t), score=0.3), dets(box(400), score=0.3)])
        assert ids_of(tracker.update(both)) == [1]
    assert len(tracker) == 1


def test_empty_frames_anywhere():
    tracker = Tracker(TrackerConfig())
    for empty in (dets(), np.zeros((0, 6)), [], np.zeros(0)):
        out = tracker.update(empty)
        assert out.shape[0] == 0 and out.shape[1] in (7, 8)
    # Not the tracker's first frame any more, so the new track is tentative for one frame.
    assert ids_of(tracker.update(dets(box(100)))) == []
    assert ids_of(tracker.update(dets(box(100)))) == [1]
    assert tracker.update(dets()).shape == (0, 7)
    assert ids_of(tracker.update(dets(box(100)))) == [1]


def test_bad_detection_shape_is_refused():
    with pytest.raises(ValueError, match="shape"):
        Tracker().update(np.zeros((3, 4)))


def test_degenerate_boxes_are_ignored():
    tracker = Tracker(TrackerConfig())
    out = tracker.update(np.array([[10, 10, 10, 50, 0.9], *dets(box(100))]))
    assert ids_of(out) == [1] and out[0, -1] == 1


def _random_frames(seed: int, n_frames: int = 25):
    rng = np.random.default_rng(seed)
    start = rng.uniform(0, 500, (6, 2))
    velocity = rng.normal(0, 3, (6, 2))
    frames = []
    for t in range(n_frames):
        centres = start + t * velocity + rng.normal(0, 1, (6, 2))
        keep = rng.random(6) > 0.2
        boxes = [box(x, y) for x, y in centres[keep]]
        scores = rng.uniform(0.2, 1.0, len(boxes))
        frames.append(np.column_stack([np.array(boxes).reshape(-1, 4), scores]))
    return frames


def test_fusion_alpha_follows_the_frame_rate_of_each_reset():
    fusion = FusionConfig(alpha=0.5, alpha_high=0.9, frame_rates=(7, 28))
    tracker = Tracker(TrackerConfig(fusion=fusion), frame_rate=28)
    assert tracker.fusion.alpha == pytest.approx(0.9)
    tracker.reset(frame_rate=14)
    assert tracker.fusion.alpha == pytest.approx(0.7)


def test_reset_equals_a_fresh_tracker():
    first, second = _random_frames(1), _random_frames(2)
    used = Tracker(TrackerConfig())
    for f in first:
        used.update(f)
    used.reset()
    fresh = Tracker(TrackerConfig())
    for f in second:
        np.testing.assert_array_equal(used.update(f), fresh.update(f))


def test_per_class_tracks_only_take_their_class():
    scenario = [dets(box(100), cls=[1])] * 5 + [dets(box(100), cls=[2])] * 2
    for per_class, expected_last in ((True, []), (False, [1])):
        tracker = Tracker(TrackerConfig(per_class=per_class))
        outs = [tracker.update(f) for f in scenario]
        assert ids_of(outs[4]) == [1]
        # With classes kept apart, the class-2 box starts a tentative track instead.
        assert ids_of(outs[5]) == expected_last
        assert outs[4].shape[1] == 8 and outs[4][0, 6] == 1


def test_output_box_kalman_or_detection_and_det_index():
    frames = [dets(box(300), box(100 + 3 * t + (t % 2))) for t in range(6)]
    for output_box in ("kalman", "detection"):
        tracker = Tracker(TrackerConfig(output_box=output_box))
        for f in frames:
            out = tracker.update(f)
        det_index = out[:, -1].astype(int)
        assert sorted(det_index.tolist()) == [0, 1]
        matched = frames[-1][det_index, :4]
        if output_box == "detection":
            np.testing.assert_array_equal(out[:, :4], matched)
        else:
            assert not np.array_equal(out[:, :4], matched)
            np.testing.assert_allclose(out[:, :4], matched, atol=3.0)
        np.testing.assert_array_equal(out[:, 5], frames[-1][det_index, 4])


def test_a_track_on_top_of_a_lost_one_is_kept():
    # Without a valid motion estimate and without appearance a lost track cannot be matched,
    # so the box starts a new track on top of it. ByteTrack would drop the younger of the two
    # as a duplicate; that removal is left out (it cost HOTA, docs/experiments.md).
    scenario = [dets(box(100))] * 5 + [dets()] + [dets(box(100))] * 3
    tracker = Tracker(TrackerConfig(motion_valid_frames=0))
    outs = [tracker.update(f) for f in scenario]
    assert ids_of(outs[-1]) == [2]
    assert sorted(tracker.track_ids.tolist()) == [1, 2]  # the lost track waits beside it


def test_thousands_of_detections_in_a_frame():
    rng = np.random.default_rng(0)
    n = 2000
    centres = rng.uniform(0, 4000, (n, 2))
    tracker = Tracker(TrackerConfig())
    start = time.perf_counter()
    for t in range(3):
        boxes = np.array([box(x + t, y) for x, y in centres])
        out = tracker.update(np.column_stack([boxes, rng.uniform(0.5, 1.0, n)]))
    assert time.perf_counter() - start < 15.0
    assert len(out) > 0.9 * n  # nearly all of them stay with their track


# ---- appearance cues ---------------------------------------------------------------------------


def _swap_frames() -> list[np.ndarray]:
    """Red (row 0) and green (row 1) side by side, IoU ~0.67; from frame 6 they swap places."""
    left, right = box(100), box(104)
    return [dets(left, right) if t < 5 else dets(right, left) for t in range(8)]


class SwapEmbedder:
    """Embeddings by detection row: row 0 is red, row 1 green (as _swap_frames orders them)."""

    def __call__(self, image, boxes):
        return np.stack([unit(0), unit(1)])[: len(boxes)], np.ones(len(boxes), bool)


@pytest.mark.parametrize("cue_name", ["none", "reid", "polycepta"])
def test_appearance_resolves_a_swap_that_motion_alone_gets_wrong(cue_name):
    frames = _swap_frames()
    cue = make_cue(cue_name, embedder=SwapEmbedder(), bank=FakeBank())
    # A fixed alpha (no frame-rate rule): the hand-made swap is sized for equal weights.
    fusion = FusionConfig(alpha=0.5, alpha_high=None, beta_p=0.0, beta_k=1.0)
    cfg = TrackerConfig(min_crop_width=1, min_crop_height=1, fusion=fusion)
    tracker = Tracker(cfg, appearance=cue)
    image = np.zeros((10, 10, 3), np.uint8)
    red_ids = []
    for f in frames:
        out = tracker.update(f, image)
        red_ids.append(int(out[out[:, -1] == 0, COL_TRACK_ID][0]))  # det row 0 is red
    if cue_name == "none":
        assert red_ids[:5] == [1] * 5 and red_ids[5:] == [2] * 3  # ids follow the position
    else:
        assert red_ids == [1] * 8


def test_appearance_only_reidentification_of_an_old_lost_track():
    red, green = unit(0), unit(1)
    here, far = box(100), box(400)
    for colour, expected in ((red, 1), (green, 2)):
        table = {tuple(np.round(here, 3)): red, tuple(np.round(far, 3)): colour}
        cue = ReidCue(LookupEmbedder(table), ReidConfig(mode="last"))
        cfg = TrackerConfig(motion_valid_frames=2, min_crop_width=1, min_crop_height=1, min_hits=1)
        tracker = Tracker(cfg, appearance=cue)
        image = np.zeros((4, 4, 3), np.uint8)
        for f in [dets(here)] * 5 + [dets()] * 5:
            tracker.update(f, image)
        out = tracker.update(dets(far), image)
        assert ids_of(out) == [expected]


def test_reid_cue_last_and_ema():
    for mode, expected in (("last", unit(1)), ("ema", None)):
        cue = ReidCue(LookupEmbedder({}), ReidConfig(mode=mode, momentum=0.9))
        ids = np.array([7, 9])
        cue.on_new(ids, np.stack([unit(0), unit(2)]), np.array([True, False]))
        emb, exists = cue.track_appearance(np.array([7, 9, 11]))
        assert exists.tolist() == [True, False, False]
        np.testing.assert_array_equal(emb[0], unit(0))
        cue.on_matched(np.array([7]), unit(1)[None] * 3.0)
        emb, _ = cue.track_appearance(np.array([7]))
        if mode == "last":
            np.testing.assert_allclose(emb[0], expected)
        else:
            blend = 0.9 * unit(0) + 0.1 * unit(1)
            np.testing.assert_allclose(emb[0], blend / np.linalg.norm(blend), rtol=1e-6)


def test_reid_cue_recycles_rows_and_grows():
    cue = ReidCue(LookupEmbedder({}))
    emb = np.random.default_rng(0).normal(size=(100, DIM)).astype(np.float32)
    cue.on_new(np.arange(100), emb)
    cue.on_removed(np.arange(0, 100, 2))
    assert len(cue) == 50
    cue.on_new(np.arange(100, 150), emb[:50])
    assert len(cue) == 100 and len(cue._store) == 128  # 64 rows, doubled once, reused
    got, exists = cue.track_appearance(np.array([1, 100, 0]))
    assert exists.tolist() == [True, True, False]
    np.testing.assert_allclose(got[0], emb[1] / np.linalg.norm(emb[1]), rtol=1e-5)
    np.testing.assert_allclose(got[1], emb[0] / np.linalg.norm(emb[0]), rtol=1e-5)


def test_polycepta_cue_follows_the_track_life_cycle():
    bank = FakeBank()
    cue = PolyceptaCue(SwapEmbedder(), bank)
    config = TrackerConfig(max_age=3, min_crop_width=1, min_crop_height=1, embed_when_clear=True)
    tracker = Tracker(config, appearance=cue)
    image = np.zeros((4, 4, 3), np.uint8)
    for _ in range(4):
        tracker.update(dets(box(100), box(300)), image)
    assert set(bank.pred) == {1, 2} and bank.updates == {1: 4, 2: 4}
    for _ in range(2):  # track 2 is lost: it keeps its state, no updates
        tracker.update(dets(box(100)), image)
    assert set(bank.pred) == {1, 2} and bank.updates == {1: 6, 2: 4}
    for _ in range(2):
        tracker.update(dets(box(100)), image)
    assert set(bank.pred) == set(tracker.track_ids.tolist()) == {1}
    diagnostics = cue.diagnostics(np.array([1]))
    np.testing.assert_array_equal(diagnostics[:, :3], [[0.25, np.nan, np.nan]])
    # The context of its last update: score 0.9, alone in the frame, the box where the Kalman
    # filter expects it (a still box), one frame (1/30 s) after the previous update.
    np.testing.assert_allclose(diagnostics[0, 3:], [0.9, 0, 0, 1, 1, 1, 1 / 30], atol=1e-6)
    tracker.reset()
    assert len(bank) == 0


@pytest.mark.parametrize(("max_overlap", "updates"), [(None, 4), (0.4, 4), (0.3, 1)])
def test_overlapped_crops_do_not_teach_the_appearance(max_overlap, updates):
    """Boxes 20 wide, 10 px apart: IoU 1/3, so a cut at 0.4 still learns, one at 0.3 does
    not (each track learns only its first crop, as a new track)."""
    bank = FakeBank()
    cue = PolyceptaCue(SwapEmbedder(), bank)
    config = TrackerConfig(
        min_crop_width=1, min_crop_height=1, embed_when_clear=True, learn_max_overlap=max_overlap
    )
    tracker = Tracker(config, appearance=cue)
    image = np.zeros((4, 4, 3), np.uint8)
    for _ in range(4):
        tracker.update(dets(box(100), box(110)), image)
    assert bank.updates == {1: updates, 2: updates}


def test_make_cue_names_and_requirements():
    assert isinstance(make_cue("none"), NoAppearance)
    assert isinstance(make_cue("reid", embedder=SwapEmbedder()), ReidCue)
    with pytest.raises(PolyceptaError, match="embedder"):
        make_cue("reid")
    with pytest.raises(PolyceptaError, match="bank"):
        make_cue("polycepta", embedder=SwapEmbedder())
    with pytest.raises(PolyceptaError, match="unknown"):
        make_cue("deepsort")


def test_cue_that_needs_images_refuses_to_run_without_one():
    tracker = Tracker(TrackerConfig(), appearance=make_cue("reid", embedder=SwapEmbedder()))
    with pytest.raises(PolyceptaError, match="image"):
        tracker.update(dets(box(100)))


def test_small_crops_have_no_appearance():
    embedder = LookupEmbedder({tuple(np.round(box(100, w=4, h=8), 3)): unit(0)})
    cue = ReidCue(embedder)
    tracker = Tracker(TrackerConfig(min_crop_width=8, min_crop_height=16), appearance=cue)
    tracker.update(dets(box(100, w=4, h=8)), np.zeros((4, 4, 3), np.uint8))
    assert embedder.calls == 1
    assert cue.track_appearance(tracker.track_ids)[1].tolist() == [False]


# ---- whole sequences and diagnostics ----------------------------------------------------------


def _tiny_sequence(n_frames: int = 6) -> Sequence:
    frames, boxes = [], []
    for f in range(1, n_frames + 1):
        for cx in (100 + 2 * f, 300 - 2 * f):
            frames.append(f)
            boxes.append(box(cx))
    n = len(frames)
    det = BoxTable(
        frame=frames,
        track_id=np.full(n, -1),
        box=boxes,
        score=np.full(n, 0.9),
        cls=np.full(n, -1),
        visibility=np.ones(n),
    )
    info = SequenceInfo(name="tiny", frame_rate=10, length=n_frames, width=640, height=480)
    return Sequence(info=info, root=None, det=det)


def test_track_sequence_and_diagnostics_csv(tmp_path):
    sequence = _tiny_sequence()
    tracker = Tracker(TrackerConfig(), frame_rate=30)
    diagnostics = MatchDiagnostics()
    table = track_sequence(sequence, tracker, progress=False, diagnostics=diagnostics)
    assert tracker.max_age == 10  # reset with the sequence's frame rate
    assert len(table) == 12 and set(table.track_id.tolist()) == {1, 2}
    np.testing.assert_array_equal(table.frame, np.repeat(np.arange(1, 7), 2))
    assert len(diagnostics) == 10  # two matches in each frame after the first
    path = tmp_path / "diag.csv"
    write_diagnostics_csv(path, diagnostics)
    rows = np.genfromtxt(path, delimiter=",", names=True)
    assert rows.dtype.names == DIAGNOSTIC_COLUMNS
    assert set(rows["stage"].tolist()) == {1.0}
    assert np.all(rows["fused_cost"] < 0.8) and np.all(np.isnan(rows["appearance_sim"]))
    # Rows name track ids (not internal rows) and the detection matched to them.
    later = table.frame > 1
    np.testing.assert_array_equal(rows["track_id"], table.track_id[later])
    np.testing.assert_array_equal(rows["frame"], table.frame[later])
    np.testing.assert_array_equal(rows["det_index"], np.tile([0, 1], 5))
    assert np.all(np.isnan(rows["mean_gate"]))
    # Same run again from the same tracker object: identical (it is reset first).
    again = track_sequence(sequence, tracker, progress=False)
    np.testing.assert_array_equal(again.box, table.box)


def test_diagnostics_record_similarity_and_gate_with_a_cue():
    cue = PolyceptaCue(SwapEmbedder(), FakeBank())
    config = TrackerConfig(min_crop_width=1, min_crop_height=1, embed_when_clear=True)
    tracker = Tracker(config, appearance=cue)
    image = np.zeros((2, 2, 3), np.uint8)
    for t in range(3):
        out = tracker.update(dets(box(100 + 2 * t), box(300 - 2 * t)), image)
    assert ids_of(out) == [1, 2]
    assoc = tracker.last_association
    diagnostics = MatchDiagnostics()
    diagnostics.add(3, assoc, cue.diagnostics(assoc.track_id))
    table = diagnostics.table()
    np.testing.assert_array_equal(table[:, 1], [1, 2])
    np.testing.assert_allclose(table[:, 5], [1.0, 1.0])  # the colour seen before
    np.testing.assert_allclose(table[:, 7], [0.25, 0.25])  # FakeBank's gate
    assert np.isnan(table[:, 8]).all()  # FakeBank, like the paper's cell, has no memory gate
    # The paper's fusion with C~_p = 0: alpha * C~_k, beta_k = 1, and the default alpha at the
    # tracker's 30 fps is 0.7 (FusionConfig.alpha_high).
    np.testing.assert_allclose(table[:, 6], 0.7 * table[:, 4])


def _sequence_with_images(folder: Path) -> Sequence:
    """_tiny_sequence(3) with three 64x48 PNG frames in ``folder``."""
    cv2 = pytest.importorskip("cv2")
    sequence = _tiny_sequence(3)
    for f in range(1, 4):
        cv2.imwrite(str(folder / f"{f:06d}.png"), np.full((48, 64, 3), 40 * f, np.uint8))
    # The images must have the size seqinfo.ini states (track_sequence checks it).
    sequence.info = replace(sequence.info, image_dir=folder, image_ext=".png", width=64, height=48)
    return sequence


def test_track_sequence_reads_images_for_cues(tmp_path):
    sequence = _sequence_with_images(tmp_path)
    seen = []

    class RecordingEmbedder(SwapEmbedder):
        def __call__(self, image, boxes):
            seen.append(image.shape)
            return super().__call__(image, boxes)

    cue = make_cue("reid", embedder=RecordingEmbedder())
    tracker = Tracker(TrackerConfig(embed_when_clear=True), appearance=cue)  # every crop
    track_sequence(sequence, tracker, progress=False)
    assert seen == [(48, 64, 3)] * 3
    with pytest.raises(PolyceptaError, match="no detections"):
        track_sequence(replace(sequence, det=None), Tracker(), progress=False)


def test_track_sequence_decodes_smaller_frames_and_halves_the_crop_boxes(tmp_path):
    sequence = _sequence_with_images(tmp_path)
    seen = {}

    class RecordingEmbedder(SwapEmbedder):
        def __call__(self, image, boxes):
            seen.setdefault(image.shape, []).append(np.array(boxes))
            return super().__call__(image, boxes)

    for reduce in (1, 2):
        cue = make_cue("reid", embedder=RecordingEmbedder())
        tracker = Tracker(TrackerConfig(embed_when_clear=True), appearance=cue)
        track_sequence(sequence, tracker, progress=False, decode_reduce=reduce)
    full, half = seen[(48, 64, 3)], seen[(24, 32, 3)]
    assert len(full) == len(half) == 3
    for a, b in zip(full, half, strict=True):
        np.testing.assert_allclose(b, a / 2)


def test_clear_pairs_skip_their_crops_until_the_appearance_is_stale():
    class CountingEmbedder(SwapEmbedder):
        boxes = 0

        def __call__(self, image, boxes):
            CountingEmbedder.boxes += len(boxes)
            return super().__call__(image, boxes)

    image = np.zeros((480, 640, 3), np.uint8)
    counts = {}
    for skip in (False, True):
        CountingEmbedder.boxes = 0
        config = TrackerConfig(embed_when_clear=not skip, refresh_frames=5)
        tracker = Tracker(config, appearance=make_cue("reid", embedder=CountingEmbedder()))
        for t in range(12):  # two people far apart, moving slowly: every pair is clear
            tracker.update(dets(box(100 + 2 * t), box(400 - 2 * t)), image)
        counts[skip] = CountingEmbedder.boxes
    assert counts[False] == 24
    # Frame 1 (no tracks yet) and the refreshes at frames 6 and 11: 3 frames x 2 crops.
    assert counts[True] == 6


def test_precomputed_embeddings_skip_the_clear_crops_as_the_live_pipeline_does():
    """A sweep over the embedding cache must track exactly as live tracking: with the default
    skip of clear pairs, a detection the live tracker would not embed gets no appearance from
    the cache either (else every tuned default would be chosen for another tracker)."""
    from polycepta.embedding.cache import EmbeddingTable
    from polycepta.tracking.build import PrecomputedEmbedder

    rng = np.random.default_rng(3)
    frames = []
    for t in range(14):  # two people crossing (not clear) and one alone (clear)
        frames.append(dets(box(100 + 8 * t), box(204 - 8 * t, 104), box(500, 300 + t)))
    boxes = np.concatenate([f[:, :4] for f in frames])
    table_emb = rng.standard_normal((len(boxes), 576)).astype(np.float32)
    by_box = {b.tobytes(): e for b, e in zip(boxes.astype(np.float64), table_emb, strict=True)}

    class LiveEmbedder:
        def __call__(self, image, boxes):
            rows = [by_box[np.asarray(b, np.float64).tobytes()] for b in boxes]
            return np.array(rows), np.ones(len(boxes), bool)

    table = EmbeddingTable(
        frame=np.repeat(np.arange(1, 15), 3),
        track_id=np.full(len(boxes), -1),
        box=boxes,
        visibility=np.ones(len(boxes)),
        embedding=table_emb,
        valid=np.ones(len(boxes), bool),
    )
    outputs, memories = {}, {}
    for name, embedder in (
        ("live", LiveEmbedder()),
        ("cache", PrecomputedEmbedder(table, None, "t")),
    ):
        cue = make_cue("reid", embedder)
        tracker = Tracker(TrackerConfig(refresh_frames=5), appearance=cue)
        image = np.zeros((480, 640, 3), np.uint8)
        outputs[name] = [tracker.update(f, image) for f in frames]
        memories[name] = cue.track_appearance(np.array([1, 2, 3]))[0]  # each track's EMA
    for live, cached in zip(outputs["live"], outputs["cache"], strict=True):
        np.testing.assert_array_equal(live, cached)
    np.testing.assert_array_equal(memories["live"], memories["cache"])


def test_the_cue_is_told_the_age_of_each_appearance_not_the_frames_since_a_match():
    """A readout by gap expects the estimate made at the last crop: matches that teach no crop
    (clear pairs skipped) leave the estimate as old as it was."""

    class GapBank(FakeBank):
        def predict(self, track_ids, gaps=None):
            self.gaps.append(np.asarray(gaps).tolist())
            return super().predict(track_ids, gaps)

    bank = GapBank()
    bank.gaps = []
    config = TrackerConfig(refresh_frames=5)
    tracker = Tracker(config, appearance=make_cue("polycepta", embedder=SwapEmbedder(), bank=bank))
    image = np.zeros((480, 640, 3), np.uint8)
    for t in range(12):  # two people far apart: every pair is clear but at the refreshes
        tracker.update(dets(box(100 + 2 * t), box(400 - 2 * t)), image)
    # Crops at frame 1 (new tracks), then only at the refreshes 6 and 11: five frames old.
    assert bank.gaps == [[5, 5], [5, 5]]


def test_a_track_started_without_a_usable_crop_is_embedded_at_its_next_match():
    class FirstCropUnusable(SwapEmbedder):
        """Counts the crops asked for; the very first one is not usable (e.g. blurred)."""

        def __init__(self):
            self.calls = []

        def __call__(self, image, boxes):
            emb, valid = super().__call__(image, boxes)
            valid[:] = bool(self.calls)
            self.calls.append(len(boxes))
            return emb, valid

    embedder = FirstCropUnusable()
    tracker = Tracker(TrackerConfig(refresh_frames=5), appearance=make_cue("reid", embedder))
    image = np.zeros((480, 640, 3), np.uint8)
    for t in range(4):  # one person walking slowly: clear by motion from frame 2 on
        tracker.update(dets(box(100 + t)), image)
    # Frame 1 starts the track without an appearance, so frame 2 is embedded although clear;
    # frames 3 and 4 are skipped (the appearance is one and two frames old).
    assert embedder.calls == [1, 1]


def test_the_association_says_which_matches_taught_the_appearance():
    """With learn_max_overlap, an overlapped crop matches but does not teach: the record (and
    so --diagnostics) must not report it as an update."""
    config = TrackerConfig(embed_when_clear=True, learn_max_overlap=0.2, min_crop_width=1)
    tracker = Tracker(config, appearance=make_cue("reid", embedder=SwapEmbedder()))
    image = np.zeros((480, 640, 3), np.uint8)
    for t in range(3):  # two people side by side, overlapping (IoU 0.33): neither teaches
        tracker.update(dets(box(100 + t), box(110 + t)), image)
    assert tracker.last_association.appearance_updated.tolist() == [False, False]
    tracker = Tracker(config, appearance=make_cue("reid", embedder=SwapEmbedder()))
    for t in range(3):  # far apart: both teach
        tracker.update(dets(box(100 + t), box(300 + t)), image)
    assert tracker.last_association.appearance_updated.tolist() == [True, True]


def test_a_video_that_stops_decoding_before_its_detections_is_an_error():
    sequence = _tiny_sequence()  # detections in frames 1-6
    image = np.zeros((480, 640, 3), np.uint8)
    truncated = [(f, image) for f in range(1, 5)]  # the video decodes frames 1-4 only
    cue = make_cue("reid", embedder=SwapEmbedder())
    with pytest.raises(InputError, match=r"frames ran out after frame 4, but 4 detections go on"):
        track_sequence(sequence, Tracker(appearance=cue), progress=False, frame_source=truncated)


def test_motion_only_decodes_no_frame_of_a_video():
    def never_decoded():
        raise AssertionError("a motion-only run decoded a frame")
        yield  # a generator

    sequence = _tiny_sequence()
    table = track_sequence(sequence, Tracker(), progress=False, frame_source=never_decoded())
    plain = track_sequence(sequence, Tracker(), progress=False)
    np.testing.assert_array_equal(table.box, plain.box)
    assert table.frame.max() == 6


def test_lost_track_reidentified_inside_its_kalman_gate_by_appearance():
    """Hidden for 4 frames, the person reappears a little behind the prediction (no overlap):
    the default gate takes it back by appearance; outside the gate, with another look, or with
    the gate off, a new track starts."""
    red, green = unit(0), unit(1)

    def run(config, offset, colour):
        walk = [np.array(box(100.0 + 8.0 * t)) for t in range(6)]
        back = np.array(box(100.0 + 8.0 * 5 + offset))  # behind its prediction
        table = {tuple(np.round(b, 3)): red for b in walk}
        table[tuple(np.round(back, 3))] = colour
        cue = ReidCue(LookupEmbedder(table), ReidConfig(mode="last"))
        tracker = Tracker(config, appearance=cue, frame_rate=10.0)
        image = np.zeros((4, 4, 3), np.uint8)
        for f in [dets(b) for b in walk] + [dets()] * 4:
            tracker.update(f, image)
        from polycepta.boxes import iou_matrix
        from polycepta.tracking.kalman import xyah_to_xyxy

        predicted = tracker.kalman.predict(tracker._mean, tracker._cov)[0]
        iou = iou_matrix(xyah_to_xyxy(predicted), back[None])
        return ids_of(tracker.update(dets(back), image)), iou.max()

    cfg = TrackerConfig(min_crop_width=1, min_crop_height=1)
    ids, iou = run(cfg, 12.0, red)  # 21 px behind the prediction (x 173, sd 8): d^2 6.8
    assert iou == 0.0 and ids == [1]  # no overlap, re-identified
    assert run(cfg, 12.0, green)[0] != [1]  # looks like someone else
    assert run(replace(cfg, reidentify_chi2=None), 12.0, red)[0] != [1]
    assert run(replace(cfg, reidentify_chi2=0.5), 12.0, red)[0] != [1]


def test_no_reidentification_of_a_look_alike_when_another_detection_looks_more_alike():
    """The returning detection, inside the lost track's gate, resembles it (cosine 0.9), but
    a detection far away resembles it more (0.98): an ambiguous look-alike is not
    re-identified (with the far one alike only at 0.5, it is)."""

    def blend(a):  # a unit vector at cosine `a` from unit(0)
        return (a * unit(0) + np.sqrt(1 - a * a) * unit(1)).astype(np.float32)

    def run(far_cosine):
        walk = [np.array(box(100.0 + 8.0 * t)) for t in range(6)]
        back = np.array(box(100.0 + 8.0 * 5 + 12.0))  # behind its prediction, no overlap
        far = np.array(box(560.0, cy=400.0))  # far outside the gate
        table = {tuple(np.round(b, 3)): unit(0) for b in walk}
        table[tuple(np.round(back, 3))] = blend(0.9)
        table[tuple(np.round(far, 3))] = blend(far_cosine)
        cue = ReidCue(LookupEmbedder(table), ReidConfig(mode="last"))
        config = TrackerConfig(min_crop_width=1, min_crop_height=1)
        tracker = Tracker(config, appearance=cue, frame_rate=10.0)
        image = np.zeros((4, 4, 3), np.uint8)
        for f in [dets(b) for b in walk] + [dets()] * 4:
            tracker.update(f, image)
        return ids_of(tracker.update(dets(back, far), image))

    assert run(far_cosine=0.5) == [1]
    assert run(far_cosine=0.98) == []  # two new, tentative tracks


def test_a_box_repeated_in_other_frames_gets_its_own_frames_embedding():
    """Detectors on a pixel grid give the very same box in many frames (most of MOT16-09's
    DPM boxes): the embedding cache must give each frame's crop, not the last frame's with
    those coordinates, or every sweep tracks another tracker than the live one."""
    from polycepta.embedding.cache import EmbeddingTable
    from polycepta.tracking.build import PrecomputedEmbedder

    still = box(100)  # a person standing still: one box, three frames
    frames = np.array([1, 2, 3])
    rng = np.random.default_rng(5)
    table_emb = rng.standard_normal((3, 576)).astype(np.float32)
    table = EmbeddingTable(
        frame=frames,
        track_id=np.full(3, -1),
        box=np.array([still] * 3),
        visibility=np.ones(3),
        embedding=table_emb,
        valid=np.ones(3, bool),
    )
    config = TrackerConfig(embed_when_clear=True)
    cue = make_cue("reid", PrecomputedEmbedder(table, None, "t"))
    tracker = Tracker(config, appearance=cue)
    for _ in frames:
        tracker.update(dets(still))
    unit = table_emb / np.linalg.norm(table_emb, axis=1, keepdims=True)
    expected = unit[0]
    for x in unit[1:]:  # the default moving average, frame by frame
        expected = 0.9 * expected + 0.1 * x
        expected /= np.linalg.norm(expected)
    np.testing.assert_allclose(cue.track_appearance(np.array([1]))[0][0], expected, atol=1e-6)
    # track_sequence passes the sequence's own frame numbers (here starting at 11).
    det = BoxTable(
        frame=frames + 10,
        track_id=np.full(3, -1),
        box=np.array([still] * 3),
        score=np.full(3, 0.9),
        cls=np.full(3, -1),
        visibility=np.ones(3),
    )
    info = SequenceInfo(name="still", frame_rate=30.0, length=13, width=640, height=480)
    shifted = replace(table, frame=frames + 10)
    cue = make_cue("reid", PrecomputedEmbedder(shifted, None, "t"))
    track_sequence(
        Sequence(info=info, root=Path("."), det=det),
        Tracker(config, appearance=cue),
        frames=range(11, 14),
        progress=False,
    )
    np.testing.assert_allclose(cue.track_appearance(np.array([1]))[0][0], expected, atol=1e-6)
