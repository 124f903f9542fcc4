"""The demo scene's occluding crossings, and what a context gate does there (issue 25)."""

from __future__ import annotations

import numpy as np
import pytest

from polycepta.appearance.model import Polycepta
from polycepta.appearance.states import AppearanceStateBank
from polycepta.boxes import iou_matrix
from polycepta.data.scenes import people_crossing_scenario
from polycepta.data.synthetic import render_sequence
from polycepta.demo import SAME_RATE_MOMENTUM
from polycepta.tracking.config import ReidConfig, TrackerConfig
from polycepta.tracking.cues import PolyceptaCue, ReidCue
from polycepta.tracking.observation import observation_context
from polycepta.train.context_fit import cover_gate_cell

DIM = 576
FPS = 10.0  # the scene's frame rate


@pytest.fixture(scope="module")
def scene():
    return render_sequence(people_crossing_scenario(2, "SYN-TEST", 300))  # the demo's test


def _pairs(objects):
    """(far, near, meet frame) of each occluding crossing."""
    meet = objects.occluding_meet
    out = []
    for frame in np.unique(meet[meet >= 0]):
        a, b = np.flatnonzero(meet == frame)
        far, near = (a, b) if objects.depth[a] < objects.depth[b] else (b, a)
        out.append((far, near, int(frame)))
    return out


def _far_detections(det, box_of_far):
    """{0-based frame: detection row} of the far person (IoU >= 0.5 with its true box)."""
    rows = {}
    for t, box in box_of_far.items():
        here = np.flatnonzero(det.frame == t + 1)
        if len(here):
            iou = iou_matrix(np.asarray(box, float)[None], det.box[here])[0]
            if iou.max() >= 0.5:
                rows[t] = int(here[iou.argmax()])
    return rows


def test_the_scene_has_occluding_crossings_in_its_ground_truth(scene):
    frames, gt, det = scene
    objects = frames.objects
    pairs = _pairs(objects)
    assert len(pairs) == 2
    far, near, meet = pairs[1]
    # Where they meet, the near one stands in front: taller, bottom edge lower, and the far
    # one's box is about half hidden (OCCLUDED_SHARE) yet visible enough to be detected.
    assert objects.alive[meet, far] and objects.alive[meet, near]
    assert objects.box[meet, near, 3] > objects.box[meet, far, 3]
    assert 0.4 <= objects.visibility[meet, far] <= 0.6
    assert objects.visibility[meet - 12, far] == 1.0  # seen whole before the crossing
    shown = gt.visibility[(gt.frame == meet + 1) & (gt.track_id == far + 1)]
    np.testing.assert_allclose(shown, objects.visibility[meet, far], atol=1e-3)
    detected = _far_detections(det, {t: objects.box[t, far] for t in range(meet - 3, meet + 4)})
    assert len(detected) >= 5  # the far one stays detected while covered


def test_the_context_gate_keeps_a_covered_crop_out_where_a_moving_average_does_not(scene):
    """The far person is seen as e0 before the crossing; while covered, its crops show the
    one in front (e1). The moving average at the gate's clean rate learns e1; the context
    gate hardly does (its update gate is sigmoid(-3 - 6 cov - 6 front) there)."""
    frames, _, det = scene
    objects = frames.objects
    far, _, meet = _pairs(objects)[1]
    span = range(meet - 12, meet + 4)
    rows = _far_detections(det, {t: objects.box[t, far] for t in span})
    bank = AppearanceStateBank(cover_gate_cell(Polycepta()), runtime="eager")
    gated = PolyceptaCue(None, bank)
    average = ReidCue(None, ReidConfig(mode="ema", momentum=SAME_RATE_MOMENTUM))
    look, front = np.zeros(DIM, np.float32), np.zeros(DIM, np.float32)
    look[0], front[1] = 1.0, 1.0
    gates, previous = [], None
    for t in sorted(rows):
        here = np.flatnonzero(det.frame == t + 1)
        own = int(np.flatnonzero(here == rows[t])[0])
        track_box = det.box[rows[t]][None] if previous is None else previous
        ctx = observation_context(
            det.box[here], det.score[here], np.array([own]), track_box, np.array([1 / FPS]),
            TrackerConfig.high_thresh,
        )  # fmt: skip
        crop = front if ctx.coverage[0] >= 0.3 else look  # a covered crop shows the other
        first = previous is None
        for cue in (gated, average):
            (cue.on_new if first else cue.on_matched)([far], crop[None], context=ctx)
        gates.append((ctx.coverage[0], gated.diagnostics([far])[0, 1]))
        previous = det.box[rows[t]][None]
    gates = np.array(gates)
    covered = gates[:, 0] >= 0.3
    assert covered.sum() >= 3 and (~covered).sum() >= 3
    np.testing.assert_allclose(gates[~covered & (gates[:, 0] == 0), 1][1:], 0.0474, atol=1e-3)
    assert gates[covered, 1].max() < 0.01  # the covered crops hardly move the memory
    memory = gated.track_appearance([far])[0][0]
    moving = average.track_appearance([far])[0][0]
    memory = memory / np.linalg.norm(memory)
    # Three or more covered crops at rate 0.047 turn the average towards e1; the memory not.
    assert moving @ front > 0.1 and memory @ front < 0.01
    assert memory @ look > moving @ look


@pytest.mark.slow
def test_on_the_demo_scene_the_gate_differs_from_the_average_by_its_context(tmp_path):
    """The demo's two rows: without its context weights the gate tracks the demo scene
    exactly as the moving average at its rate (its memory is not renormalised, the average
    is, but no match changes); with them it does not."""
    from polycepta.data.synthetic import write_sequence
    from polycepta.embedding.cache import build_cache
    from polycepta.embedding.embedder import make_embedder
    from polycepta.io.mot import load_sequence
    from polycepta.tracking.build import PrecomputedEmbedder
    from polycepta.tracking.sequence import track_sequence
    from polycepta.tracking.tracker import Tracker

    folder = write_sequence(tmp_path, people_crossing_scenario(2, "SYN-TEST", 300))
    seq = load_sequence(folder, with_gt=False)
    embedder = make_embedder("auto", None, threads=1)
    cached = build_cache(seq, embedder, tmp_path / "cache", include_det=True, progress=False)
    pre = PrecomputedEmbedder(cached.det, embedder.crop, embedder.fingerprint)
    cues = {
        "average": ReidCue(pre, ReidConfig(mode="ema", momentum=SAME_RATE_MOMENTUM)),
        "flat": PolyceptaCue(
            pre, AppearanceStateBank(cover_gate_cell(Polycepta(), {"bias": -3.0}))
        ),
        "cover": PolyceptaCue(pre, AppearanceStateBank(cover_gate_cell(Polycepta()))),
    }
    tracks = {}
    for name, cue in cues.items():
        table = track_sequence(seq, Tracker(TrackerConfig(), cue, FPS), progress=False)
        tracks[name] = np.column_stack([table.frame, table.track_id, table.box])
    np.testing.assert_array_equal(tracks["flat"], tracks["average"])
    assert (
        tracks["cover"].shape != tracks["average"].shape
        or (tracks["cover"] != tracks["average"]).any()
    )
