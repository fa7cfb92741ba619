"""One mission, in process: build the cores, the channel and the coordinator, run, return the trace."""

from __future__ import annotations

from dataclasses import dataclass

import msgspec
import numpy as np

from agents.cores.core import AgentCore
from agents.cores.factory import build_cores, compute_plan
from agents.cores.inproc import InProcessLink
from agents.planning.planners import planning_problem
from channel.acoustic.factory import make_channel
from channel.common.messages import DeliveryLogEntry, NodeRecord
from channel.coordinator import Coordinator
from eval.methods import Method
from eval.scenario import Scenario


@dataclass(frozen=True)
class MissionResult:
    """The trace of one mission.

    Attributes:
        scenario: The scenario as run.
        method: Method name.
        seed: Root seed of the run.
        records: Every agent's node records, sorted by (agent, cycle).
        deliveries: The channel's delivery trace.
        plan: The masters' joint action plan, shape (N, M).
    """

    scenario: Scenario
    method: str
    seed: int
    records: list[NodeRecord]
    deliveries: list[DeliveryLogEntry]
    plan: np.ndarray


def mission_plan(scenario: Scenario, method: Method, seed: int) -> np.ndarray:
    """The joint plan the masters execute for ``method`` and ``seed``."""
    problem = planning_problem(scenario.mission, scenario.masters, scenario.slaves, scenario.mdp)
    return compute_plan(method.planner, problem, seed)


def build_mission_cores(
    scenario: Scenario, method: Method, seed: int, plan: np.ndarray
) -> dict[str, AgentCore]:
    """Every core of the mission, keyed by name."""
    return build_cores(
        mission=scenario.mission,
        masters=scenario.masters,
        slaves=scenario.slaves,
        noise=scenario.noise,
        filter_config=msgspec.structs.replace(scenario.filter, kind=method.filter_kind),
        channel=scenario.channel,
        plan=plan,
        actions_rps=np.asarray(scenario.mdp.actions_rps),
        seed=seed,
    )


def run_inproc(scenario: Scenario, method: Method, seed: int) -> MissionResult:
    """Run one mission of ``scenario`` with ``method`` and root ``seed`` in this process."""
    plan = mission_plan(scenario, method, seed)
    cores = build_mission_cores(scenario, method, seed, plan)
    coordinator = Coordinator(
        InProcessLink(cores),
        make_channel(scenario.channel, seed),
        scenario.mission.steps,
        scenario.mission.dt,
    )
    records = coordinator.run()
    return MissionResult(scenario, method.name, seed, records, list(coordinator.deliveries), plan)
