"""One mission's agents: the configs they are built from, the method they run, and the wiring to cores.

``AgentMission`` is the agents' part of a scenario (no training or cost tables).  ``make_method`` maps a
method name to the masters' planner and the slaves' filter kind, ``mission_plan`` runs the planner, and
``build_core`` / ``build_mission_cores`` turn the configs into cores.  The in-process run and every
distributed AUV process go through these functions, so both build the very same cores.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import msgspec
import numpy as np

from agents.config import (
    BaselineConfig,
    EnvironmentConfig,
    FilterConfig,
    GuidanceConfig,
    MasterConfig,
    MdpConfig,
    MissionConfig,
    NoiseConfig,
    PlannerConfig,
    ReportsConfig,
    SlaveConfig,
)
from agents.cores.core import AgentCore
from agents.cores.factory import build_master, build_slave, compute_plan
from agents.cores.master import BeliefPlanner, Replanner
from agents.models.odometry import OdometryModel
from agents.planning.belief import PingModel, PolicyFromBelief, SlaveBelief
from agents.planning.fim import delivery_probability
from agents.planning.planners import Planner, PlanningProblem, planning_problem, sensing_model
from agents.planning.policy import PolicyPlanner
from agents.registry import resolve_planner
from channel.acoustic.config import ChannelConfig, transmit_offset_s
from channel.common.errors import BadInput
from channel.common.seeding import child_rng


class AgentMission(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Every config the agents of one mission are built from (the agents' part of a scenario).

    Attributes:
        name: Scenario name.
        mission: Cycles and cycle length.
        masters: Master AUVs, in scenario order (the plan's column order).
        slaves: Slave AUVs, in scenario order.
        noise: Sensor noise.
        filter: Slave estimator (its ``kind`` is the default of methods that do not choose one).
        channel: Acoustic channel (sound speed, TDMA slots).
        mdp: Action set and state discretisation.
        baselines: Hand-made planners' parameters.
        planner: Options of the information planner ``fim`` (and what the masters plan from).
        range_window_m: ``(r_min, r_fit)``: the master–slave ranges an information planner keeps, metres.
        reports: The slaves' acoustic reports.
        guidance: How the slaves steer along their planned paths.
        environment: The ocean current.
    """

    name: Annotated[str, msgspec.Meta(min_length=1, max_length=128)]
    mission: MissionConfig
    masters: Annotated[list[MasterConfig], msgspec.Meta(min_length=1)]
    slaves: Annotated[list[SlaveConfig], msgspec.Meta(min_length=1)]
    noise: NoiseConfig
    filter: FilterConfig
    channel: ChannelConfig
    mdp: MdpConfig
    baselines: BaselineConfig
    planner: PlannerConfig = msgspec.field(default_factory=PlannerConfig)
    range_window_m: tuple[float, float] = (100.0, 700.0)
    reports: ReportsConfig = msgspec.field(default_factory=ReportsConfig)
    guidance: GuidanceConfig = msgspec.field(default_factory=GuidanceConfig)
    environment: EnvironmentConfig = msgspec.field(default_factory=EnvironmentConfig)

    @property
    def agent_names(self) -> list[str]:
        """Every agent name, masters first."""
        return [m.name for m in self.masters] + [s.name for s in self.slaves]


@dataclass(frozen=True)
class Method:
    """A method: a planner for the masters and a filter kind for the slaves."""

    name: str
    planner: Planner
    filter_kind: str

    @property
    def uses_ranges(self) -> bool:
        """Whether the slaves' estimator uses ranges (everything but dead reckoning)."""
        return self.filter_kind != "dr"


CLOSED_LOOP_METHODS = ("fim", "ce", "ce-sampled")
"""The methods that can plan from the masters' belief of the slaves (``planner.state_from = "reports"``)."""


def fim_planner(options: PlannerConfig) -> Any:
    """The ``fim`` planner with a scenario's ``[planner]`` options."""
    return resolve_planner("fim")(
        horizon=options.horizon,
        criterion=options.criterion,
        penalty=options.penalty,
        max_leaves=options.max_leaves,
        hold_cycles=options.hold_cycles,
        tail_cycles=options.tail_cycles,
        guard_cycles=options.guard_cycles,
        range_curvature=options.range_curvature,
    )


