"""A long stream of objects entering and leaving: tables stay bounded, ids never come back,
time per frame stays flat. The stream and the run loop are polycepta.profiling.long_run's
(bench/bench_long_run.py runs 10,000 frames); these tests run shorter streams of the same
kind."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from polycepta.profiling import long_run as bench

FRAMES = 800
TRACED_FRAMES = 250
# Generous: the machine is shared, and only a growth with the stream's length must fail.
TIME_GROWTH_LIMIT = 2.5
TRACED_GROWTH_LIMIT_BYTES = 64 * 1024  # ~20 KB of noise from the live-track count
# Far below the stream's peak of live tracks, so that the bank has to grow and recycle rows.
SMALL_BANK = 4


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """The state bank's small steps run fastest on one thread (as the bench runs them); the
    process-wide count is given back afterwards."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def stream():
    # Busier than the bench's default stream, so that a short run sees plenty of churn.
    return bench.make_stream(bench.StreamConfig(frames=FRAMES, objects_per_frame=0.1, seed=3))


def test_the_stream_churns(stream):
    """The stream is what the other tests need: objects keep entering and leaving."""
    born = np.array([stream.frame[stream.object_id == k].min() for k in range(stream.n_objects)])
    gone = np.array([stream.frame[stream.object_id == k].max() for k in range(stream.n_objects)])
    assert stream.n_objects > 80
    for window in np.array_split(np.arange(1, FRAMES + 1), 6):
        assert np.isin(born, window).sum() >= 5 and np.isin(gone, window).sum() >= 5
    # Each detection carries its object's embedding plus noise: cosine to the object's mean
    # well above that to others.
    rows = np.flatnonzero(stream.object_id == 0)
    emb = stream.embedding[rows]
    mean = emb.mean(axis=0)
    cos = emb @ mean / np.linalg.norm(emb, axis=1) / np.linalg.norm(mean)
    assert cos.min() > 0.6


@pytest.mark.parametrize("cue", ["polycepta", "reid"])
def test_long_run_stays_bounded_and_ids_never_return(stream, cue):
    record = bench.run_stream(cue, stream, trace_memory=False, bank_capacity=SMALL_BANK)
    live = record.tracks
    # Dead tracks are dropped: the tracker holds about as many tracks as objects are in view
    # (plus lost ones waiting max_age frames), never the number ever seen.
    per_frame = np.diff(stream.starts)
    assert record.max_id > 2 * live.max()
    assert live.max() <= per_frame.max() + 2 * np.percentile(live, 90)
    assert live[-FRAMES // 4 :].mean() < 2 * live[FRAMES // 4 : FRAMES // 2].mean() + 5
    # The cue holds states of the tracker's tracks only (and for polycepta, of all of them),
    # so len(bank) follows the live tracks; its table never outgrows twice the peak.
    assert record.mismatched_frames == ()
    if cue == "polycepta":
        np.testing.assert_array_equal(record.bank_tracks, live)
    else:
        assert (record.bank_tracks <= live).all()
    if cue == "polycepta":  # grown by doubling from SMALL_BANK, to no more than twice the peak
        assert 2 * SMALL_BANK <= record.bank_rows.max() <= 2 * live.max()
    else:  # the reid store starts with 64 rows and doubles
        assert record.bank_rows.max() <= max(64, 2 * live.max())
    assert record.bank_rows[-1] == record.bank_rows[FRAMES // 4]
    # A removed id never comes back.
    assert record.reappeared == ()
    # Time per frame: process CPU time, median of a window early on vs the last one.
    early = np.median(record.cpu_ms[FRAMES // 10 : FRAMES // 4])
    late = np.median(record.cpu_ms[-FRAMES // 6 :])
    assert late < TIME_GROWTH_LIMIT * early + 0.5, (early, late)


def test_traced_memory_is_flat(stream):
    """tracemalloc: what the tracker and the polycepta cue keep does not grow with time."""
    short = bench.Stream(
        stream.frame,
        stream.object_id,
        stream.box,
        stream.score,
        stream.embedding,
        stream.starts[: TRACED_FRAMES + 1],
        stream.n_objects,
    )
    record = bench.run_stream("polycepta", short, trace_memory=True)
    early = np.median(record.traced[TRACED_FRAMES // 4 : TRACED_FRAMES // 2])
    late = np.median(record.traced[-TRACED_FRAMES // 4 :])
    assert late - early < TRACED_GROWTH_LIMIT_BYTES, (early, late)
    assert record.reappeared == () and record.mismatched_frames == ()
