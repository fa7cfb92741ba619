"""Lifetime of a distributed run's child processes: they never outlive their launcher, and never hang on exit.

A child of ``cenav run --mode distributed`` (the coordinator, every agent) calls ``guard_process`` first:

* its name shows in ``ps``/``pgrep`` (``PR_SET_NAME``);
* the kernel sends it SIGTERM when its launcher dies, whatever killed the launcher (``PR_SET_PDEATHSIG``),
  and a watchdog thread polls the parent pid as well (the death signal is tied to the thread that forked
  the child, and is lost if the launcher died before the child set it);
* SIGTERM, SIGHUP and SIGINT all raise ``KeyboardInterrupt`` in the main thread: the same orderly shutdown
  as Ctrl-C (leave the run, write the partial result);
* that shutdown is bounded: ``grace_s`` after the first signal (or after the launcher's death) the process
  ends with ``os._exit`` whatever it is waiting on, and ``finish`` ends it with ``os._exit`` once its main
  function returned, so Zenoh's threads can never hold up the interpreter's shutdown.

``bounded`` runs a call (a Zenoh close) with a deadline.  Linux only for the ``prctl`` parts; elsewhere they
do nothing and the watchdog still works.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from types import FrameType
from typing import NoReturn

_PR_SET_PDEATHSIG = 1
_PR_SET_NAME = 15
#: How often the watchdog looks at the parent pid, seconds.
WATCHDOG_PERIOD_S = 0.1
#: Exit status of a process ended by its shutdown deadline (as a shell reports SIGTERM).
DEADLINE_STATUS = 128 + int(signal.SIGTERM)

_guarded = threading.Event()
_shutting_down = threading.Event()


def _prctl(option: int, value: int | bytes) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return int(libc.prctl(option, value, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def set_process_name(name: str) -> None:
    """Show ``name`` (first 15 bytes) as the process name in ``ps -o comm``, ``top`` and ``pgrep``."""
    _prctl(_PR_SET_NAME, name.encode()[:15])


def flush_and_exit(status: int) -> NoReturn:
    """Flush stdout and stderr, then end the process at once (no interpreter shutdown, no thread joins)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(status)


def _deadline(grace_s: float, status: int) -> None:
    """End the process ``grace_s`` from now unless it ended before (a daemon timer)."""
    timer = threading.Timer(grace_s, flush_and_exit, args=(status,))
    timer.daemon = True
    timer.start()


def _begin_shutdown(grace_s: float, status: int) -> bool:
    """Start the bounded shutdown once; True the first time."""
    if _shutting_down.is_set():
        return False
    _shutting_down.set()
    _deadline(grace_s, status)
    return True


def _on_signal(grace_s: float) -> Callable[[int, FrameType | None], None]:
    def handler(signum: int, _frame: FrameType | None) -> None:
        if not _begin_shutdown(grace_s, 128 + signum):
            flush_and_exit(128 + signum)  # a second signal: leave now
        raise KeyboardInterrupt

    return handler


def _watch_parent(parent_pid: int, grace_s: float) -> None:
    while os.getppid() == parent_pid:
        time.sleep(WATCHDOG_PERIOD_S)
    print("cenav: the launching process is gone; leaving", file=sys.stderr)
    if _begin_shutdown(grace_s, DEADLINE_STATUS):
        with contextlib.suppress(OSError):
            os.kill(os.getpid(), signal.SIGTERM)  # the handler raises KeyboardInterrupt in the main thread


def guard_process(title: str, parent_pid: int | None, grace_s: float = 4.0) -> None:
    """Name this process, tie its life to ``parent_pid`` and bound its shutdown (see the module docstring).

    Call it from the main thread, early.

    Args:
        title: Process name for ``ps``.
        parent_pid: The launcher's pid, or ``None`` for a process started by hand (no parent tie).
        grace_s: Longest orderly shutdown after a signal or the launcher's death, seconds.

    Raises:
        SystemExit: the launcher died before this call (status 1).
    """
    set_process_name(title)
    handler = _on_signal(grace_s)
    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(sig, handler)
    _guarded.set()
    if parent_pid is None:
        return
    _prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
    if os.getppid() != parent_pid:  # the launcher died before the death signal was set
        raise SystemExit(1)
    threading.Thread(
        target=_watch_parent, args=(parent_pid, grace_s), name="cenav-parent-watchdog", daemon=True
    ).start()


def interrupt_on_signals() -> None:
    """Make SIGTERM and SIGHUP raise ``KeyboardInterrupt``, as Ctrl-C does (the launcher's own shutdown)."""

    def handler(_signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    for sig in (signal.SIGTERM, signal.SIGHUP):
        with contextlib.suppress(ValueError):  # not the main thread: leave the handlers alone
            signal.signal(sig, handler)


def finish(status: int) -> int:
    """End a guarded process with ``status`` now (``os._exit``); return ``status`` in any other process."""
    if _guarded.is_set():
        flush_and_exit(status)
    return status


def bounded(call: Callable[[], object], timeout_s: float) -> bool:
    """Run ``call()`` in a daemon thread; True if it returned within ``timeout_s`` (its errors are ignored)."""
    done = threading.Event()

    def run() -> None:
        with contextlib.suppress(Exception):
            call()
        done.set()

    threading.Thread(target=run, name="cenav-bounded", daemon=True).start()
    return done.wait(timeout_s)
