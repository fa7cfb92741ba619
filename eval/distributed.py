"""Distributed missions: one OS process per agent plus the channel coordinator, meeting over Zenoh.

``run_distributed`` writes the scenario to ``DIR/distributed/``, starts ``cenav channel`` and one
AUV process per agent as separate processes (each in its own session, so Ctrl-C reaches only the
launcher, which then stops them), writes ``DIR/processes.json`` (name → pid, coordinator included) as
soon as every agent has joined, waits for the coordinator's result and stops every process, on success,
failure and Ctrl-C alike.  The run secret reaches the children through their environment only.

Each agent is a ``python -P -m agents.process`` process that loads the agents' part of the scenario
from ``DIR/distributed/agent-mission.json`` and imports nothing from ``eval``.  It builds its core with
``agents.cores.mission``, the wiring ``eval.mission.run_inproc`` uses, from the same method and seed, so
a distributed run gives the in-process trace bit for bit.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import re
import secrets
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import msgspec
import numpy as np

from agents.process.startup import check_agent_names, write_agent_mission
from channel.common.atomic import atomic_write
from channel.common.errors import BadInput, Interrupted, RunFailed
from channel.transport.wire import COORDINATOR, SECRET_ENV, check_run_id, foreign_traffic, parse_secret
from channel.transport.zenoh_config import check_endpoint, loopback_endpoint
from eval.methods import make_method
from eval.mission import MissionResult, agent_mission
from eval.results import distributed_file
from eval.scenario import Scenario, to_toml
from training.results import write_json

if TYPE_CHECKING:
    from channel.transport.zenoh_link import CoordinatorResult


@dataclass(frozen=True)
class DistributedOptions:
    """Knobs of ``run_distributed`` (keyword options).

    Attributes:
        lease_s: Zenoh transport lease: a killed or hung process is noticed within it, seconds.
        reply_timeout_s: Longest wait for one agent's reply, seconds.
        startup_timeout_s: Longest wait for every agent to start and join, seconds.
        run_timeout_s: Longest wait for the whole run, start-up included, seconds.
        stop_timeout_s: Grace given to each process to leave before it is killed, seconds.
        listen: The coordinator's endpoint (default: ``tcp/127.0.0.1`` on a free port).
        mode: ``peer`` (agents are peers of the coordinator) or ``router`` (the coordinator is a Zenoh
            router, the agents its clients).
        router: Endpoint of an external Zenoh router: the coordinator and the agents join it as clients
            (``listen`` and ``mode`` are then unused).
        run_id: The run id in every key (default: random).
        token: The run's secret token, hex (default: 32 fresh random bytes); give it only to join
            processes started by hand, or to reproduce a run's traffic.
        max_starting: At most this many agents start (interpreter, imports, joining) at once, so a
            large run does not starve the processes already up.
        python: Interpreter of the child processes.
    """

    lease_s: float = 3.0
    reply_timeout_s: float = 10.0
    startup_timeout_s: float = 60.0
    run_timeout_s: float = 900.0
    stop_timeout_s: float = 1.0
    listen: str | None = None
    mode: str = "peer"
    router: str | None = None
    run_id: str | None = None
    token: str | None = None
    max_starting: int = 12
    python: str = sys.executable

    @classmethod
    def from_kwargs(cls, options: dict[str, Any]) -> DistributedOptions:
        """Build from ``**options``, naming an unknown option."""
        known = {f.name for f in fields(cls)}
        for key in options:
            if key not in known:
                raise BadInput(f"run_distributed: unknown option {key!r} (known: {', '.join(sorted(known))})")
        opts = cls(**options)
        for flag in ("listen", "router"):
            if getattr(opts, flag) is not None:
                check_endpoint(getattr(opts, flag), flag)
        if opts.mode not in ("peer", "router"):
            raise BadInput(f"run_distributed: mode {opts.mode!r}: expected 'peer' or 'router'")
        if opts.run_id is not None:
            check_run_id(opts.run_id)
        if opts.token is not None:
            parse_secret(opts.token, "token")
        return opts


def run_distributed(
    scenario: Scenario, method: str, seed: int, out_dir: Path, policy: Path | None = None, **options: Any
) -> MissionResult:
    """Run one mission with one process per agent plus the coordinator; return its trace.

    Writes ``out_dir/processes.json`` once every process is up, ``out_dir/distributed.json`` (processes,
    rejected-message counts, timings) and the processes' logs under ``out_dir/distributed/``.

    Raises:
        BadInput: a bad option, method, agent name or endpoint (nothing is started).
        RunFailed: the run failed (an agent died, hung or failed, a timeout); ``partial`` holds the
            ``MissionResult`` computed so far (``None`` when nothing was).
    """
    opts = DistributedOptions.from_kwargs(options)
    check_agent_names(agent_mission(scenario))
    make_method(method, scenario, policy)  # a bad method or policy fails here, before any process starts
    work = Path(out_dir) / "distributed"
    (work / "logs").mkdir(parents=True, exist_ok=True)
    scenario_file = work / "scenario.toml"
    atomic_write(scenario_file, to_toml(scenario))
    write_agent_mission(agent_mission(scenario), work / AGENT_MISSION_FILE)
    run_id = opts.run_id or f"{re.sub(r'[^A-Za-z0-9_.-]', '_', scenario.name)[:40]}-{secrets.token_hex(4)}"
    for attempt in range(3):
        endpoint = opts.listen or loopback_endpoint()
        launch = _Launch(scenario, method, seed, Path(out_dir), policy, opts, run_id, endpoint, scenario_file)
        try:
            return launch.run()
        except _PortTaken:
            if opts.listen is not None or opts.router is not None or attempt == 2:
                raise BadInput(f"listen {endpoint}: address already in use") from None
    raise AssertionError("unreachable")


AGENT_MISSION_FILE = "agent-mission.json"


class _PortTaken(Exception):
    """The coordinator could not listen on the chosen port (someone took it meanwhile)."""


class _Launch:
    """One attempt at a distributed run: the processes, their events, their result."""

    def __init__(
        self,
        scenario: Scenario,
        method: str,
        seed: int,
        out_dir: Path,
        policy: Path | None,
        opts: DistributedOptions,
        run_id: str,
        endpoint: str,
        scenario_file: Path,
    ) -> None:
        self.scenario, self.method, self.seed, self.out_dir, self.policy = (
            scenario,
            method,
            seed,
            out_dir,
            policy,
        )
        self.opts, self.run_id, self.endpoint, self.scenario_file = opts, run_id, endpoint, scenario_file
        self.work = scenario_file.parent
        self.agent_mission_file = self.work / AGENT_MISSION_FILE
        self.result_file = self.work / "result.msgpack"
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.exited_early: dict[str, int] = {}
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self._logs: list[IO[bytes]] = []
        self._orphaned_since: float | None = None
        self._joined: set[str] = set()
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", **{SECRET_ENV: opts.token or secrets.token_hex(32)})

    def run(self) -> MissionResult:
        self.result_file.unlink(missing_ok=True)
        (self.out_dir / "processes.json").unlink(missing_ok=True)
        deadline = time.monotonic() + self.opts.run_timeout_s
        try:
            startup = min(deadline, time.monotonic() + self.opts.startup_timeout_s + 30.0)
            self._start_coordinator()
            if self._wait_for("listening", startup) and self._start_agents(startup):
                self._write_processes()
                self._wait_coordinator(deadline)
        except KeyboardInterrupt:  # let the coordinator stop the agents and write the partial result
            self._signal(COORDINATOR, signal.SIGTERM)
            self._wait_exit(COORDINATOR, self.opts.stop_timeout_s + 3.0)
            raise Interrupted(self._partial()) from None
        finally:
            self._stop_all()
        return self._collect()

    # --- processes ---------------------------------------------------------------------------

    def _common(self) -> list[str]:
        return [
            "--run-id",
            self.run_id,
            "--lease-s",
            repr(self.opts.lease_s),
            "--parent-pid",
            str(os.getpid()),
        ]

    def _endpoints(self) -> tuple[list[str], list[str]]:
        """Zenoh arguments of the coordinator and of every agent."""
        if self.opts.router is not None:
            joined = ["--mode", "client", "--connect", self.opts.router]
            return joined, joined
        if self.opts.mode == "router":
            return ["--mode", "router", "--listen", self.endpoint], [
                "--mode",
                "client",
                "--connect",
                self.endpoint,
            ]
        return ["--listen", self.endpoint], ["--connect", self.endpoint]

    def _start_coordinator(self) -> None:
        coordinator = [
            self.opts.python, "-P", "-m", "eval.cli", "channel", "--scenario", str(self.scenario_file), *self._common(),
            *self._endpoints()[0],
            "--method", self.method,
            "--seed", str(self.seed), "--reply-timeout-s", repr(self.opts.reply_timeout_s),
            "--startup-timeout-s", repr(self.opts.startup_timeout_s), "--out", str(self.work), "--json-events",
        ]  # fmt: skip
        if self.policy is not None:
            coordinator += ["--policy", str(self.policy)]
        self._spawn(COORDINATOR, coordinator, events=True)

    def _start_agents(self, deadline: float) -> bool:
        """Start the agents, at most ``max_starting`` not yet joined at a time; True once all joined."""
        masters = {m.name for m in self.scenario.masters}
        waiting, joined = sorted(self.scenario.agent_names), 0
        while joined < len(self.scenario.agent_names):
            while waiting and len(self.procs) - 1 - joined < self.opts.max_starting:
                name = waiting.pop(0)
                argv = [
                    self.opts.python,
                    "-P",
                    "-m",
                    "agents.process",
                    "--mission",
                    str(self.agent_mission_file),
                ]
                argv += [*self._common(), "--name", name]
                argv += [*self._endpoints()[1], "--join-timeout-s", repr(self.opts.startup_timeout_s + 10.0)]
                argv += [
                    "--idle-timeout-s",
                    repr(self.opts.startup_timeout_s + self.opts.reply_timeout_s + 10.0),
                ]
                if name in masters and self.policy is not None:
                    argv += ["--policy", str(self.policy)]
                self._spawn(name, argv)
            event = self._next_event(deadline, "start-up")
            self._check_starting(event)
            if event.get("event") == "joined":
                joined += 1
            elif event.get("event") == "ready":
                return True
            elif event.get("event") == "eof":
                self._coordinator_ended(deadline)
                return False
        return self._wait_for("ready", deadline)

    def _spawn(self, name: str, argv: list[str], events: bool = False) -> None:
        log = (self.work / "logs" / f"{name}.log").open("wb")
        self._logs.append(log)
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE if events else log,
            stderr=log,
            env=self.env,
            start_new_session=True,
        )
        self.procs[name] = proc
        if events:
            threading.Thread(target=self._read_events, args=(proc,), daemon=True).start()

    def _read_events(self, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None
        with contextlib.suppress(ValueError, OSError):  # the launcher closed the pipe while stopping: the end
            for line in proc.stdout:
                with contextlib.suppress(ValueError):
                    self.events.put(json.loads(line))
        self.events.put({"event": "eof"})

    def _signal(self, name: str, sig: signal.Signals) -> None:
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(sig)

    def _wait_exit(self, name: str, timeout_s: float) -> int | None:
        with contextlib.suppress(subprocess.TimeoutExpired):
            return self.procs[name].wait(timeout=max(0.0, timeout_s))
        return None

    def _stop_all(self) -> None:
        """Let every process leave (the coordinator told them to stop), then SIGTERM, then SIGKILL."""
        for name, proc in self.procs.items():
            if proc.poll() is not None and proc.returncode != 0 and name not in self.exited_early:
                self.exited_early[name] = proc.returncode
        deadline = time.monotonic() + self.opts.stop_timeout_s
        for sig in (None, signal.SIGTERM, signal.SIGKILL):
            for name in self.procs:
                if sig is not None:
                    self._signal(name, sig)
                if sig == signal.SIGTERM:
                    self._signal(
                        name, signal.SIGCONT
                    )  # a stopped (SIGSTOP) process handles SIGTERM only then
            for name in self.procs:
                self._wait_exit(name, deadline - time.monotonic())
            if all(p.poll() is not None for p in self.procs.values()):
                break
            deadline = time.monotonic() + (self.opts.stop_timeout_s if sig is None else 2.0)
        for proc in self.procs.values():
            if proc.stdout is not None:
                proc.stdout.close()
        for log in self._logs:
            log.close()

    # --- progress ----------------------------------------------------------------------------

    def _check_starting(self, event: dict[str, Any]) -> None:
        """Fail at once when an agent process ends before it joined (instead of at the start-up timeout)."""
        if event.get("event") == "joined":
            self._joined.add(str(event.get("name")))
        for name, code in self.exited_early.items():
            if name not in self._joined:
                last = _last_line(self.work / "logs" / f"{name}.log")
                raise RunFailed(f"agent {name} ended ({_status(code)}) before joining the run: {last}")

    def _wait_for(self, wanted: str, deadline: float) -> bool:
        """True once the coordinator reports ``wanted``; False if it ended first (with a result)."""
        while True:
            event = self._next_event(deadline, "start-up")
            if event.get("event") == wanted:
                return True
            if event.get("event") == "eof":
                self._coordinator_ended(deadline)
                return False

    def _wait_coordinator(self, deadline: float) -> None:
        while True:
            event = self._next_event(deadline, "the mission")
            if event.get("event") == "eof":
                self._wait_exit(COORDINATOR, deadline - time.monotonic())
                return

    def _next_event(self, deadline: float, stage: str) -> dict[str, Any]:
        while True:
            try:
                return self.events.get(timeout=0.1)
            except queue.Empty:
                pass
            self._note_exits()
            self._check_coordinator_alive(stage)
            if stage == "start-up":
                self._check_starting({})
            agents = [n for n in self.procs if n != COORDINATOR]
            if agents and all(n in self.exited_early for n in agents):
                self._orphaned_since = self._orphaned_since or time.monotonic()
                if time.monotonic() - self._orphaned_since > self.opts.lease_s + 5.0:
                    raise RunFailed(
                        f"every agent left and the coordinator did not end ({stage})", self._partial()
                    )
            if time.monotonic() >= deadline:
                raise RunFailed(
                    f"{stage} took longer than its timeout; stopped every process", self._partial()
                )

    def _check_coordinator_alive(self, stage: str) -> None:
        """Fail, naming the coordinator, once an agent left because the coordinator's token dropped.

        An agent notices a killed or hung (SIGSTOP) coordinator within the lease; the launcher then
        wakes the coordinator (SIGCONT) and asks it to stop (SIGTERM), so a coordinator that can still
        run writes its partial result before the run fails.
        """
        from agents.process.node import COORDINATOR_LOST_STATUS

        noticed = sorted(n for n, c in self.exited_early.items() if c == COORDINATOR_LOST_STATUS)
        coordinator = self.procs[COORDINATOR]
        if not noticed or coordinator.poll() is not None:
            return
        self._signal(COORDINATOR, signal.SIGCONT)
        self._signal(COORDINATOR, signal.SIGTERM)
        self._wait_exit(COORDINATOR, self.opts.stop_timeout_s + 3.0)
        raise RunFailed(
            f"the coordinator (pid {coordinator.pid}) stopped answering during {stage}: {noticed[0]} lost its "
            f"liveliness token (coordinator hung or killed; lease {self.opts.lease_s:g} s)",
            self._partial(),
        )

    def _note_exits(self) -> None:
        for name, proc in self.procs.items():
            if name != COORDINATOR and proc.poll() is not None and name not in self.exited_early:
                self.exited_early[name] = proc.returncode

    def _coordinator_ended(self, deadline: float) -> None:
        code = self._wait_exit(COORDINATOR, min(5.0, deadline - time.monotonic()))
        last = _last_line(self.work / "logs" / f"{COORDINATOR}.log")
        if code == 2 and "already in use" in last:
            raise _PortTaken
        if code == 2:
            raise BadInput(last.removeprefix("cenav: error: ") or "the coordinator rejected its input")
        if self.result_file.exists():
            return  # failed during start-up, with a result: _collect raises RunFailed
        raise RunFailed(f"the coordinator exited with status {code} before the run started: {last}")

    def _write_processes(self) -> None:
        pids = {name: proc.pid for name, proc in sorted(self.procs.items())}
        atomic_write(self.out_dir / "processes.json", json.dumps(pids, indent=2) + "\n")

    # --- result ------------------------------------------------------------------------------

    def _load(self) -> CoordinatorResult | None:
        from channel.transport.zenoh_link import CoordinatorResult

        try:
            return msgspec.msgpack.decode(self.result_file.read_bytes(), type=CoordinatorResult)
        except (OSError, msgspec.DecodeError, msgspec.ValidationError):
            return None

    def _partial(self) -> MissionResult | None:
        result = self._load()
        return None if result is None else self._mission(result)

    def _mission(self, result: CoordinatorResult) -> MissionResult:
        plan = plan_from_records(self.scenario, result.records)
        return MissionResult(self.scenario, self.method, self.seed, result.records, result.deliveries, plan)

    def _collect(self) -> MissionResult:
        result = self._load()
        if result is None:
            code = self.procs[COORDINATOR].returncode
            last = _last_line(self.work / "logs" / f"{COORDINATOR}.log")
            raise RunFailed(f"the coordinator ended (status {code}) without a result: {last}")
        self._write_summary(result)
        mission = self._mission(result)
        if result.status != "ok":
            raise RunFailed(result.message + self._exit_note(), partial=mission)
        return mission

    def _exit_note(self) -> str:
        died = {n: c for n, c in self.exited_early.items() if n != COORDINATOR and c != 0}
        if not died:
            return ""
        return " [exited early: " + ", ".join(f"{n} ({_status(c)})" for n, c in sorted(died.items())) + "]"

    def _write_summary(self, result: CoordinatorResult) -> None:
        summary = {
            "run_id": self.run_id,
            "endpoint": self.endpoint,
            "status": result.status,
            "message": result.message,
            "processes": msgspec.to_builtins(result.processes),
            "rejected": result.rejected,
            "foreign_traffic": foreign_traffic(result.rejected),
            "coordinator_sent": result.sent,
            "last_cycle": result.last_cycle,
            "startup_s": result.startup_s,
            "mission_s": result.mission_s,
            "coordinator_cpu_s": result.coordinator_cpu_s,
        }
        write_json(self.out_dir / "distributed.json", distributed_file(summary))


def plan_from_records(scenario: Scenario, records: list[Any]) -> np.ndarray:
    """The joint plan the masters executed, from their trace rows (-1 where a row is missing)."""
    steps = scenario.mission.steps
    column = {m.name: i for i, m in enumerate(scenario.masters)}
    plan = np.full((steps, len(column)), -1, dtype=np.int64)
    for r in records:
        if r.agent in column and 0 <= r.cycle < steps:
            plan[r.cycle, column[r.agent]] = r.action
    return plan


def _status(code: int) -> str:
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"signal {signal.Signals(-code).name}"
    return f"status {code}"


def _last_line(path: Path) -> str:
    with contextlib.suppress(OSError):
        lines = [ln for ln in path.read_text(encoding="utf-8", errors="replace").splitlines() if ln.strip()]
        return lines[-1].strip() if lines else ""
    return ""
