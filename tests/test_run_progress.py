"""``cenav run``'s progress bar in simulated seconds, in distributed mode and with ``--ros2``.

In process, the bar follows ``run_inproc``'s ticks (``tests/test_edges2.py``).  Here the same bar follows a
distributed run, where the coordinator process owns simulated time and reports each node tick to the
launcher, and a ``--ros2`` run.  The bar's delay is set to 0, as for a mission that has run long enough;
``--no-progress`` shows none, and stdout and the trace are the same either way.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from channel.transport.zenoh_config import loopback_endpoint
from eval.distributed import DistributedOptions, run_distributed
from eval.methods import make_method
from eval.mission import run_inproc
from eval.scenario import Scenario, load_scenario
from tests.conftest import SMALL_SCENARIO

STEPS, DT_S = 12, 10.0  # SMALL_SCENARIO's mission
BAR_AT_THE_END = f"{STEPS * DT_S:.0f}/{STEPS * DT_S:.0f} simulated s"
#: Bounds a hang only: a busy machine may take long to start processes.
BUSY = DistributedOptions(reply_timeout_s=120.0, startup_timeout_s=300.0)


@pytest.fixture
def small(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL_SCENARIO, encoding="utf-8")
    return path


def _node_times_s(scenario: Scenario) -> list[float]:
    """t = k·Δt for k = 0..N, the simulated times of a mission's node ticks."""
    return [k * scenario.mission.dt for k in range(scenario.mission.steps + 1)]


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[str, str]:
    from eval.cli import main

    assert main(argv) == 0
    captured = capsys.readouterr()
    return captured.out, captured.err


def _shown_and_quiet(
    small: Path,
    tmp_path: Path,
    extra: list[str],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Run ``cenav run small EXTRA`` with the bar and with ``--no-progress``; check both."""
    import eval.commands.run as run_command

    monkeypatch.setattr(run_command, "PROGRESS_DELAY_S", 0.0)  # as a mission that has run long enough
    a, b = tmp_path / "a", tmp_path / "b"
    shown_out, shown_err = _run(["run", str(small), "--out", str(a), *extra], capsys)
    quiet_out, quiet_err = _run(["run", str(small), "--out", str(b), *extra, "--no-progress"], capsys)
    assert BAR_AT_THE_END in shown_err, shown_err
    assert "simulated s" not in quiet_err, quiet_err
    assert shown_out.replace(str(a), "X") == quiet_out.replace(str(b), "X")
    assert (a / "trace.csv").read_bytes() == (b / "trace.csv").read_bytes()


#: A stand-in coordinator: three node ticks and two malformed ones among them, then it ends.
TICKING_COORDINATOR = (
    "import json; say = lambda e: print(json.dumps(e), flush=True); "
    "say({'event': 'tick', 'time_s': 0.0}); say({'event': 'tick', 'time_s': 'soon'}); "
    "say({'event': 'tick', 'time_s': 10}); say({'event': 'tick'}); say({'event': 'tick', 'time_s': 20.0})"
)


def test_the_monitor_passes_on_each_tick_the_coordinator_reports(tmp_path: Path) -> None:
    import os
    import sys
    import time

    from eval.launch.children import Children
    from eval.launch.events import CoordinatorEvents, RunMonitor

    children, events = Children(tmp_path, dict(os.environ)), CoordinatorEvents()
    times_s: list[float] = []
    monitor = RunMonitor(children, events, BUSY, tmp_path / "result.msgpack", lambda: None, times_s.append)
    children.spawn("coordinator", [sys.executable, "-c", TICKING_COORDINATOR], read_stdout=events.read)
    try:
        monitor.wait_coordinator(time.monotonic() + 120.0)
    finally:
        children.stop_all(1.0)
    assert times_s == [0.0, 10.0, 20.0]  # the malformed ones skipped


@pytest.mark.slow
def test_the_launcher_hears_every_node_tick_of_a_distributed_run(small: Path, tmp_path: Path) -> None:
    scenario = load_scenario(str(small))
    times_s: list[float] = []
    result = run_distributed(scenario, "zigzag", 5, tmp_path, options=BUSY, on_tick=times_s.append)
    assert times_s == _node_times_s(scenario)
    assert result.records == run_inproc(scenario, make_method("zigzag", scenario), 5).records


@pytest.mark.slow
def test_cenav_run_distributed_shows_the_bar_to_the_missions_end(
    small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _shown_and_quiet(small, tmp_path, ["--mode", "distributed"], capsys, monkeypatch)


def test_a_live_ros2_run_reports_every_node_tick(small: Path) -> None:
    from eval.interop.live import run_inproc_live

    scenario = load_scenario(str(small))
    method = make_method("zigzag", scenario)
    times_s: list[float] = []
    live = run_inproc_live(scenario, method, 5, lambda _messages: None, times_s.append)
    assert times_s == _node_times_s(scenario)
    assert live.records == run_inproc(scenario, method, 5).records


def test_cenav_run_ros2_shows_the_bar_to_the_missions_end(
    small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("rosbags", reason="the ros extra (pip install 'cenav[ros]') is not installed")
    extra = ["--ros2", "0", "--ros2-listen", loopback_endpoint()]  # no subscriber: published to no one
    _shown_and_quiet(small, tmp_path, extra, capsys, monkeypatch)