def make_method(name: str, mission: AgentMission, policy: Path | None = None) -> Method:
    """Build the method ``name`` for ``mission`` (``policy`` is the checkpoint ``ce`` needs).

    ``dr`` is dead reckoning (straight masters, the ``dr`` filter); ``zigzag`` reads its legs from
    ``mission.baselines``; ``ce`` / ``ce-sampled`` run a trained policy greedily / by sampling; any other
    name is a registered planner (or ``module:attr``) run with the mission's filter.

    With ``planner.state_from = "reports"`` only the methods that plan from the slaves' positions may run
    (``fim``, ``ce``, ``ce-sampled``): their masters replan every cycle from their belief of the slaves
    (``closed_loop_replanner``); the fixed baselines plan nothing from the slaves.

    Raises:
        BadInput: an unknown planner, ``ce`` without a policy, or a method that cannot plan from reports.
    """
    if mission.planner.state_from == "reports" and name not in CLOSED_LOOP_METHODS:
        raise BadInput(
            f"planner.state_from: 'reports' replans every cycle with fim or a trained policy (ce, "
            f"ce-sampled); method {name!r} plans nothing from the slaves (set planner.state_from = 'planned')"
        )
    if name == "dr":
        return Method(name, resolve_planner("straight")(), "dr")
    if name == "zigzag":
        b = mission.baselines
        planner = resolve_planner("zigzag")(b.zigzag_course_deg, b.zigzag_amplitude_deg, b.zigzag_leg_steps)
        return Method(name, planner, mission.filter.kind)
    if name in ("ce", "ce-sampled"):
        if policy is None:
            raise BadInput(
                f"--methods {name}: needs --policy FILE (a trained policy.pt or its exported .npz)"
            )
        planner = resolve_planner("ce")(policy=policy, sampled=name == "ce-sampled")
        return Method(name, planner, mission.filter.kind)
    if name == "fim":
        planner = fim_planner(mission.planner)
        return Method(name, planner, mission.filter.kind)
    return Method(name, resolve_planner(name)(), mission.filter.kind)


def mission_plan(mission: AgentMission, method: Method, seed: int) -> np.ndarray:
    """The joint plan (N, M) the masters execute for ``method`` and root ``seed``."""
    return compute_plan(method.planner, mission_problem(mission), seed)


def mission_problem(mission: AgentMission) -> PlanningProblem:
    """The planning problem of ``mission``, with its sensing model (for information planners)."""
    sensing = sensing_model(mission.noise, mission.filter, mission.channel, mission.range_window_m)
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
    (``closed_loop_replanner``; ``None``: ``fim`` with the scenario's options).

    Raises:
        BadInput: ``name`` is not an agent of ``mission``, or a master was given no plan.
    """
    masters = [m.name for m in mission.masters]
    for index, s in enumerate(mission.slaves):
        if s.name == name:
            return build_slave(
                s,
                mission=mission.mission,
                noise=mission.noise,
                filter_config=msgspec.structs.replace(mission.filter, kind=filter_kind),
                channel=mission.channel,
                master_names=masters,
                seed=seed,
                reports=mission.reports,
                guidance=mission.guidance,
                current=mission.environment.current,
                slave_index=index,
                slave_count=len(mission.slaves),
            )
    if name not in masters:
        raise BadInput(f"--name {name!r}: no agent of that name in scenario {mission.name!r}")
    if plan is None:
        raise BadInput(f"--name {name!r}: a master needs the joint plan")
    index = masters.index(name)
    closed = mission.planner.state_from == "reports"
    return build_master(
        index,
        mission.masters[index],
        mission=mission.mission,
        noise=mission.noise,
        channel=mission.channel,
        plan=plan,
        actions_rps=np.asarray(mission.mdp.actions_rps),
        seed=seed,
        current=mission.environment.current,
        replanner=closed_loop_replanner(mission, index, method, seed) if closed else None,
    )


def closed_loop_replanner(
    mission: AgentMission, index: int, method: Method | None = None, seed: int = 0
) -> Replanner:
    """Master ``index``'s online planning from its belief of the slaves (``planner.state_from =
    "reports"``): the belief started at launch, and ``method``'s planner from that belief.

    ``fim`` (or ``method = None``) runs ``FimPlanner.decide_from_belief`` with the scenario's options; a
    trained policy (``ce``, ``ce-sampled``) runs ``PolicyFromBelief`` (the sampled one draws from the run's
    planner generator, ``child_rng(seed, "planner")``, the same in every master).
    """
    problem = mission_problem(mission)
    planner: BeliefPlanner
    if method is not None and isinstance(method.planner, PolicyPlanner):
        rng = child_rng(seed, "planner") if method.planner.sampled else None
        planner = PolicyFromBelief(method.planner.policy, rng)
    else:
        planner = fim_planner(mission.planner)
    odometry = OdometryModel(mission.noise.slave_distance_std_m, mission.noise.slave_heading_std_rad)
    pings = ping_model(mission)
    belief = SlaveBelief(
        problem.slave_names, problem.slave_nodes_m, odometry, mission.filter.initial_std_m, pings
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
