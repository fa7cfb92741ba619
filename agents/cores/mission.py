"""One mission's agents: the configs they are built from, the method they run, and the wiring to cores.

``AgentMission`` (``agents.cores.agent_mission``) is the agents' part of a scenario; ``agents.methods``
builds a method by name; ``mission_plan`` runs its planner, and ``build_core`` / ``build_mission_cores``
turn the mission into cores.  The in-process run and every distributed AUV process go through these
functions, so both build the very same cores.
"""

from __future__ import annotations

import msgspec
import numpy as np

from agents.cores.agent_mission import AgentMission, agent_mission_of
from agents.cores.core import AgentCore
from agents.cores.factory import build_master, build_slave, compute_plan
from agents.cores.master import Replanner
from agents.methods import Method
from agents.models.odometry import OdometryModel
from agents.planning.belief import PingModel, SlaveBelief
from agents.planning.planners import PlanningProblem, planning_problem, sensing_model, vehicle_depth_offsets_m
from channel.acoustic.config import transmit_offset_s
from channel.acoustic.delivery import delivery_probability
from common.errors import BadInput

__all__ = [
    "AgentMission",
    "agent_mission_of",
    "build_core",
    "build_mission_cores",
    "closed_loop_replanner",
    "mission_plan",
    "mission_problem",
    "ping_model",
]


def mission_plan(mission: AgentMission, method: Method, seed: int) -> np.ndarray:
    """The joint plan (N, M) the masters execute for ``method`` and root ``seed``."""
    return compute_plan(method.planner, mission_problem(mission), seed)


def mission_problem(mission: AgentMission) -> PlanningProblem:
    """The planning problem of ``mission``, with its sensing model (for information planners)."""
    steps, dt_s = mission.mission.steps, mission.mission.dt
    depths = vehicle_depth_offsets_m(mission.masters, mission.slaves, steps, dt_s)
    sensing = sensing_model(
        mission.noise, mission.filter, mission.channel, mission.range_window_m, depths, mission.masters
    )
    return planning_problem(mission.mission, mission.masters, mission.slaves, mission.mdp, sensing)


def build_core(
    mission: AgentMission,
    name: str,
    *,
    filter_kind: str,
    seed: int,
    plan: np.ndarray | None,
    method: Method | None = None,
) -> AgentCore:
    """Build the one core ``name`` (a master needs the joint ``plan``; a slave ignores it).

    With ``planner.state_from = "reports"`` a master replans from its belief with ``method``'s planner
    (``closed_loop_replanner``).

    Raises:
        BadInput: ``name`` is not an agent of ``mission``, or a master was given no plan (or, in closed
            loop, no method).
    """
    slaves = [s.name for s in mission.slaves]
    if name in slaves:
        config = msgspec.structs.replace(mission.filter, kind=filter_kind)
        return build_slave(mission, slaves.index(name), seed=seed, filter_config=config)
    masters = [m.name for m in mission.masters]
    if name not in masters:
        raise BadInput(f"--name {name!r}: no agent of that name in scenario {mission.name!r}")
    if plan is None:
        raise BadInput(f"--name {name!r}: a master needs the joint plan")
    index = masters.index(name)
    replanner = None
    if mission.planner.state_from == "reports":
        if method is None:
            raise BadInput(f"--name {name!r}: a master replanning from reports needs its method")
        replanner = closed_loop_replanner(mission, index, method, seed)
    return build_master(mission, index, plan=plan, seed=seed, replanner=replanner)


def closed_loop_replanner(mission: AgentMission, index: int, method: Method, seed: int = 0) -> Replanner:
    """Master ``index``'s online planning from its belief of the slaves (``planner.state_from =
    "reports"``): the belief started at launch, and ``method``'s planner's ``belief_planner(seed)``
    deciding from it (``agents.methods.Replanning``)."""
    if not method.replans:
        raise BadInput(f"planner.state_from: 'reports': method {method.name!r} does not replan from a belief")
    problem = mission_problem(mission)
    planner = method.planner.belief_planner(seed)  # type: ignore[attr-defined]
    odometry = OdometryModel(mission.noise.slave_distance_std_m, mission.noise.slave_heading_std_rad)
    belief = SlaveBelief(
        problem.slave_names,
        problem.slave_nodes_m,
        odometry,
        mission.filter.initial_std_m,
        ping_model(mission) if mission.planner.ping_credit else None,
        shift_by_reports=mission.planner.belief_mean == "reports",
    )
    return Replanner(
        planner=planner,
        mission=planner.prepare(problem),
        belief=belief,
        index=index,
        speeds_mps=np.asarray(problem.master_speeds_mps, dtype=float),
        actions_rps=np.asarray(problem.actions_rps, dtype=float),
        dt_s=problem.dt_s,
        x_m=problem.master_starts_m[:, 0].astype(float),
        y_m=problem.master_starts_m[:, 1].astype(float),
        heading_rad=np.asarray(problem.master_headings_rad, dtype=float),
    )


def ping_model(mission: AgentMission) -> PingModel:
    """What a master knows of the masters' pings (range noise, slots, the channel's delivery probability),
    for its belief to credit the pings sent since each report."""
    count, dt_s = len(mission.masters), mission.mission.dt
    offsets_s = [transmit_offset_s(mission.channel, i, count, dt_s) for i in range(count)]
    return PingModel(
        range_std_m=mission.noise.range_std_m,
        fractions=tuple(o / dt_s for o in offsets_s),
        delivery=delivery_probability(mission.channel, count),
    )


def build_mission_cores(
    mission: AgentMission, method: Method, seed: int, plan: np.ndarray
) -> dict[str, AgentCore]:
    """Every core of the mission, keyed by name, masters first."""
    return {
        name: build_core(mission, name, filter_kind=method.filter_kind, seed=seed, plan=plan, method=method)
        for name in mission.agent_names
    }
