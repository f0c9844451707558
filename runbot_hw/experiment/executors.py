"""Where the experiments' trials run: :class:`ProcessExecutor` spreads them over local
cores, :class:`RayExecutor` over a Ray cluster (``--cluster``) with the same ``map``; results
come back in submission order, so a seeded experiment gives the same table on either."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol, TypeVar

from runbot_hw.errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")


class Executor(Protocol):
    """Anything that maps a function over items, results in order."""

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]: ...


class ProcessExecutor:
    """Trials over local processes, results in submission order."""

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, jobs)

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        if self.jobs == 1:
            yield from map(fn, items)
            return
        with ProcessPoolExecutor(self.jobs) as pool:
            yield from pool.map(fn, items, chunksize=1)


def _run_batch(fn: Callable[[T], R], items: list[T]) -> list[R]:
    return [fn(item) for item in items]


def _reachable(address: str, timeout_s: float = 5.0) -> None:
    """A ``[ray://]HOST:PORT`` that nothing answers is refused at once: Ray itself retries
    for minutes."""
    import socket

    if address in ("local", "auto"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        raise ConfigError(f"--cluster {address!r}: want ray://HOST:PORT, HOST:PORT, auto or "
                          "local")
    try:
        socket.create_connection((host, int(port)), timeout_s).close()
    except OSError as exc:
        raise ConfigError(f"--cluster {address}: cannot connect: "
                          f"{exc.strerror or exc}") from None


class RayExecutor:
    """Trials as Ray tasks on a cluster (``ray`` from the ``cluster`` extra), results in
    submission order and, trials being seeded, equal to :class:`ProcessExecutor`'s.

    Trials are batched so a task is about a second or more of work (a trial is 0.1–2 s):
    ``batch`` per task, by default enough for four tasks per CPU of the cluster. The
    cluster's nodes need this project's dependencies (MuJoCo, numpy, ...); this project's
    own code goes with the tasks (``py_modules``), so they run exactly this version.
    ``address`` is a Ray address (``ray://HOST:10001``, ``auto``), or ``local`` for a Ray
    instance on this machine; ``modules``: more packages the tasks' functions live in."""

    def __init__(self, address: str, batch: int | None = None,
                 modules: Sequence[ModuleType] = ()) -> None:
        try:
            import ray
        except ImportError:
            raise ConfigError("--cluster needs ray, which is not installed "
                              "(pip install 'runbot_hw[cluster]')") from None
        import firmware_io
        import runbot_hw

        self._ray = ray
        self.batch = batch
        _reachable(address)
        env = {"py_modules": [Path(m.__file__ or "").parent
                              for m in (runbot_hw, firmware_io, *modules)]}
        try:
            if not ray.is_initialized():
                ray.init(address=None if address == "local" else address,
                         runtime_env=env, include_dashboard=False, log_to_driver=False,
                         logging_level=logging.ERROR)
            self.cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        except (ConnectionError, RuntimeError, ValueError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConfigError(f"--cluster {address}: cannot connect: {first}") from None
        self._task: Any = ray.remote(_run_batch)

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        todo = list(items)
        size = self.batch or max(1, -(-len(todo) // (4 * self.cpus)))
        futures = [self._task.remote(fn, todo[i:i + size]) for i in range(0, len(todo), size)]
        for future in futures:
            yield from self._ray.get(future)

    def close(self) -> None:
        self._ray.shutdown()
