"""Distributed runs with real processes and real Zenoh sessions on loopback.

Every test starts the coordinator and one process per agent (``run_distributed``) and checks what a
user would: the same trace as in-process, dead or hung agents named within the lease, nothing left
running, strangers on the run's keys changing nothing.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import msgspec
import pytest

from channel.transport.zenoh_config import loopback_endpoint
from common.errors import BadInput, RunFailed
from eval.distributed import DistributedOptions, run_distributed
from eval.methods import make_method
from eval.mission import run_inproc
from eval.scenario import Scenario, with_override, with_overrides
from tests.conftest import run_cli
from tests.helpers import Progress, alive, pids_when_up, processes

HANG_S = 300.0  # bounds a hang only: a busy machine may take long to start processes
#: A reply timeout no lease-based detection needs to reach: a run that fails before it failed by its lease
#: (or a process exit), not by an unanswered request.  Not a speed goal: a busy machine stays far below it.
NOT_A_REPLY_S = 60.0
BUSY = DistributedOptions(reply_timeout_s=120.0, startup_timeout_s=HANG_S)  # for runs that test no timeout

pytestmark = pytest.mark.slow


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


def test_distributed_equals_inproc_and_leaves_nothing_running(paper: Scenario, tmp_path: Path) -> None:
    seen: dict[str, Any] = {}

    def look(procs: dict[str, int]) -> None:
        for name, pid in procs.items():
            with open(f"/proc/{pid}/comm") as fh:
                seen[name] = fh.read().strip()
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                seen[name + ":argv"] = fh.read().replace(b"\0", b" ").decode()

    watcher = _when_up(tmp_path, look)
    result = run_distributed(paper, "zigzag", 4, tmp_path, options=BUSY)
    watcher.join(HANG_S)
    assert not watcher.is_alive()
    expected = run_inproc(paper, make_method("zigzag", paper), 4)
    assert result.records == expected.records and len(result.records) == 5 * 101
    assert result.deliveries == expected.deliveries
    assert (result.plan == expected.plan).all()
    procs = processes(tmp_path)
    assert set(procs) == {"coordinator", "master1", "master2", "slave1", "slave2", "slave3"}
    assert not any(alive(pid) for pid in procs.values())
    assert seen.get("slave2") == "cenav-slave2" and seen.get("coordinator") == "cenav-channel"
    assert "agent" in seen["slave2:argv"] and "--name slave2" in seen["slave2:argv"]
    summary = json.loads((tmp_path / "distributed.json").read_text())
    assert summary["status"] == "ok" and summary["last_cycle"] == 100
    assert all(counts == {} for counts in summary["rejected"].values())


def _lossy(paper: Scenario, steps: int, loss: float, *more: tuple[str, Any]) -> Scenario:
    """``paper`` for ``steps`` cycles on the acoustic channel, losing each ping with probability ``loss``,
    with the further overrides ``more``."""
    lossy = [("channel.kind", "acoustic"), ("channel.loss.model", "bernoulli"), ("channel.loss.probability", loss)]
    return with_overrides(paper, [("mission.steps", steps), *lossy, *more])


def test_distributed_equals_inproc_with_the_acoustic_channel(paper: Scenario, tmp_path: Path) -> None:
    scenario = _lossy(paper, 40, 0.3)
    result = run_distributed(scenario, "random", 11, tmp_path, options=BUSY)
    expected = run_inproc(scenario, make_method("random", scenario), 11)
    assert {d.outcome for d in expected.deliveries} >= {"delivered", "loss"}
    assert any(d.arrival_time_s > d.transmit_time_s for d in expected.deliveries)
    assert result.records == expected.records and result.deliveries == expected.deliveries


def test_distributed_equals_inproc_closed_loop_with_reports_guidance_and_current(
    paper: Scenario, tmp_path: Path
) -> None:
    scenario = _lossy(
        paper, 30, 0.3,
        ("reports.enabled", True),
        ("planner.state_from", "reports"),
        ("guidance.mode", "estimate"),
        ("environment.current.kind", "constant"),
        ("environment.current.east_mps", -0.2),
    )
    result = run_distributed(scenario, "fim", 6, tmp_path, options=BUSY)
    expected = run_inproc(scenario, make_method("fim", scenario), 6)
    assert any(d.sender == "slave1" and d.outcome == "delivered" for d in expected.deliveries)
    assert result.records == expected.records and result.deliveries == expected.deliveries


def test_distributed_equals_inproc_closed_loop_ce_from_the_masters_beliefs(
    paper: Scenario, tmp_path: Path
) -> None:
    import numpy as np

    from agents.planning.policy import FactoredPolicy, feature_offsets, state_spec, write_policy_npz

    scenario = _lossy(
        paper, 30, 0.2,
        ("reports.enabled", True),
        ("channel.loss.report_probability", 0.3),
        ("planner.state_from", "reports"),
        ("guidance.mode", "estimate"),
    )
    spec = state_spec(scenario.mdp, 2, 3, 30)
    weights = np.random.default_rng(1).normal(0.0, 1.0, (sum(spec.radices), 2, 7))
    policy = tmp_path / "policy.npz"
    actions = np.asarray(scenario.mdp.actions_rps)
    write_policy_npz(FactoredPolicy(spec, actions, feature_offsets(spec), weights, np.zeros((2, 7))), policy)
    result = run_distributed(scenario, "ce", 6, tmp_path, policy, options=BUSY)
    expected = run_inproc(scenario, make_method("ce", scenario, policy), 6)
    taken = [r.action for r in expected.records if r.agent == "master1"][:-1]
    assert taken != expected.plan[:, 0].tolist()  # the masters replanned from their beliefs
    assert result.records == expected.records and result.deliveries == expected.deliveries


def _long(paper: Scenario, steps: int = 3000) -> Scenario:
    return with_override(paper, "mission.steps", steps)


def _act_when_running(out: Path, progress: Progress, action: Callable[[dict[str, int]], None]) -> None:
    """Run ``action(processes)`` in a thread once the mission is under way (100 replies: a few cycles)."""

    def act() -> None:
        progress.wait_for(100)
        action(pids_when_up(out))

    threading.Thread(target=act, daemon=True).start()


def test_a_killed_slave_ends_the_run_naming_it(paper: Scenario, tmp_path: Path) -> None:
    killed: dict[str, float] = {}
    endpoint, run_id = loopback_endpoint(), "killtest"
    progress = Progress(endpoint, run_id)

    def kill(procs: dict[str, int]) -> None:
        killed["at"] = time.monotonic()
        os.kill(procs["slave2"], signal.SIGKILL)

    _act_when_running(tmp_path, progress, kill)
    with pytest.raises(RunFailed) as info:
        run_distributed(
            _long(paper), "straight", 0, tmp_path,
            options=DistributedOptions(lease_s=2.0, reply_timeout_s=NOT_A_REPLY_S, listen=endpoint, run_id=run_id),
        )  # fmt: skip
    progress.close()
    elapsed = time.monotonic() - killed["at"]
    assert "slave2" in str(info.value) and "SIGKILL" in str(info.value)
    assert elapsed < NOT_A_REPLY_S, f"took {elapsed:.1f} s to notice: the reply timeout, not the lease"
    partial: Any = info.value.partial
    assert partial is not None and 0 < len(partial.records) < 5 * 3001
    assert {r.agent for r in partial.records} == {"master1", "master2", "slave1", "slave2", "slave3"}
    assert not any(alive(pid) for pid in processes(tmp_path).values())


def test_a_sigstopped_agent_is_detected_within_the_lease(paper: Scenario, tmp_path: Path) -> None:
    stopped: dict[str, float] = {}
    endpoint, run_id = loopback_endpoint(), "stoptest"
    progress = Progress(endpoint, run_id)

    def stop(procs: dict[str, int]) -> None:
        stopped["at"] = time.monotonic()
        os.kill(procs["master1"], signal.SIGSTOP)

    _act_when_running(tmp_path, progress, stop)
    with pytest.raises(RunFailed, match="master1") as info:
        run_distributed(
            _long(paper), "straight", 0, tmp_path,
            options=DistributedOptions(lease_s=1.5, reply_timeout_s=NOT_A_REPLY_S, listen=endpoint, run_id=run_id),
        )  # fmt: skip
    progress.close()
    elapsed = time.monotonic() - stopped["at"]
    assert "lease" in str(info.value)
    assert elapsed < NOT_A_REPLY_S, f"took {elapsed:.1f} s to notice: the reply timeout, not the lease"
    assert not any(alive(pid) for pid in processes(tmp_path).values())


def test_a_hung_coordinator_is_named_within_the_lease_and_its_partial_trace_kept(
    paper: Scenario, tmp_path: Path
) -> None:
    times: dict[str, float] = {}
    endpoint, run_id, lease_s = loopback_endpoint(), "hungtest", 1.5
    progress = Progress(endpoint, run_id)

    def stop(procs: dict[str, int]) -> None:
        times["stopped"] = time.monotonic()
        os.kill(procs["coordinator"], signal.SIGSTOP)
        agents = [pid for name, pid in procs.items() if name != "coordinator"]
        while all(alive(pid) for pid in agents):  # the first agent leaves when it notices
            time.sleep(0.01)
        times["noticed"] = time.monotonic()

    _act_when_running(tmp_path, progress, stop)
    with pytest.raises(RunFailed, match="coordinator") as info:
        run_distributed(
            _long(paper), "straight", 0, tmp_path,
            options=DistributedOptions(
                lease_s=lease_s, reply_timeout_s=NOT_A_REPLY_S, listen=endpoint, run_id=run_id
            ),
        )  # fmt: skip
    failed_s = time.monotonic() - times["stopped"]
    progress.close()
    assert "stopped answering" in str(info.value) and "lost its liveliness token" in str(info.value)
    noticed_s = times["noticed"] - times["stopped"]
    assert noticed_s < NOT_A_REPLY_S, f"noticed after {noticed_s:.1f} s: not by the lease ({lease_s} s)"
    assert failed_s < NOT_A_REPLY_S, f"failed after {failed_s:.1f} s: not by the lease ({lease_s} s)"
    partial: Any = info.value.partial
    assert partial is not None and 5 * 4 <= len(partial.records) < 5 * 3001
    assert (tmp_path / "distributed" / "trace.csv").exists()
    assert not any(alive(pid) for pid in processes(tmp_path).values())
    print(f"hung coordinator: noticed after {noticed_s:.2f} s, run failed after {failed_s:.2f} s (lease {lease_s} s)")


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
        time.sleep(0.01)  # the rogue holds its fake token a moment, then floods again (its pace, not a wait)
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
        result = run_distributed(
            scenario, "random", 2, out, options=replace(BUSY, listen=endpoint, run_id=run_id, mode="router")
        )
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


def test_traffic_replayed_from_an_earlier_run_with_the_same_token_and_run_id_changes_nothing(
    paper: Scenario, tmp_path: Path
) -> None:
    """Record every envelope of a run; replay them all, over and over, into a second run of the same token
    and run id: the second run gives the undisturbed trace and names the replayed traffic."""
    from channel.transport.zenoh_config import ZenohOptions, open_session

    scenario = with_override(paper, "mission.steps", 60)
    token, run_id = secrets.token_hex(32), "replaytest"
    first_endpoint = loopback_endpoint()
    recorder = Progress(first_endpoint, run_id, keys="**")
    first = run_distributed(
        scenario, "random", 2, tmp_path / "first",
        options=replace(BUSY, listen=first_endpoint, run_id=run_id, token=token, mode="router"),
    )  # fmt: skip
    recorder.close()
    recorded = list(recorder.samples)
    assert len(recorded) > 1000 and {k.split("/")[3] for k, _ in recorded} == {"cmd", "reply"}

    second_endpoint, stop, replayed = loopback_endpoint(), threading.Event(), [0]

    def replay() -> None:
        session = open_session(ZenohOptions(mode="client", connect=(second_endpoint,), connect_timeout_s=60.0))
        while not stop.is_set():
            for key, payload in recorded:
                session.put(key, payload)
                replayed[0] += 1
        session.close()

    replayer = threading.Thread(target=replay, daemon=True)
    replayer.start()
    try:
        second = run_distributed(
            scenario, "random", 2, tmp_path / "second",
            options=replace(BUSY, listen=second_endpoint, run_id=run_id, token=token, mode="router"),
        )  # fmt: skip
    finally:
        stop.set()
        replayer.join(30)
    assert second.records == first.records and second.deliveries == first.deliveries
    summary = json.loads((tmp_path / "second" / "distributed.json").read_text())
    assert replayed[0] > len(recorded) and summary["foreign_traffic"].get("session", 0) > 0, summary


def test_two_runs_of_one_run_id_on_one_router_both_refuse_to_run(paper: Scenario, tmp_path: Path) -> None:
    scenario = _long(paper, 3000)
    endpoint, token = loopback_endpoint(), secrets.token_hex(32)
    ctx = multiprocessing.get_context("spawn")
    ready, stop = ctx.Event(), ctx.Event()
    router = ctx.Process(target=_router, args=(endpoint, ready, stop), daemon=True)
    router.start()
    assert ready.wait(HANG_S), f"the router did not listen on {endpoint} within {HANG_S} s"
    outcomes: dict[str, str] = {}

    def one(tag: str) -> None:
        try:
            options = DistributedOptions(router=endpoint, run_id="clash", token=token)
            run_distributed(scenario, "zigzag", 5, tmp_path / tag, options=options)
            outcomes[tag] = "exit 0"
        except RunFailed as exc:
            outcomes[tag] = str(exc)

    runs = [threading.Thread(target=one, args=(tag,)) for tag in ("a", "b")]
    try:
        for run in runs:
            run.start()
        for run in runs:
            run.join(300)
    finally:
        stop.set()
        router.join(10)
    assert set(outcomes) == {"a", "b"}
    assert all("run id 'clash' is already in use on this network" in o for o in outcomes.values()), outcomes


# --- multi-host building blocks -----------------------------------------------------------------


def _router(endpoint: str, ready: Any, stop: Any) -> None:
    """A bare Zenoh router, as ``zenohd`` would be on another host; sets ``ready`` once it listens."""
    from channel.transport.zenoh_config import ZenohOptions, open_session

    session = open_session(ZenohOptions(mode="router", listen=(endpoint,)))
    ready.set()
    stop.wait(600)
    session.close()


def test_agents_join_through_a_zenoh_router(paper: Scenario, tmp_path: Path) -> None:
    scenario = with_override(paper, "mission.steps", 30)
    endpoint = loopback_endpoint()
    ctx = multiprocessing.get_context("spawn")
    ready, stop = ctx.Event(), ctx.Event()
    router = ctx.Process(target=_router, args=(endpoint, ready, stop), daemon=True)
    router.start()
    try:  # the agents' connect timeout starts once the router listens, not while it still imports zenoh
        assert ready.wait(HANG_S), f"the router did not listen on {endpoint} within {HANG_S} s"
        result = run_distributed(scenario, "zigzag", 5, tmp_path, options=replace(BUSY, router=endpoint))
    finally:
        stop.set()
        router.join(10)
    assert result.records == run_inproc(scenario, make_method("zigzag", scenario), 5).records


# --- bad input -----------------------------------------------------------------------------------


def test_bad_options_fail_before_anything_starts(paper: Scenario, tmp_path: Path) -> None:
    with pytest.raises(BadInput, match="listen"):
        DistributedOptions(listen="tcp/127.0.0.1")
    with pytest.raises(TypeError, match="lease"):
        DistributedOptions(lease=3)  # type: ignore[call-arg]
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
            options = DistributedOptions(listen=endpoint)
            run_distributed(with_override(paper, "mission.steps", 5), "zigzag", 0, tmp_path, options=options)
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
    """Start ``cenav run --mode distributed`` on a 5000-cycle paper mission; return once it is under way."""
    from eval.scenario import load_scenario, to_toml

    scenario = tmp_path / "long.toml"
    scenario.write_text(to_toml(with_override(load_scenario("paper"), "mission.steps", 5000)))
    out, endpoint, run_id = tmp_path / "out", loopback_endpoint(), f"cli-{tmp_path.name}"[-60:]
    progress = Progress(endpoint, run_id)
    # As at a terminal, Ctrl-C must reach the launcher: a shell that starts this suite in the background
    # (no job control) makes its children ignore SIGINT, and Python then keeps it ignored.
    as_at_a_terminal = (
        "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "sys.argv = ['cenav', *sys.argv[1:]]; runpy.run_module('eval.cli', run_name='__main__')"
    )
    launcher = subprocess.Popen(
        [sys.executable, "-c", as_at_a_terminal, "run", str(scenario), "--mode", "distributed", "--out", str(out),
         "--listen", endpoint, "--run-id", run_id],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        procs = pids_when_up(out)
        progress.wait_for(100)  # a few cycles done: there is a partial trace to save
    finally:
        progress.close()
    return launcher, out, procs


def test_ctrl_c_on_cenav_run_stops_every_process(tmp_path: Path) -> None:
    launcher, out, procs = _start_long_cenav_run(tmp_path)
    interrupted = time.monotonic()
    launcher.send_signal(signal.SIGINT)
    _, stderr = launcher.communicate(timeout=60)
    print(f"Ctrl-C to exit: {time.monotonic() - interrupted:.2f} s")
    assert launcher.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert not any(alive(pid) for pid in procs.values())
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
    os.kill(procs["slave1"], signal.SIGKILL)
    killed = time.monotonic()
    _, stderr = launcher.communicate(timeout=60)
    assert launcher.returncode == 1, stderr
    assert "slave1" in stderr and "partial trace saved" in stderr and "Traceback" not in stderr
    assert time.monotonic() - killed < NOT_A_REPLY_S  # no hang; the kill is named (above), not a timeout
    rows = (out / "trace.csv").read_text().splitlines()
    assert 1 + 5 < len(rows) < 1 + 5 * 5001
    assert not any(alive(pid) for pid in procs.values())


def test_a_module_in_the_working_directory_cannot_shadow_the_processes(tmp_path: Path) -> None:
    """The children start with ``python -P``: a ``queue.py`` where the user stands changes nothing."""
    from eval.scenario import load_scenario, to_toml

    cenav = Path(sys.executable).with_name("cenav")
    if not cenav.exists():
        pytest.skip("no cenav console script beside this interpreter")
    (tmp_path / "queue.py").write_text("raise ImportError('the working directory shadowed the queue module')\n")
    scenario = tmp_path / "short.toml"
    scenario.write_text(to_toml(with_override(load_scenario("paper"), "mission.steps", 5)))
    result = subprocess.run(
        [str(cenav), "run", str(scenario), "--mode", "distributed", "--out", str(tmp_path / "out")],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert len((tmp_path / "out" / "trace.csv").read_text().splitlines()) == 1 + 5 * 6
