"""The files of a many-input run: the manifest of inputs (every bad line a file:line error)
and the ledger of finished inputs behind --skip-existing."""

from __future__ import annotations

import json

import pytest

from conftest import error_of
from polycepta.runs.ledger import LEDGER_NAME, Ledger, digest
from polycepta.runs.manifest import read_manifest


@pytest.fixture
def inputs(tmp_path):
    """A sequence folder, a video file and a detections file beside a manifest."""
    seq = tmp_path / "SEQ-1"
    seq.mkdir()
    (seq / "seqinfo.ini").write_text("[Sequence]\n")
    (tmp_path / "clip.mp4").write_bytes(b"")
    (tmp_path / "clip.det.txt").write_text("")
    (tmp_path / "not-a-sequence").mkdir()
    return tmp_path


def _manifest(folder, text):
    path = folder / "inputs.txt"
    path.write_text(text)
    return path


def test_a_manifest_lists_sources_detections_and_names(inputs):
    path = _manifest(
        inputs,
        "# my videos\n\nSEQ-1\nclip.mp4 clip.det.txt first   # a comment\n"
        f"'{inputs / 'SEQ-1'}' - again\n",
    )
    entries = read_manifest(path)
    assert [(e.source.name, e.det and e.det.name, e.name, e.line) for e in entries] == [
        ("SEQ-1", None, None, 3),
        ("clip.mp4", "clip.det.txt", "first", 4),
        ("SEQ-1", None, "again", 5),
    ]
    assert entries[0].source == (inputs / "SEQ-1").resolve()  # relative to the manifest


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("SEQ-1\nmissing.mp4\n", 2, "input missing.mp4 not found"),
        ("clip.mp4 nowhere.txt\n", 1, "detections file nowhere.txt not found"),
        ("clip.mp4 SEQ-1\n", 1, "detections file SEQ-1 is a folder"),
        ("not-a-sequence\n", 1, "not a sequence folder (no seqinfo.ini)"),
        ("SEQ-1 - a b\n", 1, "4 fields; a line is SOURCE [DET [NAME]]"),
        ("\n\n'SEQ-1\n", 3, "cannot split the line"),
        ("SEQ-1 - x/y\n", 1, "bad name 'x/y'"),
        ("SEQ-1 - .hidden\n", 1, "bad name '.hidden'"),
        ("SEQ-1 - a\nclip.mp4 clip.det.txt a\n", 2, "name 'a' is already used on line 1"),
    ],
)
def test_bad_lines_are_file_line_errors(inputs, text, line, message):
    path = _manifest(inputs, text)
    error = error_of(read_manifest, path)
    assert error.line == line and str(error).startswith(f"{path}:{line}: ")
    assert message in str(error)


def test_an_empty_manifest_is_an_error(inputs):
    path = _manifest(inputs, "# nothing yet\n\n")
    assert "lists no input" in str(error_of(read_manifest, path))


def test_the_ledger_keeps_an_input_while_settings_input_and_output_are_unchanged(tmp_path):
    out = tmp_path / "SEQ.txt"
    out.write_text("1,1,0,0,1,1,1,-1,-1,-1\n")
    settings, source = digest({"cue": "reid", "alpha": 0.5}), digest(["det rows"])
    Ledger(tmp_path).record("SEQ", settings, source, out)
    ledger = Ledger(tmp_path)  # read back from disk
    assert ledger.is_done("SEQ", settings, source)
    assert not ledger.is_done("SEQ", digest({"cue": "reid", "alpha": 0.6}), source)
    assert not ledger.is_done("SEQ", settings, digest(["other det rows"]))
    assert not ledger.is_done("OTHER", settings, source)
    out.write_text("edited by hand\n")
    assert not Ledger(tmp_path).is_done("SEQ", settings, source)
    out.unlink()
    assert not Ledger(tmp_path).is_done("SEQ", settings, source)


def test_the_digest_ignores_key_order_but_not_values():
    assert digest({"a": 1, "b": [1, 2]}) == digest({"b": [1, 2], "a": 1})
    assert digest({"a": 1}) != digest({"a": 1.5})


def test_a_line_cut_short_by_a_kill_costs_only_that_input(tmp_path):
    a, b = tmp_path / "A.txt", tmp_path / "B.txt"
    a.write_text("a\n")
    b.write_text("b\n")
    Ledger(tmp_path).record("A", "s", "i", a)
    with open(tmp_path / LEDGER_NAME, "a") as handle:  # a kill in the middle of an append
        handle.write(json.dumps({"name": "B", "settings": "s"})[:20])
    ledger = Ledger(tmp_path)
    assert ledger.is_done("A", "s", "i") and not ledger.is_done("B", "s", "i")
    ledger.record("B", "s", "i", b)
    assert Ledger(tmp_path).is_done("B", "s", "i") and Ledger(tmp_path).is_done("A", "s", "i")


def test_an_input_error_survives_the_trip_back_from_a_worker_process():
    import pickle

    from polycepta.structures import InputError

    error = pickle.loads(pickle.dumps(InputError("det.txt", "bad row", 7)))
    assert (str(error), error.line, error.path.name) == ("det.txt:7: bad row", 7, "det.txt")
