"""The demo's reading guide describes the scene that was tracked."""

from __future__ import annotations

from polycepta.demo import RENDER_FRAMES, reading_guide


def test_the_guide_describes_the_synthetic_crossings_or_a_real_sequence():
    synthetic = " ".join(reading_guide(render=True))
    assert "walk towards each other" in synthetic
    assert f"frames {RENDER_FRAMES[0]}-{RENDER_FRAMES[1]} (five crossings)" in synthetic
    real = " ".join(reading_guide(render=True, synthetic=False))
    assert "walk towards each other" not in real and "crossings" not in real
    assert "the whole held-out part of the sequence" in real
    assert "tracks.gif" not in " ".join(reading_guide(render=False, synthetic=False))
