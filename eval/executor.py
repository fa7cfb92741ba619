"""Where Monte Carlo tasks run: this machine's cores (``local``) or a Dask cluster (``dask://HOST:PORT``).

Every study (``cenav eval``, ``cenav sweep``, ``cenav leaderboard``) submits its seeds through one
``TaskPool``: a ``concurrent.futures`` executor plus how many tasks it runs at once.  ``local`` is a
spawn-context process pool (one worker per core by default; in this process for ``--jobs 1``); ``dask``
is ``distributed.Client(address).get_executor()`` (the ``cluster`` extra: ``pip install 'cenav[cluster]'``).
A task is a chunk of seeds (``seed_chunks``).  Results do not depend on the executor or the chunking:
every noise draw is keyed by the seed (common random numbers).

A local worker imports nothing from the working directory: multiprocessing starts its helpers with
``python -c``, which would put the working directory first on ``sys.path`` (a ``signal.py`` there would run
before any cenav code), so every process of the pool, and its resource tracker, starts with
``PYTHONSAFEPATH=1`` (Python's ``-P``); it then takes this process's ``sys.path``.  A worker ignores Ctrl-C:
the parent stops it (``TaskPool.stop``), so an interrupted study prints no traceback from its workers.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing.context import SpawnContext, SpawnProcess
from typing import Any

from common.errors import BadInput, RunFailed

LOCAL = "local"
_DASK = re.compile(r"^dask://(?P<host>\[[0-9A-Fa-f:]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})$")
MAX_TASKS = 10_000  # tasks of one study at most: beyond, a task is a chunk of several seeds
CONNECT_TIMEOUT_S = 10.0
RETRIES = 2  # a Dask task that failed is run again this often (a lost worker's tasks move on their own)
POLL_S = 0.1  # how often a study waiting on its tasks looks for a deferred Ctrl-C
HEALTH_PERIOD_S = 1.0  # how often a study waiting on its tasks asks whether the pool can still run them
HEALTH_TIMEOUT_S = 5.0  # longest wait for the Dask scheduler's answer
NO_WORKER_GRACE_S = 10.0  # how long a Dask cluster may have no worker (a nanny restarting one) before the study fails
STOP_TIMEOUT_S = 2.0  # how long a stopped worker may take to end before it is killed
_ENVIRON_LOCK = threading.Lock()


@contextmanager
def safe_import_path() -> Iterator[None]:
    """While inside, Python processes started from here do not put their working directory on ``sys.path``.

    Sets ``PYTHONSAFEPATH=1`` (Python's ``-P``) in this process's environment and restores it on exit;
    one thread at a time.
    """
    with _ENVIRON_LOCK:
        before = os.environ.get("PYTHONSAFEPATH")
        os.environ["PYTHONSAFEPATH"] = "1"
        try:
            yield
        finally:
            if before is None:
                del os.environ["PYTHONSAFEPATH"]
            else:
                os.environ["PYTHONSAFEPATH"] = before


class Interruption:
    """A Ctrl-C (SIGINT, SIGTERM or SIGHUP) noted by ``deferred_interrupt``, raised where it is safe."""

    def __init__(self) -> None:
        self.event = threading.Event()

    def note(self, _signum: int, _frame: Any) -> None:
        """The signal handler: note the signal, raise nothing."""
        self.event.set()

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if a signal was noted."""
        if self.event.is_set():
            raise KeyboardInterrupt


@contextmanager
def deferred_interrupt(enabled: bool = True) -> Iterator[Interruption]:
    """While inside, Ctrl-C is noted instead of raised; the caller raises it with ``check()`` where it holds
    no lock.

    A ``KeyboardInterrupt`` raised inside ``concurrent.futures.wait`` (or a pool's ``submit``) can leave a
    future's lock taken, and the pool's manager thread then blocks the interpreter's exit for ever.  Only
    handlers that Python runs (the default Ctrl-C, the CLI's SIGTERM and SIGHUP) are replaced, and only in the
    main thread; ``enabled=False`` (a study that runs in this thread) changes nothing.
    """
    noted = Interruption()
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield noted
        return
    signals = [sig for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP) if callable(signal.getsignal(sig))]
    before = {sig: signal.getsignal(sig) for sig in signals}
    for sig in signals:
        signal.signal(sig, noted.note)
    try:
        yield noted
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
    noted.check()  # a signal noted on the way out


