"""One mission, in process: the agents' part of the scenario, the cores, the channel, the coordinator.

The scenario → cores wiring is ``agents.cores.mission`` (the one every distributed AUV process uses
too); this module adds the channel and the coordinator and returns the trace.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.cores.inproc import InProcessLink
from agents.cores.mission import AgentMission, Method, build_mission_cores, mission_plan
from channel.acoustic.factory import make_channel
from channel.common.messages import DeliveryLogEntry, NodeRecord
from channel.coordinator import Coordinator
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


def agent_mission(scenario: Scenario) -> AgentMission:
    """The agents' part of ``scenario`` (what an AUV process is built from)."""
    return AgentMission(
        name=scenario.name,
        mission=scenario.mission,
        masters=scenario.masters,
        slaves=scenario.slaves,
        noise=scenario.noise,
        filter=scenario.filter,
        channel=scenario.channel,
        mdp=scenario.mdp,
        baselines=scenario.baselines,
        planner=scenario.planner,
        range_window_m=(scenario.cost.r_min_m, scenario.cost.r_fit_m),
        reports=scenario.reports,
        guidance=scenario.guidance,
        environment=scenario.environment,
    )


def run_inproc(scenario: Scenario, method: Method, seed: int) -> MissionResult:
    """Run one mission of ``scenario`` with ``method`` and root ``seed`` in this process."""
    mission = agent_mission(scenario)
    plan = mission_plan(mission, method, seed)
    cores = build_mission_cores(mission, method, seed, plan)
    coordinator = Coordinator(
        InProcessLink(cores),
        make_channel(scenario.channel, seed),
        scenario.mission.steps,
        scenario.mission.dt,
    )
    records = coordinator.run()
    return MissionResult(scenario, method.name, seed, records, list(coordinator.deliveries), plan)
