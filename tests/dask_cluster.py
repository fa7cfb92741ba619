"""A real ``dask scheduler`` and single-thread ``dask worker`` processes on loopback, for the Dask tests."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tests.conftest import REPO

DASK = shutil.which("dask") or str(Path(sys.executable).parent / "dask")
HANG_S = 300.0  # bounds a hang only


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listened on a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    """``dask ARGS`` in a session of its own, its output in ``log``."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    with log.open("wb") as fh:
        return subprocess.Popen([DASK, *args], stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=REPO,
                                start_new_session=True)  # fmt: skip


def kill(proc: subprocess.Popen[bytes]) -> None:
    """Kill the process and its whole group (a worker and its children)."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


@contextmanager
def local_cluster(
    tmp_path: Path, workers: int
) -> Iterator[tuple[str, list[subprocess.Popen[bytes]], subprocess.Popen[bytes]]]:
    """A scheduler and ``workers`` single-thread workers (no nanny), every worker connected; yields the
    ``dask://`` address, the workers and the scheduler, and kills them all at the end."""
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], tmp_path / "s.log")
    procs = [
        start(["worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", f"w{i}"],
              tmp_path / f"w{i}.log")
        for i in range(workers)
    ]  # fmt: skip
    try:
        with Client(address, timeout=HANG_S) as client:
            client.wait_for_workers(workers, timeout=HANG_S)
        yield f"dask://127.0.0.1:{port}", procs, scheduler
    finally:
        for proc in [*procs, scheduler]:
            kill(proc)