def _ignore_interrupt() -> None:
    """A local worker's initialiser: Ctrl-C (sent to the whole terminal's process group) is the parent's."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _SafeSpawnProcess(SpawnProcess):
    """A spawned process that starts with a safe import path."""

    def start(self) -> None:
        """Start the process with ``PYTHONSAFEPATH=1``."""
        with safe_import_path():
            super().start()


class SafeSpawnContext(SpawnContext):
    """The spawn start method, every process started with a safe import path; it keeps the processes it made.

    Attributes:
        started: Every process this context has made, in order.
    """

    def __init__(self) -> None:
        super().__init__()
        self.started: list[SpawnProcess] = []

    def Process(self, *args: Any, **kwargs: Any) -> SpawnProcess:  # type: ignore[override]
        """A new process (not started yet) that starts with a safe import path."""
        process = _SafeSpawnProcess(*args, **kwargs)
        self.started.append(process)
        return process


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
        except Exception as exc:  # Ctrl-C is not the task's outcome: it stops the study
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
        stop: Cancel what has not started and end the running tasks now (on Ctrl-C): local workers are
            terminated; a Dask pool's futures are cancelled.
        health: Why the pool can no longer run tasks (the Dask scheduler gone, no worker left for
            ``NO_WORKER_GRACE_S``), or ``None``; asked every ``HEALTH_PERIOD_S`` while a study waits.
    """

    executor: Executor
    workers: int
    remote: bool
    spec: ExecutorSpec
    stop: Callable[[], None] = field(default=lambda: None)
    health: Callable[[], str | None] = field(default=lambda: None)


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
        with open_processes(workers) as pool:
            yield pool
        return
    with _quiet_dask_logs():
        yield from _dask_pool(spec)


@contextmanager
def open_processes(workers: int) -> Iterator[TaskPool]:
    """A local pool of ``workers`` spawned processes, even for one (``open_pool`` runs one inline)."""
    context = SafeSpawnContext()
    with _process_pool(workers, context) as pool:
        yield TaskPool(pool, workers, False, LOCAL_EXECUTOR, lambda: _stop_local(pool, context))


def _dask_pool(spec: ExecutorSpec) -> Iterator[TaskPool]:
    """``open_pool``'s Dask half: a client of the scheduler, closed on exit."""
    client = _dask_client(spec)
    try:
        threads = sum(client.nthreads().values())
        if threads == 0:
            raise BadInput(f"--executor {spec}: the scheduler has no workers (start some with `dask worker {spec.address}`)")
        executor = DaskExecutor(client)
        yield TaskPool(executor, threads, True, spec, executor.cancel, DaskHealth(client, spec))
    finally:
        with contextlib.suppress(Exception):  # a scheduler that is gone cannot be told goodbye
            client.close(timeout=HEALTH_TIMEOUT_S)


@contextmanager
def _process_pool(workers: int, context: SafeSpawnContext) -> Iterator[ProcessPoolExecutor]:
    """A spawn pool of ``workers`` processes that ignore Ctrl-C, each started with a safe import path.

    The pool is created with a safe import path too: creating it starts multiprocessing's resource tracker.
    """
    with safe_import_path():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_ignore_interrupt)
    with pool:
        yield pool


def _stop_local(pool: ProcessPoolExecutor, context: SafeSpawnContext) -> None:
    """Cancel the pending tasks and end the workers now (terminate, then kill after ``STOP_TIMEOUT_S``)."""
    processes = list(context.started)
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(STOP_TIMEOUT_S)
        if process.is_alive():
            process.kill()
            process.join()


@contextmanager
def _quiet_dask_logs() -> Iterator[None]:
    """Silence ``distributed``'s own log (its tracebacks of a lost connection) while a study runs, and after
    one that failed: a fault is said once, in the study's one line."""
    import logging

    with contextlib.suppress(ImportError):  # its import configures its loggers: silence them after it
        import distributed  # noqa: F401
    names = [n for n in list(logging.root.manager.loggerDict) if n == "distributed" or n.startswith("distributed.")]
    loggers = [logging.getLogger(n) for n in {"distributed", *names}]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    yield  # a study that failed leaves them quiet: the client's thread may still log its reconnects
    for logger, level in zip(loggers, levels, strict=True):
        logger.setLevel(level)


