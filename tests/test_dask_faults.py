"""Dask faults with a real ``dask scheduler`` and ``dask worker`` processes on loopback.

A worker killed mid-study: its tasks move to the other worker and the result equals the local one.  Every
worker killed: exit 1 and one line, within ``NO_WORKER_GRACE_S`` and a few health checks (about 15 s).  An
unreachable scheduler: one line naming the cause.  Each test acts once the progress bar shows a finished
seed (a signal, not a sleep).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from common.errors import BadInput
from eval.executor import open_pool, parse_executor
from eval.montecarlo import evaluate, seed_list
from eval.scenario import load_scenario
from tests.conftest import REPO
from tests.dask_cluster import HANG_S, free_port, kill, local_cluster

pytest.importorskip("distributed")
_SEED_DONE = re.compile(rb"\b[1-9][0-9]*/[0-9]+ \[")
STUDY = ["eval", "paper", "--methods", "straight", "--seeds", "24", "--out"]


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A ``dask scheduler`` and two single-thread ``dask worker`` processes (no nanny); yields the
    ``dask://`` address and the processes, the scheduler last."""
    with local_cluster(tmp_path, 2) as (address, workers, scheduler):
        yield address, [*workers, scheduler]


def _study_until_a_seed(argv: list[str]) -> tuple[subprocess.Popen[bytes], bytes]:
    proc = subprocess.Popen([sys.executable, "-m", "eval.cli", *argv], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, cwd=REPO, env=dict(os.environ, PYTHONUNBUFFERED="1"))  # fmt: skip
    assert proc.stderr is not None
    seen = b""
    while not _SEED_DONE.search(seen):
        chunk = proc.stderr.read1(4096)
        assert chunk, seen.decode(errors="replace")
        seen += chunk
    return proc, seen


def test_a_killed_worker_loses_nothing(cluster: tuple[str, list[subprocess.Popen[bytes]]], tmp_path: Path) -> None:
    address, (worker, *_) = cluster
    out = tmp_path / "dask"
    proc, seen = _study_until_a_seed([*STUDY, str(out), "--executor", address])
    kill(worker)
    err = (seen + proc.communicate(timeout=HANG_S)[1]).decode(errors="replace")
    assert proc.returncode == 0 and "Traceback" not in err, err
    paper = load_scenario("paper")
    local = evaluate(paper, ["straight"], seed_list(paper, 24), jobs=1, progress=False)
    written = json.loads((out / "metrics.json").read_text())
    assert written["seeds"] == local["seeds"] and "partial" not in written
    assert written["methods"] == json.loads(json.dumps(local["methods"]))  # the same numbers as on this machine


def test_every_worker_killed_is_one_line_exit_1(cluster: tuple[str, list[subprocess.Popen[bytes]]], tmp_path: Path) -> None:
    address, processes = cluster
    proc, _ = _study_until_a_seed([*STUDY, str(tmp_path / "o"), "--executor", address, "--seeds", "300"])
    start = time.monotonic()
    for worker in processes[:-1]:
        kill(worker)
    rest = proc.communicate(timeout=HANG_S)[1]
    print(f"exit {time.monotonic() - start:.1f} s after the last worker died")
    lines = [ln for ln in rest.decode(errors="replace").splitlines() if ln.startswith("cenav")]
    assert proc.returncode == 1, rest.decode(errors="replace")
    assert "Traceback" not in rest.decode(errors="replace")
    assert len(lines) == 1 and "every Dask worker is gone" in lines[0], lines


def test_a_scheduler_that_is_gone_is_one_line_exit_1(cluster: tuple[str, list[subprocess.Popen[bytes]]], tmp_path: Path) -> None:
    address, processes = cluster
    proc, _ = _study_until_a_seed([*STUDY, str(tmp_path / "o"), "--executor", address, "--seeds", "300"])
    kill(processes[-1])  # the scheduler
    rest = proc.communicate(timeout=HANG_S)[1].decode(errors="replace")
    lines = [ln for ln in rest.splitlines() if ln.startswith("cenav")]
    assert proc.returncode == 1 and "Traceback" not in rest, rest
    assert len(lines) == 1 and "Dask" in lines[0], lines


def test_an_unreachable_scheduler_names_the_cause() -> None:
    port = free_port()  # nothing listens there
    refused = pytest.raises(BadInput, match=r"cannot reach the Dask scheduler: Connection refused")
    with refused, open_pool(parse_executor(f"dask://127.0.0.1:{port}")):
        pass
    unknown = pytest.raises(BadInput, match=r"cannot reach the Dask scheduler: unknown host")
    with unknown, open_pool(parse_executor("dask://no-such-host.invalid:8786")):
        pass
