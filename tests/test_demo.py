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


class _Scores:
    """TrackEval's result as cue_table reads it: result sets and their combined scores."""

    def __init__(self, scores: dict[str, tuple[float, float, int]]):
        self.result_sets = list(scores)
        self._scores = scores

    def combined(self, name):
        hota, idf1, idsw = self._scores[name]
        return {"HOTA": hota, "IDF1": idf1, "IDSW": idsw}


def test_the_table_says_which_cue_tracked_as_which():
    from polycepta.demo import cue_table

    scores = {
        "none": (50.0, 60.0, 10),
        "reid-ema": (52.0, 63.0, 7),
        "reid-ema-0.95": (52.0, 63.0, 7),  # the same file as reid-ema
        "context-gate": (52.0, 63.0, 7),  # the same scores, other tracks
    }
    lines = {
        line.split()[0]: line
        for line in cue_table(_Scores(scores), {"reid-ema-0.95": "reid-ema"})[2:]
    }
    assert "the very same tracks as reid-ema" in lines["reid-ema-0.95"]
    assert "the very same tracks" not in lines["context-gate"]
    assert "HOTA +2.0 (better), 3 identity switches fewer" in lines["context-gate"]
    assert "the reference" in lines["none"]
