"""A pool of workers for independent tasks: serial in this process, or Ray actors.

Each worker is built once by ``make_worker()`` (what the tasks share: a backbone, a model, a
sequence's embeddings) and then called once per task, ``worker(item) -> result``. With one
worker and no cluster address the tasks run here, one after another, without Ray; otherwise
each worker is a Ray actor (a process of its own) on a local Ray instance started on demand,
or on the cluster at ``address``. Tasks go to whichever worker is free; a worker that dies
(killed, out of memory, its machine gone) is restarted by Ray and its task run again, up to
``retries`` times (Ray's ``max_restarts`` / ``max_task_retries``). We do not schedule
ourselves: Ray does (tracking keeps a state per video, so the unit of work is a whole task,
never a frame).

On a cluster every machine needs polycepta installed and the same paths (a shared file
system) for the inputs and outputs.
"""

from __future__ import annotations

import math
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from polycepta.structures import PolyceptaError

RAY_INSTALL_HINT = "pip install 'polycepta[ray]' (Ray 2.9 or newer)"


@dataclass(frozen=True)
class PoolConfig:
    """Where tasks run.

    Attributes:
        workers: how many workers (processes) at once; 1 without ``address``: serial, here.
        address: an existing Ray cluster (``auto``, ``HOST:6379`` or ``ray://HOST:10001``);
            None: a local Ray instance, started when ``workers`` > 1 and stopped at the end.
        cpus_per_worker: CPUs Ray reserves for each worker (its threads should match).
        retries: how many times the task of a worker that died is run again.
    """

    workers: int = 1
    address: str | None = None
    cpus_per_worker: float = 1.0
    retries: int = 2

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise PolyceptaError(f"--workers must be at least 1, got {self.workers}")
        if not self.cpus_per_worker > 0 or self.retries < 0:
            raise PolyceptaError("cpus_per_worker must be > 0 and retries >= 0")

    @property
    def uses_ray(self) -> bool:
        return self.workers > 1 or self.address is not None


SERIAL = PoolConfig()  # the default: every task here, one after another


def require_ray():
    """The ``ray`` module, or a one-line error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise PolyceptaError(
            f"--workers / --ray-address run on Ray, which is not installed: {RAY_INSTALL_HINT}"
        ) from None
    return ray


class WorkerDied(PolyceptaError):
    """A task's worker died more often than the pool retries."""


def run_tasks(
    make_worker: Callable[[], Callable[[Any], Any]],
    items: Sequence,
    pool: PoolConfig = SERIAL,
) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, worker(items[index]))`` for every item, in the order they finish.

    ``make_worker`` is called once per worker (on Ray: pickled to each worker process). An
    exception a task raises is raised here with its own type and message (the other tasks
    are abandoned); closing the iterator early (Ctrl-C) stops the workers.
    """
    if not items:
        return
    if not pool.uses_ray:
        worker = make_worker()
        for index, item in enumerate(items):
            yield index, worker(item)
        return
    yield from _run_on_ray(make_worker, items, pool)


class _Actor:
    """A Ray worker: builds its worker once, then runs one task per call."""

    def __init__(self, make_worker: Callable[[], Callable[[Any], Any]]):
        self.worker = make_worker()

    def run(self, item):
        return self.worker(item)

    def pid(self) -> int:
        return os.getpid()


def _run_on_ray(make_worker, items: Sequence, pool: PoolConfig) -> Iterator[tuple[int, Any]]:
    ray = require_ray()
    started = _start_ray(ray, pool)
    actor_class = ray.remote(
        num_cpus=pool.cpus_per_worker,
        max_restarts=pool.retries,
        max_task_retries=pool.retries,
    )(_Actor)
    actors = [actor_class.remote(make_worker) for _ in range(min(pool.workers, len(items)))]
    queue = iter(enumerate(items))
    pending: dict = {}

    def submit(actor) -> None:
        for index, item in queue:
            pending[actor.run.remote(item)] = (index, actor)
            return

    try:
        for actor in actors:
            submit(actor)
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            index, actor = pending.pop(ref)
            result = _result(ray, ref, index, pool)
            submit(actor)
            yield index, result
    finally:
        for actor in actors:
            ray.kill(actor, no_restart=True)
        if started:
            ray.shutdown()


def _result(ray, ref, index: int, pool: PoolConfig):
    """``ray.get`` with the task's own exception (not Ray's wrapper and its traceback)."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = exc.cause
        raise cause if isinstance(cause, BaseException) else PolyceptaError(str(exc)) from None
    except ray.exceptions.RayActorError as exc:
        if getattr(exc, "_actor_init_failed", False):  # make_worker raised: say what it said
            lines = [line.strip() for line in str(getattr(exc, "error_msg", exc)).splitlines()]
            last = next((line for line in reversed(lines) if line), type(exc).__name__)
            raise PolyceptaError(f"a worker could not start: {last.split(': ', 1)[-1]}") from None
        raise WorkerDied(
            f"task {index + 1}: its worker died {pool.retries + 1} times "
            f"({type(exc).__name__}); not retried again"
        ) from None


def _start_ray(ray, pool: PoolConfig) -> bool:
    """Connect to ``pool.address``, or start a local instance big enough for the workers;
    False when Ray was already initialised by the caller (then it is left running)."""
    if ray.is_initialized():
        return False
    options: dict = {
        "include_dashboard": False,
        "log_to_driver": False,
        "logging_level": "ERROR",
    }
    if pool.address is None:
        cpus = math.ceil(pool.workers * pool.cpus_per_worker)
        options["num_cpus"] = max(os.cpu_count() or 1, cpus)
    else:
        check_reachable(pool.address)
    try:
        # "local": a new instance even where a cluster runs here (which --ray-address names).
        ray.init(address=pool.address or "local", **options)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        where = pool.address or "a local Ray instance"
        hint = (
            " (a cluster with token authentication needs RAY_AUTH_MODE=token and its token "
            "here too, as any Ray client)"
            if pool.address
            else ""
        )
        raise PolyceptaError(f"cannot start or reach {where}: {exc}{hint}") from None
    return True


_CONNECT_SECONDS = 10  # a head that does not answer in this long is not there


def check_reachable(address: str) -> None:
    """A one-line error for a ``HOST:PORT`` (or ``ray://HOST:PORT``) nobody listens on: Ray
    itself keeps retrying for minutes."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return  # "auto", or a form Ray resolves itself
    try:
        socket.create_connection((host, int(port)), timeout=_CONNECT_SECONDS).close()
    except OSError as exc:
        raise PolyceptaError(
            f"--ray-address {address}: no Ray head answers there ({exc.strerror or exc}); "
            "start one with `ray start --head` or check the address"
        ) from None
