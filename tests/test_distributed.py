"""Distributed runs with real processes and real Zenoh sessions on loopback.

Every test starts the coordinator and one process per agent (``run_distributed``) and checks what a
user would: the same trace as in-process, dead or hung agents named within the lease, nothing left
running, strangers on the run's keys changing nothing.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import pytest

from channel.common.errors import BadInput, RunFailed
from channel.transport.zenoh_config import loopback_endpoint
from eval.distributed import run_distributed
from eval.methods import make_method
from eval.mission import run_inproc
from eval.scenario import Scenario, with_override
from tests.conftest import run_cli

pytestmark = pytest.mark.slow


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _when_up(
    out: Path, action: Callable[[dict[str, int]], None], timeout_s: float = 60.0
) -> threading.Thread:
    """Run ``action(processes)`` as soon as ``out/processes.json`` appears."""

    def watch() -> None:
        deadline = time.monotonic() + timeout_s
        path = out / "processes.json"
        while not path.exists():
            if time.monotonic() > deadline:
                return
            time.sleep(0.01)
        action(json.loads(path.read_text()))

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def _processes(out: Path) -> dict[str, int]:
    return json.loads((out / "processes.json").read_text())  # type: ignore[no-any-return]


def test_distributed_equals_inproc_and_leaves_nothing_running(paper: Scenario, tmp_path: Path) -> None:
    seen: dict[str, Any] = {}

    def look(procs: dict[str, int]) -> None:
        for name, pid in procs.items():
            with open(f"/proc/{pid}/comm") as fh:
                seen[name] = fh.read().strip()
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                seen[name + ":argv"] = fh.read().replace(b"\0", b" ").decode()

    watcher = _when_up(tmp_path, look)
    result = run_distributed(paper, "zigzag", 4, tmp_path)
    watcher.join(5)
    expected = run_inproc(paper, make_method("zigzag", paper), 4)
    assert result.records == expected.records and len(result.records) == 5 * 101
    assert result.deliveries == expected.deliveries
    assert (result.plan == expected.plan).all()
    procs = _processes(tmp_path)
    assert set(procs) == {"coordinator", "master1", "master2", "slave1", "slave2", "slave3"}
    assert not any(_alive(pid) for pid in procs.values())
    assert seen.get("slave2") == "cenav-slave2" and seen.get("coordinator") == "cenav-channel"
    assert "agent" in seen["slave2:argv"] and "--name slave2" in seen["slave2:argv"]
    summary = json.loads((tmp_path / "distributed.json").read_text())
    assert summary["status"] == "ok" and summary["last_cycle"] == 100
    assert all(counts == {} for counts in summary["rejected"].values())


def test_distributed_equals_inproc_with_the_acoustic_channel(paper: Scenario, tmp_path: Path) -> None:
    scenario = with_override(paper, "mission.steps", 40)
    for key, value in (
        ("channel.kind", "acoustic"),
        ("channel.loss.model", "bernoulli"),
        ("channel.loss.probability", 0.3),
    ):
        scenario = with_override(scenario, key, value)
    result = run_distributed(scenario, "random", 11, tmp_path)
    expected = run_inproc(scenario, make_method("random", scenario), 11)
    assert {d.outcome for d in expected.deliveries} >= {"delivered", "loss"}
    assert any(d.arrival_time_s > d.transmit_time_s for d in expected.deliveries)
    assert result.records == expected.records and result.deliveries == expected.deliveries


def _long(paper: Scenario, steps: int = 3000) -> Scenario:
    return with_override(paper, "mission.steps", steps)


def test_a_killed_slave_ends_the_run_naming_it(paper: Scenario, tmp_path: Path) -> None:
    killed: dict[str, float] = {}

    def kill(procs: dict[str, int]) -> None:
        time.sleep(0.3)
        killed["at"] = time.monotonic()
        os.kill(procs["slave2"], signal.SIGKILL)

    _when_up(tmp_path, kill)
    with pytest.raises(RunFailed) as info:
        run_distributed(_long(paper), "straight", 0, tmp_path, lease_s=2.0)
    elapsed = time.monotonic() - killed["at"]
    assert "slave2" in str(info.value) and "SIGKILL" in str(info.value)
    assert elapsed < 2.0 + 4.0, f"took {elapsed:.1f} s to notice"
    partial = info.value.partial
    assert partial is not None and 0 < len(partial.records) < 5 * 3001
    assert {r.agent for r in partial.records} == {"master1", "master2", "slave1", "slave2", "slave3"}
    assert not any(_alive(pid) for pid in _processes(tmp_path).values())


def test_a_sigstopped_agent_is_detected_within_the_lease(paper: Scenario, tmp_path: Path) -> None:
    stopped: dict[str, float] = {}

    def stop(procs: dict[str, int]) -> None:
        time.sleep(0.3)
        stopped["at"] = time.monotonic()
        os.kill(procs["master1"], signal.SIGSTOP)

    _when_up(tmp_path, stop)
    with pytest.raises(RunFailed, match="master1") as info:
        run_distributed(_long(paper), "straight", 0, tmp_path, lease_s=1.5, reply_timeout_s=30.0)
    elapsed = time.monotonic() - stopped["at"]
    assert "lease" in str(info.value)
    assert elapsed < 1.5 + 4.0, f"took {elapsed:.1f} s to notice"
    assert not any(_alive(pid) for pid in _processes(tmp_path).values())


def test_an_agent_dying_at_start_up_fails_the_run_at_once(paper: Scenario, tmp_path: Path) -> None:
    import sys

    wrapper = tmp_path / "python"
    wrapper.write_text(
        "#!/bin/sh\n"
        'case "$*" in *"--name slave3"*) echo "cenav: error: slave3 refuses to start" >&2; exit 2;; esac\n'
        f'exec "{sys.executable}" "$@"\n'
    )
    wrapper.chmod(0o755)
    started = time.monotonic()
    with pytest.raises(RunFailed, match="slave3 ended") as info:
        run_distributed(paper, "zigzag", 0, tmp_path, python=str(wrapper))
    assert "refuses to start" in str(info.value) and time.monotonic() - started < 20.0
    assert not (tmp_path / "processes.json").exists()


# --- strangers on the run's keys ----------------------------------------------------------------


def _rogue(endpoint: str, run_id: str, stop: Any, sent: Any) -> None:
    """A process outside the run: replays everything it sees, publishes garbage and forgeries, fakes tokens."""
    import secrets as _secrets

    import zenoh

    from channel.transport.wire import COORDINATOR, Codec, RunKeys, Tick, new_nonce, session_of
    from channel.transport.zenoh_config import ZenohOptions, open_session

    keys = RunKeys(run_id)
    session = open_session(ZenohOptions(mode="client", connect=(endpoint,), connect_timeout_s=30.0))
    seen: list[tuple[str, bytes]] = []
    sub = session.declare_subscriber(
        f"{keys.prefix}/**",
        lambda s: seen.append((str(s.key_expr), s.payload.to_bytes())),
        allowed_origin=zenoh.Locality.REMOTE,  # not its own puts
    )
    forger = Codec(_secrets.token_bytes(32), run_id, COORDINATOR)
    names = ["master1", "master2", "slave1", "slave2", "slave3"]
    count = 0
    while not stop.is_set():
        for name in names:
            session.put(keys.cmd(name), b"\xde\xad\xbe\xef" * 20)
            session.put(keys.cmd(name), forger.seal(name, 2, Tick(0.0, 0), session_of(new_nonce(), new_nonce())))
            session.put(keys.reply(name), b"not msgpack at all, but long enough to carry a mac")
            count += 3
        token = session.liveliness().declare_token(keys.alive("slave1", "f" * 24))
        while seen:
            key, payload = seen.pop(0)
            session.put(key, payload)  # replay
            count += 1
        time.sleep(0.01)
        token.undeclare()
    sent.value = count
    sub.undeclare()
    session.close()


def _rogue_run(paper: Scenario, out: Path, steps: int) -> tuple[int, dict[str, dict[str, int]]]:
    """One distributed run with a rogue beside it; asserts it equals in-process; returns what was rejected."""
    scenario = with_override(paper, "mission.steps", steps)
    endpoint, run_id = loopback_endpoint(), "roguetest"
    ctx = multiprocessing.get_context("spawn")
    stop, sent = ctx.Event(), ctx.Value("i", 0)
    rogue = ctx.Process(target=_rogue, args=(endpoint, run_id, stop, sent), daemon=True)
    rogue.start()
    try:
        result = run_distributed(scenario, "random", 2, out, listen=endpoint, run_id=run_id, mode="router")
    finally:
        stop.set()
        rogue.join(10)
    expected = run_inproc(scenario, make_method("random", scenario), 2)
    assert result.records == expected.records and result.deliveries == expected.deliveries
    return int(sent.value), json.loads((out / "distributed.json").read_text())["rejected"]


def _rogue_was_rejected_everywhere(sent: int, rejected: dict[str, dict[str, int]]) -> bool:
    return (
        sent > 0
        and {"mac", "liveliness"} <= set(rejected["coordinator"])
        and all(rejected[agent].get("mac", 0) > 0 for agent in ("master1", "slave3"))
        and any(c.get("replay", 0) > 0 for c in rejected.values())
    )


def test_a_rogue_publisher_on_the_run_keys_changes_nothing(paper: Scenario, tmp_path: Path) -> None:
    # The results must equal in-process on every try; the rogue must also have been seen and rejected
    # everywhere, which takes it time to connect: on a loaded machine a longer mission gives it that time.
    for attempt, steps in enumerate((250, 1000)):
        sent, rejected = _rogue_run(paper, tmp_path / f"try{attempt}", steps)
        if _rogue_was_rejected_everywhere(sent, rejected):
            break
    assert _rogue_was_rejected_everywhere(sent, rejected), (sent, rejected)


# --- multi-host building blocks -----------------------------------------------------------------


def _router(endpoint: str, stop: Any) -> None:
    """A bare Zenoh router, as ``zenohd`` would be on another host."""
    from channel.transport.zenoh_config import ZenohOptions, open_session

    session = open_session(ZenohOptions(mode="router", listen=(endpoint,)))
    stop.wait(120)
    session.close()


def test_agents_join_through_a_zenoh_router(paper: Scenario, tmp_path: Path) -> None:
    scenario = with_override(paper, "mission.steps", 30)
    endpoint = loopback_endpoint()
    ctx = multiprocessing.get_context("spawn")
    stop = ctx.Event()
    router = ctx.Process(target=_router, args=(endpoint, stop), daemon=True)
    router.start()
    try:
        result = run_distributed(scenario, "zigzag", 5, tmp_path, router=endpoint)
    finally:
        stop.set()
        router.join(10)
    assert result.records == run_inproc(scenario, make_method("zigzag", scenario), 5).records


# --- bad input -----------------------------------------------------------------------------------


def test_bad_options_fail_before_anything_starts(paper: Scenario, tmp_path: Path) -> None:
    with pytest.raises(BadInput, match="listen"):
        run_distributed(paper, "zigzag", 0, tmp_path, listen="tcp/127.0.0.1")
    with pytest.raises(BadInput, match="unknown option"):
        run_distributed(paper, "zigzag", 0, tmp_path, lease=3)
    with pytest.raises(BadInput, match="policy"):
        run_distributed(paper, "ce", 0, tmp_path)
    assert not (tmp_path / "processes.json").exists()


def test_a_listen_port_in_use_is_one_clear_line(paper: Scenario, tmp_path: Path) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        with pytest.raises(BadInput, match="already in use"):
            run_distributed(with_override(paper, "mission.steps", 5), "zigzag", 0, tmp_path, listen=endpoint)
        env_token = {"CENAV_RUN_TOKEN": "ab" * 32}
        os.environ.update(env_token)
        try:
            result = run_cli("channel", "--scenario", "paper", "--listen", endpoint)
        finally:
            os.environ.pop("CENAV_RUN_TOKEN")
    assert result.returncode == 2 and "address already in use" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--connect", "tcp/127.0.0.1:PORT", "--connect-timeout-s", "0.5"], "unreachable"),
        (["--connect", "tcp/no port here"], "--connect"),
        (["--connect", "carrier-pigeon/x:1"], "unknown protocol"),
    ],
)
def test_agent_endpoint_errors_are_one_line_exit_2(args: list[str], needle: str) -> None:
    args = [a.replace("PORT", loopback_endpoint().rsplit(":", 1)[1]) for a in args]
    os.environ["CENAV_RUN_TOKEN"] = "cd" * 32
    try:
        result = run_cli("agent", "--scenario", "paper", "--name", "slave1", *args, timeout=60)
    finally:
        os.environ.pop("CENAV_RUN_TOKEN")
    assert result.returncode == 2, result.stderr
    assert needle in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_agent_without_a_token_is_bad_input() -> None:
    env_had = os.environ.pop("CENAV_RUN_TOKEN", None)
    try:
        result = run_cli(
            "agent", "--scenario", "paper", "--name", "slave1", "--connect", "tcp/127.0.0.1:7447"
        )
    finally:
        if env_had is not None:
            os.environ["CENAV_RUN_TOKEN"] = env_had
    assert result.returncode == 2 and "CENAV_RUN_TOKEN" in result.stderr


def _start_long_cenav_run(tmp_path: Path) -> tuple[subprocess.Popen[str], Path, dict[str, int]]:
    """Start ``cenav run --mode distributed`` on a 5000-cycle paper mission; wait until every process is up."""
    from eval.scenario import load_scenario, to_toml

    scenario = tmp_path / "long.toml"
    scenario.write_text(to_toml(with_override(load_scenario("paper"), "mission.steps", 5000)))
    out = tmp_path / "out"
    launcher = subprocess.Popen(
        [sys.executable, "-m", "eval.cli", "run", str(scenario), "--mode", "distributed", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not (out / "processes.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    return launcher, out, _processes(out)


def test_ctrl_c_on_cenav_run_stops_every_process(tmp_path: Path) -> None:
    launcher, out, procs = _start_long_cenav_run(tmp_path)
    time.sleep(0.3)
    launcher.send_signal(signal.SIGINT)
    _, stderr = launcher.communicate(timeout=30)
    assert launcher.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert not any(_alive(pid) for pid in procs.values())
    from channel.transport.zenoh_link import CoordinatorResult

    partial = msgspec.msgpack.decode(
        (out / "distributed" / "result.msgpack").read_bytes(), type=CoordinatorResult
    )
    assert partial.status == "failed" and "interrupted" in partial.message and partial.records
    assert (out / "distributed" / "trace.csv").exists()
    assert f"partial trace saved in {out}" in stderr  # and where a finished run's files go
    header, *rows = (out / "trace.csv").read_text().splitlines()
    assert rows and "agent" in header


def test_cenav_run_distributed_writes_the_inproc_trace_and_metrics(tmp_path: Path) -> None:
    a, b = tmp_path / "distributed", tmp_path / "inproc"
    for out, mode in ((a, "distributed"), (b, "inproc")):
        done = run_cli("run", "paper", "--method", "random", "--seed", "8", "--mode", mode, "--out", str(out))
        assert done.returncode == 0, done.stderr
    for name in ("trace.csv", "deliveries.csv", "metrics.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert set(json.loads((a / "processes.json").read_text())) >= {"coordinator", "slave1", "master2"}


def test_cenav_run_with_a_killed_agent_exits_1_naming_it_and_saves_the_partial_trace(tmp_path: Path) -> None:
    launcher, out, procs = _start_long_cenav_run(tmp_path)
    time.sleep(0.5)
    os.kill(procs["slave1"], signal.SIGKILL)
    killed = time.monotonic()
    _, stderr = launcher.communicate(timeout=60)
    assert launcher.returncode == 1, stderr
    assert "slave1" in stderr and "partial trace saved" in stderr and "Traceback" not in stderr
    assert time.monotonic() - killed < 3.0 + 10.0  # lease + margin, trace writing and plotting included
    rows = (out / "trace.csv").read_text().splitlines()
    assert 1 + 5 < len(rows) < 1 + 5 * 5001
    assert not any(_alive(pid) for pid in procs.values())
