"""Where Monte Carlo tasks run: this machine's cores (``local``) or a Dask cluster (``dask://HOST:PORT``).

Every study (``cenav eval``, ``cenav sweep``, ``cenav leaderboard``) submits its seeds through one
``TaskPool``: a ``concurrent.futures`` executor plus how many tasks it runs at once.  ``local`` is a
spawn-context process pool (one worker per core by default; in this process for ``--jobs 1``); ``dask``
is ``distributed.Client(address).get_executor()`` (the ``cluster`` extra: ``pip install 'cenav[cluster]'``).
A task is a chunk of seeds (``seed_chunks``), so that the per-task overhead stays small.  Results do
not depend on the executor or the chunking: every noise draw is keyed by the seed (common random numbers).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

from channel.common.errors import BadInput

LOCAL = "local"
_DASK = re.compile(r"^dask://(?P<host>\[[0-9A-Fa-f:]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})$")
TASKS_PER_WORKER = 4  # chunks per worker: small enough per-task overhead, still balanced at the end
CONNECT_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class ExecutorSpec:
    """A parsed ``--executor`` value.

    Attributes:
        kind: ``"local"`` or ``"dask"``.
        address: The scheduler's ``tcp://HOST:PORT`` (``dask`` only).
    """

    kind: str
    address: str | None = None

    def __str__(self) -> str:
        return LOCAL if self.address is None else "dask://" + self.address.removeprefix("tcp://")


LOCAL_EXECUTOR = ExecutorSpec(LOCAL)


def parse_executor(text: str) -> ExecutorSpec:
    """``"local"`` or ``"dask://HOST:PORT"`` → an ``ExecutorSpec``.

    Raises:
        BadInput: any other value, or a port outside 1..65535.
    """
    if text == LOCAL:
        return ExecutorSpec(LOCAL)
    m = _DASK.match(text)
    if m is None or not 1 <= int(m.group("port")) <= 65535:
        raise BadInput(f"--executor {text!r}: expected local or dask://HOST:PORT")
    return ExecutorSpec("dask", f"tcp://{m.group('host')}:{m.group('port')}")


def executor_arg(text: str) -> ExecutorSpec:
    """``--executor`` as an argparse type (a bad value is one line and exit 2)."""
    import argparse

    try:
        return parse_executor(text)
    except BadInput as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix(f"--executor {text!r}: ")) from None


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


class InlineExecutor(Executor):
    """Runs each task at once in this process (``--jobs 1``): no process start, easiest to debug."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        """Run ``fn(*args, **kwargs)`` now; the returned future holds its result or exception."""
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            future.set_exception(exc)
        return future


@dataclass
class TaskPool:
    """An open executor and how many tasks it runs at once.

    Attributes:
        executor: Where ``submit`` sends tasks.
        workers: Tasks that run at once (worker processes or Dask worker threads).
        remote: Whether tasks run on other machines (then they get no access to this machine's files).
        spec: The executor it was opened from.
    """

    executor: Executor
    workers: int
    remote: bool
    spec: ExecutorSpec


@contextmanager
def open_pool(spec: ExecutorSpec, jobs: int | None = None, tasks: int | None = None) -> Iterator[TaskPool]:
    """Open the executor of ``spec``; close it (and a Dask client) on exit.

    Args:
        spec: ``local`` or a Dask scheduler.
        jobs: Local worker processes (default: one per core); ignored by ``dask``.
        tasks: Tasks that will be submitted (a local pool starts no more workers than this).

    Raises:
        BadInput: the Dask scheduler cannot be reached, or the ``cluster`` extra is missing.
    """
    if spec.kind == LOCAL:
        workers = max(1, min(jobs or cores(), tasks or jobs or cores()))
        if workers == 1:
            yield TaskPool(InlineExecutor(), 1, False, spec)
            return
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            yield TaskPool(pool, workers, False, spec)
        return
    client = _dask_client(spec)
    try:
        threads = sum(client.nthreads().values())
        if threads == 0:
            raise BadInput(f"--executor {spec}: the scheduler has no workers (start some with `dask worker {spec.address}`)")
        yield TaskPool(client.get_executor(), threads, True, spec)
    finally:
        client.close()


def _dask_client(spec: ExecutorSpec) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise BadInput(f"--executor {spec}: needs the cluster extra (pip install 'cenav[cluster]')") from None
    try:
        return Client(spec.address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise BadInput(f"--executor {spec}: cannot reach the Dask scheduler ({exc.__class__.__name__})") from None


def seed_chunks(seeds: Sequence[int], workers: int, per_worker: int = TASKS_PER_WORKER) -> list[list[int]]:
    """Split ``seeds`` into consecutive chunks, about ``per_worker`` per worker (at least one seed each)."""
    if not seeds:
        return []
    size = max(1, math.ceil(len(seeds) / (max(1, workers) * per_worker)))
    return [list(seeds[i : i + size]) for i in range(0, len(seeds), size)]
