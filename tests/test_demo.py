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


def test_cues_that_tracked_alike_are_named(tmp_path):
    from polycepta.demo import same_results

    files = {}
    for name, text in (("none", "1,1\n"), ("reid-last", "1,2\n"), ("polycepta", "1,2\n")):
        files[name] = tmp_path / f"{name}.txt"
        files[name].write_text(text)
    assert same_results(files) == {"polycepta": "reid-last"}
