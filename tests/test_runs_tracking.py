"""`polycepta track` over many inputs without Ray: a manifest, --skip-existing (skipping only
what finished with the same settings and detections), a re-run after Ctrl-C, and --workers
refused with the way to install Ray where it is missing."""

from __future__ import annotations

import json
import sys

import pytest

import polycepta.commands.track_many as track_many_module
from helpers.runs import result_files, temporary_files
from polycepta.cli import main
from polycepta.data.synthetic import SyntheticConfig, write_sequence
from polycepta.runs.ledger import LEDGER_NAME

NAMES = ("SYN-A", "SYN-B", "SYN-C")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    for seed, name in enumerate(NAMES):
        write_sequence(
            root, SyntheticConfig(name=name, n_frames=20, width=320, height=240, seed=seed)
        )
    return root


class Calls(list):
    """Names of the inputs tracked; ``hook.interrupt_at`` names the one to Ctrl-C."""


@pytest.fixture
def tracked(monkeypatch):
    """The names of the inputs tracked (in this process), in order; ``interrupt_at``: raise
    KeyboardInterrupt (Ctrl-C) when that input starts."""
    calls = Calls()
    original = track_many_module.track_input

    def counted(item, *args, **kwargs):
        calls.append(item.name)
        if item.name == getattr(counted, "interrupt_at", None):
            raise KeyboardInterrupt
        return original(item, *args, **kwargs)

    monkeypatch.setattr(track_many_module, "track_input", counted)
    calls.hook = counted
    return calls


def _track(dataset, out, *extra):
    return main(["track", str(dataset), "--cue", "none", "--out", str(out), "--quiet", *extra])


def test_a_rerun_after_ctrl_c_skips_what_finished_and_gives_the_same_files(
    dataset, tmp_path, tracked, capsys
):
    assert _track(dataset, tmp_path / "full") == 0
    expected = result_files(tmp_path / "full")
    tracked.clear()
    out = tmp_path / "interrupted"
    tracked.hook.interrupt_at = "SYN-B"
    assert _track(dataset, out, "--skip-existing") == 130
    assert tracked == ["SYN-A", "SYN-B"]
    assert list(result_files(out)) == ["SYN-A.txt"] and not temporary_files(out)
    tracked.clear()
    tracked.hook.interrupt_at = None
    assert _track(dataset, out, "--skip-existing") == 0
    assert tracked == ["SYN-B", "SYN-C"]  # SYN-A finished before Ctrl-C: not tracked again
    assert "skipping 1 of 3 inputs" in capsys.readouterr().out
    assert result_files(out) == expected


def test_skip_existing_retracks_what_a_changed_setting_or_detection_touches(
    dataset, tmp_path, tracked
):
    import shutil

    data = tmp_path / "data"
    shutil.copytree(dataset, data)
    out = tmp_path / "out"
    assert _track(data, out, "--skip-existing") == 0
    assert tracked == list(NAMES)
    tracked.clear()
    assert _track(data, out, "--skip-existing") == 0
    assert tracked == []  # all finished with these settings
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"max_age": 5}))
    assert _track(data, out, "--skip-existing", "--tracker-config", str(config)) == 0
    assert tracked == list(NAMES)  # another tracker setting: everything again
    tracked.clear()
    det = data / "SYN-B" / "det" / "det.txt"
    det.write_text("".join(det.read_text().splitlines(keepends=True)[:-5]))
    assert _track(data, out, "--skip-existing", "--tracker-config", str(config)) == 0
    assert tracked == ["SYN-B"]  # only the input whose detections changed
    tracked.clear()
    (out / "SYN-C.txt").write_text("edited\n")
    assert _track(data, out, "--skip-existing", "--tracker-config", str(config)) == 0
    assert tracked == ["SYN-C"]  # a result file changed by hand is no longer trusted


def test_without_skip_existing_everything_is_tracked_again(dataset, tmp_path, tracked):
    out = tmp_path / "out"
    assert _track(dataset, out) == 0 and _track(dataset, out) == 0
    assert tracked == [*NAMES, *NAMES]
    assert len((out / LEDGER_NAME).read_text().splitlines()) == 2 * len(NAMES)


def test_a_manifest_names_the_inputs_and_their_detections(dataset, tmp_path):
    manifest = tmp_path / "videos.txt"
    det = dataset / "SYN-A" / "det" / "det.txt"
    manifest.write_text(f"# two\n{dataset / 'SYN-A'} - first\n{dataset / 'SYN-C'} {det} other\n")
    out = tmp_path / "out"
    assert main(["track", "--manifest", str(manifest), "--cue", "none", "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    files = result_files(out)
    assert list(files) == ["first.txt", "other.txt"]
    alone = tmp_path / "alone"
    assert _track(dataset / "SYN-A", alone) == 0
    assert files["first.txt"] == result_files(alone)["SYN-A.txt"]


def test_a_bad_manifest_line_is_a_one_line_file_line_error(dataset, tmp_path, capsys):
    manifest = tmp_path / "videos.txt"
    manifest.write_text(f"{dataset / 'SYN-A'}\n{tmp_path / 'gone.mp4'}\n")
    assert main(["track", "--manifest", str(manifest), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{manifest}:2: input" in err and "not found" in err and len(err.splitlines()) == 1


def test_two_inputs_of_one_name_are_refused(dataset, tmp_path, capsys):
    argv = ["track", str(dataset / "SYN-A"), str(dataset), "--cue", "none", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert "two inputs would both write SYN-A.txt" in capsys.readouterr().err


def test_workers_without_ray_say_how_to_install_it(dataset, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    assert _track(dataset, tmp_path / "out", "--workers", "2") == 2
    err = capsys.readouterr().err.strip()
    assert "pip install 'polycepta[ray]'" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()  # refused before anything was tracked
    assert _track(dataset, tmp_path / "serial") == 0  # a serial run needs nothing new
