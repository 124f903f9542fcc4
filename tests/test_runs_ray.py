"""`polycepta track --workers N` on a local Ray instance: the same files as the serial run,
and a worker killed in the middle of an input's write costs a retry, never a partial file.
Skipped where Ray is not installed (it is an optional extra, and CI does not install it)."""

from __future__ import annotations

import functools
import os
import sys

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'polycepta[ray]')")

from helpers.runs import result_files, serial_files, tasks_for, temporary_files  # noqa: E402
from polycepta.cli import main  # noqa: E402
from polycepta.commands.track_many import InputWorker, track_many  # noqa: E402
from polycepta.data.synthetic import SyntheticConfig, write_sequence  # noqa: E402
from polycepta.io.files import atomic_write  # noqa: E402
from polycepta.runs.engine import PoolConfig, run_tasks  # noqa: E402
from polycepta.runs.ledger import LEDGER_NAME  # noqa: E402
from polycepta.structures import InputError, PolyceptaError  # noqa: E402

NAMES = ("SYN-A", "SYN-B", "SYN-C", "SYN-D")


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance for the module (starting one takes seconds; the command then
    uses it and leaves it running). Workers get this module's classes by value: they cannot
    import the tests folder."""
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(
        address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
        logging_level="ERROR",
    )  # fmt: skip
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    for seed, name in enumerate(NAMES):
        config = SyntheticConfig(name=name, n_frames=25, width=320, height=240, seed=seed)
        write_sequence(root, config)
    return root


class Square:
    def __call__(self, x):
        return x * x, os.getpid()


def test_tasks_run_on_two_other_processes(ray_instance):
    results = dict(run_tasks(Square, list(range(8)), PoolConfig(workers=2)))
    assert {i: r[0] for i, r in results.items()} == {i: i * i for i in range(8)}
    assert os.getpid() not in {r[1] for r in results.values()}


class Refuses:
    def __call__(self, x):
        if x == 3:
            raise InputError("det.txt", "bad row", 7)
        return x


def test_a_tasks_error_arrives_as_itself_not_wrapped_by_ray(ray_instance):
    with pytest.raises(InputError) as caught:
        list(run_tasks(Refuses, list(range(6)), PoolConfig(workers=2)))
    assert str(caught.value) == "det.txt:7: bad row"  # the one-line message, no traceback


class CannotStart:
    def __init__(self):
        raise PolyceptaError("--device cuda: no CUDA GPU here")


def test_a_worker_that_cannot_start_says_why(ray_instance):
    with pytest.raises(PolyceptaError, match="a worker could not start: --device cuda: no CUDA"):
        list(run_tasks(CannotStart, [1, 2], PoolConfig(workers=2, retries=0)))


@pytest.mark.parametrize("cue", ["none", "reid"])
def test_two_workers_write_the_serial_runs_files(
    ray_instance, dataset, tmp_path, cue, random_backbone
):
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    common = ["track", str(dataset), "--cue", cue, "--quiet"]
    assert main([*common, "--out", str(serial)]) == 0
    assert main([*common, "--out", str(parallel), "--workers", "2"]) == 0
    assert result_files(serial).keys() == {f"{n}.txt" for n in NAMES}
    assert result_files(parallel) == result_files(serial)
    assert not temporary_files(parallel)


class KillOnce(InputWorker):
    """A worker whose process dies in the middle of writing SYN-B's results, the first time
    (the marker file remembers it across the restart)."""

    def __init__(self, marker, *args):
        super().__init__(*args)
        self.marker = marker

    def __call__(self, task):
        if task.item.name == "SYN-B" and not self.marker.exists():
            self.marker.write_text("killed once")
            with atomic_write(task.plan.results) as tmp:
                tmp.write_text("1,1,10,10,")  # half a line, then the process is gone
                os._exit(1)
        return super().__call__(task)


def test_a_killed_worker_is_retried_and_leaves_no_partial_file(ray_instance, dataset, tmp_path):
    expected = serial_files(dataset, tmp_path / "serial")
    out = tmp_path / "parallel"
    tasks, config, options, run_options, settings = tasks_for(dataset, out)
    marker = tmp_path / "killed"
    make = functools.partial(KillOnce, marker, config, options, run_options)
    outcomes = track_many(tasks, make, PoolConfig(workers=2), settings, progress=False)
    assert marker.exists(), "the worker was never killed"
    assert sorted(o.name for o in outcomes) == list(NAMES)
    assert result_files(out) == expected
    assert not temporary_files(out)
    assert len((out / LEDGER_NAME).read_text().splitlines()) == len(NAMES)


def test_study_rows_on_two_workers_score_as_the_serial_study(ray_instance, tmp_path):
    """One task per study row: the rows train from the same seed on other processes and
    give the serial run's figures, in the table's order."""
    from helpers.objects import fake_objects
    from polycepta.study.metrics import Windows
    from polycepta.study.table import StudyConfig, run_study
    from polycepta.train.loop import TrainConfig

    train, validation = fake_objects(6, 20, seed=1), fake_objects(6, 20, seed=2)
    config = StudyConfig(
        gaps=(1, 3), windows=Windows(3, 10), train=TrainConfig(epochs=1, seed=5),
        rows=("raw", "reid", "full"),
    )  # fmt: skip

    def figures(result):
        return [(r.key, {g: m.similarity for g, m in r.gaps.items()}) for r in result.rows]

    serial = run_study(train, validation, config, tmp_path / "a", progress=False)
    parallel = run_study(
        train, validation, config, tmp_path / "b", progress=False, pool=PoolConfig(workers=2)
    )
    assert [k for k, _ in figures(parallel)] == ["raw", "reid", "full"]
    assert figures(parallel) == figures(serial)
    assert sorted(parallel.models) == ["full", "reid"]


def test_an_address_without_a_ray_head_is_refused_at_once(tmp_path, capsys):
    argv = ["track", str(tmp_path), "--ray-address", "127.0.0.1:1", "--out", str(tmp_path / "o")]
    assert main(argv) == 2  # before the inputs are read (tmp_path holds none)
    err = capsys.readouterr().err.strip()
    assert "--ray-address 127.0.0.1:1: no Ray head answers there" in err
    assert len(err.splitlines()) == 1
