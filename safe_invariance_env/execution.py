"""Where batches of independent jobs run: a local process pool (default) or Ray tasks.

:func:`run_jobs` maps a picklable function over picklable jobs and returns the results in
job order, whatever order they finish in; a tqdm bar counts jobs as they complete. A job
that raises does not stop the others: once every job has ended, :class:`JobsFailedError`
names each failed job (its description: seeds and settings) and its error, and carries the
results of the rest.

Backends (:data:`BACKENDS`):

- ``local``: ``workers`` spawned processes (1: in this process, no pool). No dependency.
- ``ray``: one Ray task per job (``pip install -e ".[ray]"``). Without ``address`` a
  local Ray with ``workers`` CPUs starts on first use; ``address`` (``auto``,
  ``HOST:PORT`` or ``ray://HOST:PORT``) joins an existing cluster, which runs as many jobs
  at once as it has CPUs and gets this package's source shipped to its workers (the
  dependencies must be installed on its nodes). A Ray already initialised in this process
  (e.g. by a test fixture) is used as it is.
"""

from __future__ import annotations

import logging
import re
import socket
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, TypeVar

from safe_invariance_env.errors import ConfigError, JobsFailedError, UnknownNameError

__all__ = ["BACKENDS", "Backend", "run_jobs"]

#: The execution backends, the default first.
BACKENDS = ("local", "ray")
#: ``--address`` of every command that takes ``--backend``.
ADDRESS_HELP = (
    "with --backend ray: an existing Ray cluster (auto, HOST:PORT, ray://HOST:PORT;"
    " default: start a local Ray with --workers CPUs)"
)
_ADDRESS = re.compile(r"auto|(ray://)?[A-Za-z0-9][A-Za-z0-9.\-]*:\d{1,5}")

JobT = TypeVar("JobT")
ResultT = TypeVar("ResultT")


@dataclass(frozen=True)
class Backend:
    """An execution backend: its name, the jobs to run at once on this machine and, for
    Ray, the address of an existing cluster (None: start a local Ray)."""

    name: str = "local"
    workers: int = 2
    address: str | None = None

    def __post_init__(self) -> None:
        if self.name not in BACKENDS:
            raise UnknownNameError(f"backend: unknown backend {self.name!r}; valid: {BACKENDS}")
        if not isinstance(self.workers, int) or self.workers < 1:
            raise ConfigError(f"workers: expected an integer >= 1, got {self.workers!r}")
        if self.address is not None:
            if self.name != "ray":
                raise ConfigError(
                    f"address: only the 'ray' backend joins a cluster, got backend "
                    f"{self.name!r} with address {self.address!r}"
                )
            if not _ADDRESS.fullmatch(self.address):
                raise ConfigError(
                    f"address: expected 'auto', HOST:PORT or ray://HOST:PORT, got {self.address!r}"
                )


def connect_ray(backend: Backend) -> Any:
    """The ``ray`` module, initialised for ``backend`` unless it already is."""
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "backend 'ray': Ray is not installed; expected it from pip install -e '.[ray]'"
        ) from None
    if ray.is_initialized():
        return ray
    if backend.address is None:
        ray.init(num_cpus=backend.workers, include_dashboard=False, logging_level=logging.WARNING)
        return ray
    _check_reachable(backend.address)
    package = Path(__file__).resolve().parent  # this package's source, for the workers
    try:
        ray.init(
            address=backend.address,
            runtime_env={"py_modules": [str(package)]},
            logging_level=logging.WARNING,
        )
    except (ConnectionError, RuntimeError, ValueError) as error:
        raise ConfigError(
            f"address: could not join a Ray cluster at {backend.address!r}: {error}"
        ) from None
    return ray


def _check_reachable(address: str, seconds: float = 5.0) -> None:
    """Refuse a HOST:PORT nothing listens on in one line (Ray itself retries for minutes)."""
    if address == "auto":
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=seconds).close()
    except OSError as error:
        raise ConfigError(
            f"address: no Ray cluster answers at {address!r} ({error}); expected the head "
            "node's HOST:PORT of `ray start --head` (6379; ray://HOST:10001 for Ray Client)"
        ) from None


def run_jobs(
    function: Callable[[JobT], ResultT],
    jobs: Sequence[JobT],
    backend: Backend,
    describe: Callable[[JobT], str] = repr,
    progress: bool = True,
    label: str = "jobs",
) -> list[ResultT]:
    """``[function(job) for job in jobs]`` on ``backend``; see the module docstring.

    ``describe(job)`` names a failed job in :class:`JobsFailedError`; ``label`` is the
    progress bar's title.
    """
    from tqdm import tqdm

    results: list[Any] = [None] * len(jobs)
    failures: dict[int, str] = {}
    with tqdm(total=len(jobs), desc=label, unit="job", disable=not progress) as bar:
        if backend.name == "ray":
            _run_on_ray(function, jobs, backend, results, failures, bar.update)
        elif backend.workers <= 1:
            for index, job in enumerate(jobs):
                try:
                    results[index] = function(job)
                except Exception as error:
                    failures[index] = _error_text(error)
                bar.update()
        else:
            with ProcessPoolExecutor(backend.workers, mp_context=get_context("spawn")) as pool:
                futures: dict[Future, int] = {
                    pool.submit(function, job): index for index, job in enumerate(jobs)
                }
                for future in as_completed(futures):
                    raised = future.exception()
                    if raised is None:
                        results[futures[future]] = future.result()
                    else:
                        failures[futures[future]] = _error_text(raised)
                    bar.update()
    if failures:
        described = [(describe(jobs[index]), failures[index]) for index in sorted(failures)]
        raise JobsFailedError.of(label, results, described)
    return results


def _run_on_ray(
    function: Callable[[Any], Any],
    jobs: Sequence[Any],
    backend: Backend,
    results: list[Any],
    failures: dict[int, str],
    advance: Callable[[], Any],
) -> None:
    ray = connect_ray(backend)
    task = ray.remote(num_cpus=1, max_retries=0)(function)
    pending = {task.remote(job): index for index, job in enumerate(jobs)}
    while pending:
        [ready], _ = ray.wait(list(pending), num_returns=1)
        index = pending.pop(ready)
        try:
            results[index] = ray.get(ready)
        except ray.exceptions.RayTaskError as error:
            failures[index] = _error_text(error.cause or error)
        except ray.exceptions.RayError as error:  # a worker died, a node was lost, …
            failures[index] = _error_text(error)
        advance()


def _error_text(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}"
