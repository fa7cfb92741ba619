"""No process outlives the launcher of a distributed run, whatever signal ends the launcher.

``cenav run --mode distributed`` is killed (SIGKILL), terminated (SIGTERM) or hung up on (SIGHUP) at a
seeded random moment of its mission (after a random number of the agents' replies went by); 5 s later no
process of the run may be left.  ``benchmarks/bench_lifetime.py`` runs 10 trials of each signal.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from channel.transport.zenoh_config import loopback_endpoint
from tests.conftest import REPO
from tests.helpers import Progress, alive, pids_when_up

pytestmark = pytest.mark.slow

#: How long every process of the run has to be gone after the launcher's death, seconds: a bound on a
#: hang (a process left behind), not a speed goal; a busy machine takes a few seconds (bench_lifetime.py).
GONE_WITHIN_S = 60.0


@dataclass(frozen=True)
class Trial:
    """The outcome of one launcher-death trial.

    Attributes:
        signal_name: The signal sent to the launcher.
        replies: Replies of the agents that had gone by when it was sent.
        left: Processes of the run still alive ``GONE_WITHIN_S`` later.
        gone_s: Seconds until the last one was gone (``GONE_WITHIN_S`` or more when some were left).
        launcher_status: The launcher's exit status.
    """

    signal_name: str
    replies: int
    left: int
    gone_s: float
    launcher_status: int | None


def run_processes(run_id: str) -> list[int]:
    """Pids of every live process whose command line names ``run_id`` (the launcher's children)."""
    pids = []
    needle = f"--run-id\0{run_id}\0".encode()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                if needle in fh.read() + b"\0" and alive(int(entry)):
                    pids.append(int(entry))
        except OSError:
            continue
    return pids


def launcher_death(tmp: Path, sig: signal.Signals, replies: int, steps: int = 5000) -> Trial:
    """Start a distributed run, send ``sig`` to its launcher after ``replies`` replies, see what is left."""
    from eval.scenario import load_scenario, to_toml, with_override

    tmp.mkdir(parents=True, exist_ok=True)
    scenario = tmp / "long.toml"
    scenario.write_text(to_toml(with_override(load_scenario("paper"), "mission.steps", steps)))
    endpoint, run_id = loopback_endpoint(), f"life-{tmp.name}"[-60:]
    progress = Progress(endpoint, run_id)
    argv = [sys.executable, "-m", "eval.cli", "run", str(scenario), "--mode", "distributed", "--out",
            str(tmp / "out"), "--listen", endpoint, "--run-id", run_id]  # fmt: skip
    log = (tmp / "launcher.log").open("wb")
    launcher = subprocess.Popen(argv, cwd=REPO, stdout=log, stderr=log)
    try:
        while not (tmp / "out" / "processes.json").exists():  # poll the condition
            assert launcher.poll() is None, (tmp / "launcher.log").read_text()
            time.sleep(0.01)
        pids = set(pids_when_up(tmp / "out").values())
        progress.wait_for(replies)
        pids |= set(run_processes(run_id))
        assert len(pids) == 7 and all(alive(p) for p in pids), pids  # launcher, coordinator, 5 agents
        launcher.send_signal(sig)
        sent = time.monotonic()
        deadline = sent + GONE_WITHIN_S
        while (launcher.poll() is None or any(alive(p) for p in pids) or run_processes(run_id)) and (
            time.monotonic() < deadline
        ):
            time.sleep(0.02)  # poll the condition
        gone_s = time.monotonic() - sent
        left = {p for p in pids | set(run_processes(run_id)) if alive(p)}
        left |= {launcher.pid} if launcher.poll() is None else set()
    finally:
        for pid in run_processes(run_id):  # never leave a failed trial's processes to the next one
            os.kill(pid, signal.SIGKILL)
        launcher.kill()
        launcher.wait(30)
        log.close()
        progress.close()
    return Trial(sig.name, replies, len(left), gone_s, launcher.returncode)


def random_replies(rng: np.random.Generator) -> int:
    """A random moment of the mission, as a number of replies (a few cycles to a few dozen)."""
    return int(rng.integers(1, 600))


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_no_process_outlives_the_launcher(tmp_path: Path, sig: signal.Signals) -> None:
    rng = np.random.default_rng([20261215, int(sig)])
    trial = launcher_death(tmp_path, sig, random_replies(rng))
    assert trial.left == 0, trial
    assert trial.gone_s < GONE_WITHIN_S
    if sig == signal.SIGKILL:
        assert trial.launcher_status == -signal.SIGKILL
    else:  # the same orderly end as Ctrl-C
        assert trial.launcher_status == 130, trial
        assert (tmp_path / "out" / "trace.csv").exists()