def _dask_client(spec: ExecutorSpec) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise BadInput(f"--executor {spec}: needs the cluster extra (pip install 'cenav[cluster]')") from None
    _probe_scheduler(spec)
    try:
        return Client(spec.address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise BadInput(f"--executor {spec}: cannot reach the Dask scheduler ({exc.__class__.__name__})") from None


def _probe_scheduler(spec: ExecutorSpec) -> None:
    """Open a TCP connection to the scheduler's port first, so that a failure names its cause at once.

    Raises:
        BadInput: the name does not resolve, the connection is refused, or nothing answers in
            ``CONNECT_TIMEOUT_S``.
    """
    import socket

    host, _, port = (spec.address or "").removeprefix("tcp://").rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except socket.gaierror as exc:
        raise BadInput(f"--executor {spec}: cannot reach the Dask scheduler: unknown host ({exc.strerror})") from None
    except TimeoutError:
        raise BadInput(
            f"--executor {spec}: cannot reach the Dask scheduler: no answer within {CONNECT_TIMEOUT_S:g} s"
        ) from None
    except OSError as exc:
        raise BadInput(
            f"--executor {spec}: cannot reach the Dask scheduler: {exc.strerror or type(exc).__name__}"
            " (is `dask scheduler` running there?)"
        ) from None


class DaskExecutor(Executor):
    """Tasks on a Dask cluster as ``concurrent.futures`` futures.

    A task whose worker is lost is run again on another worker by the scheduler (up to its
    ``allowed-failures``); one that raised is retried ``RETRIES`` times.  A task the cluster could not run
    (its workers kept dying, or it was cancelled or lost) ends in ``RunFailed``, one line.
    """

    def __init__(self, client: Any) -> None:
        self.client = client
        self.tasks: list[Any] = []

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        """Submit ``fn(*args, **kwargs)`` (not pure: every call runs); return its future."""
        out: Future[Any] = Future()
        out.set_running_or_notify_cancel()
        task = self.client.submit(fn, *args, retries=RETRIES, pure=False, **kwargs)
        self.tasks.append(task)
        task.add_done_callback(lambda done: _settle(done, out))
        return out

    def cancel(self) -> None:
        """Cancel every task not finished yet (on Ctrl-C, or when the cluster failed)."""
        with contextlib.suppress(Exception):
            self.client.cancel([t for t in self.tasks if not t.done()], force=True)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Cancel the unfinished tasks if asked; the client is closed by ``open_pool``."""
        if cancel_futures:
            self.cancel()


def _settle(task: Any, out: Future[Any]) -> None:
    """Carry a finished Dask task's outcome to ``out`` (in a thread of the client's)."""
    if out.done():
        return
    try:
        if task.status == "finished":
            out.set_result(task.result())
            return
        error = task.exception() if task.status == "error" else None
    except BaseException as exc:  # the result could not be fetched: the cluster lost it
        out.set_exception(RunFailed(f"a Dask task's result was lost ({type(exc).__name__}: {exc})"))
        return
    if error is not None and type(error).__name__ != "KilledWorker":
        out.set_exception(error)  # the task itself raised (after RETRIES tries): its own error
    else:
        reason = (
            "its workers kept dying" if error is not None
            else "the scheduler cancelled it, or is gone" if task.status == "cancelled"
            else f"it was {task.status}"
        )  # fmt: skip
        out.set_exception(RunFailed(f"the Dask cluster could not run a task ({reason})"))


class DaskHealth:
    """Whether a Dask cluster can still run a study's tasks (``TaskPool.health``).

    A fault must last ``NO_WORKER_GRACE_S`` before it ends the study: a nanny may restart a worker, and a
    busy scheduler may answer late.
    """

    def __init__(self, client: Any, spec: ExecutorSpec) -> None:
        self.client, self.spec = client, spec
        self.trouble_since: float | None = None

    def __call__(self) -> str | None:
        """Why the cluster cannot go on (scheduler gone, no worker, for ``NO_WORKER_GRACE_S``), or ``None``."""
        import time

        try:
            threads = sum(self.client.nthreads(callback_timeout=HEALTH_TIMEOUT_S).values())
            trouble = None if threads else f"every Dask worker is gone (none for {NO_WORKER_GRACE_S:g} s)"
        except Exception as exc:
            trouble = f"lost the Dask scheduler (no answer for {NO_WORKER_GRACE_S:g} s: {type(exc).__name__})"
        if trouble is None:
            self.trouble_since = None
            return None
        now = time.monotonic()
        self.trouble_since = self.trouble_since or now
        return f"--executor {self.spec}: {trouble}" if now - self.trouble_since >= NO_WORKER_GRACE_S else None


def seed_chunks(seeds: Sequence[int], max_tasks: int = MAX_TASKS) -> list[list[int]]:
    """Split ``seeds`` into consecutive chunks: one seed each (so progress and an interrupted study's result
    are per seed), or equal chunks where ``seeds`` outnumber ``max_tasks``."""
    if not seeds:
        return []
    size = max(1, math.ceil(len(seeds) / max(1, max_tasks)))
    return [list(seeds[i : i + size]) for i in range(0, len(seeds), size)]
