"""Distributed missions: one OS process per agent plus the channel coordinator, meeting over Zenoh.

``run_distributed`` writes the scenario to ``DIR/distributed/``, starts ``cenav channel`` and one
AUV process per agent as separate processes (each in its own session, so Ctrl-C reaches only the
launcher, which then stops them), writes ``DIR/processes.json`` (name → pid, coordinator included) as
soon as every agent has joined, follows the simulated time the coordinator reports node by node (``on_tick``),
waits for the coordinator's result and stops every process, on success,
failure and Ctrl-C alike.  The run secret reaches the children through their environment only.

Each agent is a ``python -P -m agents.process`` process that loads the agents' part of the scenario
from ``DIR/distributed/agent-mission.json`` and imports nothing from ``eval``.  It builds its core with
``agents.cores.mission``, the wiring ``eval.mission.run_inproc`` uses, from the same method and seed, so
a distributed run gives the in-process trace bit for bit.

The launcher's parts live in ``eval.launch``: the options (``DistributedOptions``), the children's command
lines, the processes and their signals, the coordinator's events, and the report.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from agents.process.startup import check_agent_names, write_agent_mission
from channel.transport.wire import COORDINATOR, SECRET_ENV
from channel.transport.zenoh_config import loopback_endpoint
from common.atomic import atomic_write
from common.errors import BadInput, Interrupted, RunFailed
from eval.launch.children import Children, last_line
from eval.launch.commands import ChildCommands
from eval.launch.events import CoordinatorEvents, PortTaken, RunMonitor
from eval.launch.options import DistributedOptions
from eval.launch.report import exit_note, load_result, mission_result, plan_from_records, write_summary
from eval.methods import make_method
from eval.mission import MissionResult, agent_mission
from eval.scenario import Scenario, to_toml

__all__ = ["AGENT_MISSION_FILE", "DistributedOptions", "plan_from_records", "run_distributed"]

AGENT_MISSION_FILE = "agent-mission.json"
#: Launch attempts on a fresh free port when someone else takes the chosen one first.
PORT_ATTEMPTS = 3
#: Beyond the start-up timeout, how long the launcher waits for the coordinator to report every agent, s.
STARTUP_MARGIN_S = 30.0


def run_distributed(
    scenario: Scenario,
    method: str,
    seed: int,
    out_dir: Path,
    policy: Path | None = None,
    *,
    options: DistributedOptions | None = None,
    on_tick: Callable[[float], None] | None = None,
) -> MissionResult:
    """Run one mission with one process per agent plus the coordinator; return its trace.

    Writes ``out_dir/processes.json`` once every process is up, ``out_dir/distributed.json`` (processes,
    rejected-message counts, timings) and the processes' logs under ``out_dir/distributed/``.

    Args:
        scenario: The mission.
        method: The method name (as ``eval.methods.make_method`` takes it).
        seed: The root seed.
        out_dir: Where the run's files go.
        policy: The trained policy of a ``ce`` run.
        options: How to launch and bound the run (default ``DistributedOptions()``).
        on_tick: Hears the simulated time of each node tick as the coordinator passes it, seconds (the
            coordinator's ``tick`` events; e.g. a progress bar).

    Raises:
        BadInput: a bad method, agent name or endpoint (nothing is started).
        RunFailed: the run failed (an agent died, hung or failed, a timeout); ``partial`` holds the
            ``MissionResult`` computed so far (``None`` when nothing was).
    """
    opts = DistributedOptions() if options is None else options
    check_agent_names(agent_mission(scenario))
    make_method(method, scenario, policy)  # a bad method or policy fails here, before any process starts
    job = _Job(scenario, method, seed, Path(out_dir), policy)
    (job.work / "logs").mkdir(parents=True, exist_ok=True)
    atomic_write(job.scenario_file, to_toml(scenario))
    write_agent_mission(agent_mission(scenario), job.work / AGENT_MISSION_FILE)
    run_id = opts.run_id or f"{re.sub(r'[^A-Za-z0-9_.-]', '_', scenario.name)[:40]}-{secrets.token_hex(4)}"
    for attempt in range(PORT_ATTEMPTS):
        endpoint = opts.listen or loopback_endpoint()
        try:
            return _Launch(job, opts, run_id, endpoint, on_tick).run()
        except PortTaken:
            if opts.listen is not None or opts.router is not None or attempt == PORT_ATTEMPTS - 1:
                raise BadInput(f"listen {endpoint}: address already in use") from None
    raise AssertionError("unreachable")


@dataclass(frozen=True)
class _Job:
    """What one distributed run computes, and where it writes."""

    scenario: Scenario
    method: str
    seed: int
    out_dir: Path
    policy: Path | None

    @property
    def work(self) -> Path:
        """``DIR/distributed``: the scenario as run, the agent mission, the result, the logs."""
        return self.out_dir / "distributed"

    @property
    def scenario_file(self) -> Path:
        """The scenario as the coordinator loads it."""
        return self.work / "scenario.toml"


class _Launch:
    """One attempt at a distributed run: start the processes, follow them, collect the result."""

    def __init__(
        self,
        job: _Job,
        opts: DistributedOptions,
        run_id: str,
        endpoint: str,
        on_tick: Callable[[float], None] | None = None,
    ) -> None:
        self.job, self.opts, self.run_id, self.endpoint = job, opts, run_id, endpoint
        self.result_file = job.work / "result.msgpack"
        self.commands = ChildCommands(opts, run_id, endpoint, job.work)
        env = dict(os.environ, PYTHONUNBUFFERED="1", **{SECRET_ENV: opts.token or secrets.token_hex(32)})
        self.children = Children(job.work / "logs", env)
        self.events = CoordinatorEvents()
        self.monitor = RunMonitor(self.children, self.events, opts, self.result_file, self._partial, on_tick)

    def run(self) -> MissionResult:
        """Start, follow and stop every process; the mission, or ``RunFailed`` / ``Interrupted``."""
        self.result_file.unlink(missing_ok=True)
        (self.job.out_dir / "processes.json").unlink(missing_ok=True)
        deadline = time.monotonic() + self.opts.run_timeout_s
        try:
            startup = min(deadline, time.monotonic() + self.opts.startup_timeout_s + STARTUP_MARGIN_S)
            job = self.job
            coordinator = self.commands.coordinator(job.scenario_file, job.method, job.seed, job.policy)
            self.children.spawn(COORDINATOR, coordinator, read_stdout=self.events.read)
            if self.monitor.wait_for("listening", startup) and self._start_agents(startup):
                pids = json.dumps(self.children.pids(), indent=2) + "\n"
                atomic_write(self.job.out_dir / "processes.json", pids)
                self.monitor.wait_coordinator(deadline)
        except KeyboardInterrupt:  # let the coordinator stop the agents and write the partial result
            self.children.signal(COORDINATOR, signal.SIGTERM)
            self.children.wait_exit(COORDINATOR, self.opts.stop_timeout_s + 3.0)
            raise Interrupted(self._partial()) from None
        finally:
            self.children.stop_all(self.opts.stop_timeout_s)
        return self._collect()

    def _start_agents(self, deadline: float) -> bool:
        """Start the agents, at most ``max_starting`` not yet joined at a time; True once all joined."""
        masters = {m.name for m in self.job.scenario.masters}
        waiting, joined = sorted(self.job.scenario.agent_names), 0
        mission_file = self.job.work / AGENT_MISSION_FILE
        while joined < len(self.job.scenario.agent_names):
            while waiting and len(self.children.agents()) - joined < self.opts.max_starting:
                name = waiting.pop(0)
                policy = self.job.policy if name in masters else None
                self.children.spawn(name, self.commands.agent(mission_file, name, policy))
            event = self.monitor.next_event(deadline, "start-up")
            self.monitor.check_starting(event)
            if event.get("event") == "joined":
                joined += 1
            elif event.get("event") == "ready":
                return True
            elif event.get("event") == "eof":
                self.monitor.coordinator_ended(deadline)
                return False
        return self.monitor.wait_for("ready", deadline)

    def _partial(self) -> MissionResult | None:
        result = load_result(self.result_file)
        return (
            None
            if result is None
            else mission_result(self.job.scenario, self.job.method, self.job.seed, result)
        )

    def _collect(self) -> MissionResult:
        result = load_result(self.result_file)
        if result is None:
            code = self.children.procs[COORDINATOR].returncode
            last = last_line(self.children.log(COORDINATOR))
            raise RunFailed(f"the coordinator ended (status {code}) without a result: {last}")
        write_summary(self.job.out_dir, self.run_id, self.endpoint, result)
        mission = mission_result(self.job.scenario, self.job.method, self.job.seed, result)
        if result.status != "ok":
            raise RunFailed(result.message + exit_note(self.children.exited_early), partial=mission)
        return mission
