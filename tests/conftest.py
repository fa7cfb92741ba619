"""Shared fixtures."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from eval.scenario import Scenario, load_scenario

REPO = Path(__file__).resolve().parents[1]

# A suite started in the background by a non-interactive shell (``cmd &``, nohup) inherits SIGINT ignored,
# and so would every process it starts: they would ignore the Ctrl-C that the interrupt tests send.  A caught
# signal is reset to its default at exec, so catching it here gives those processes what a terminal gives.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def paper() -> Scenario:
    """The embedded paper scenario."""
    return load_scenario("paper")


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """Run ``cenav ARGS`` in a fresh interpreter; capture output."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(
        [sys.executable, "-m", "eval.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd or REPO,
        env=env,
        timeout=timeout,
        check=False,
    )


SMALL_SCENARIO = """
name = "small"
seed = 3

[mission]
steps = 12
dt = 10.0

[[slaves]]
name = "s1"
start = [0.0, 0.0]
heading_deg = 45.0
speed = 3.0
path = { kind = "sinusoid", amplitude_deg = 20.0, period_s = 120.0 }

[[slaves]]
name = "s2"
start = [100.0, 200.0]
heading_deg = 0.0
path = { kind = "lawnmower", leg_m = 150.0, spacing_m = 50.0 }

[[masters]]
name = "m1"
start = [-150.0, -100.0]

[[masters]]
name = "m2"
start = [150.0, -100.0]
"""


@pytest.fixture
def small_file(tmp_path: Path) -> Path:
    """A small two-slave scenario file."""
    path = tmp_path / "small.toml"
    path.write_text(SMALL_SCENARIO, encoding="utf-8")
    return path
