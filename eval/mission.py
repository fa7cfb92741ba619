"""One mission, in process: the agents' part of the scenario, the cores, the channel, the coordinator.

The scenario → cores wiring is ``agents.cores.mission`` (the one every distributed AUV process uses
too); this module adds the channel and the coordinator and returns the trace.

A planner that draws nothing from its generator plans the same for every seed (its only other input is
the planning problem), so the process keeps that plan in its one plan cache (``agents.planning.plan_cache``)
and hands out copies (``plan_for``): a trained policy's greedy rollout, the zigzag or the information
planner run once per Monte Carlo worker instead of once per seed.  Whether the planner drew is read off the
generator itself (its state and its spawned children before and after), so no planner has to declare it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agents.cores.factory import compute_plan
from agents.cores.inproc import InProcessLink
from agents.cores.mission import AgentMission, agent_mission_of, build_mission_cores, mission_problem
from agents.methods import Method
from agents.planning.plan_cache import cached_plan, keep_plan
from agents.planning.planners import Planner, PlanningProblem
from channel.acoustic.factory import make_channel
from channel.coordinator import Coordinator
from channel.messages import DeliveryLogEntry, NodeRecord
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
    return agent_mission_of(scenario, (scenario.cost.r_min_m, scenario.cost.r_fit_m))


class _DrawWatch:
    """A planner seen through: whether its last ``plan`` drew from (or spawned off) its generator."""

    def __init__(self, planner: Planner) -> None:
        self.planner = planner
        self.drew = True

    def plan(self, problem: PlanningProblem, rng: np.random.Generator) -> np.ndarray:
        """The planner's plan; records whether the generator moved."""
        before = (rng.bit_generator.state, rng.bit_generator.seed_seq.n_children_spawned)  # type: ignore[attr-defined]
        plan = self.planner.plan(problem, rng)
        after = (rng.bit_generator.state, rng.bit_generator.seed_seq.n_children_spawned)  # type: ignore[attr-defined]
        self.drew = after != before
        return plan


def plan_for(mission: AgentMission, method: Method, seed: int) -> np.ndarray:
    """The joint plan (N, M) of ``method`` for root ``seed`` (``mission_plan``), computed once per process
    for a planner that draws nothing from its generator (``agents.planning.plan_cache``)."""
    problem = mission_problem(mission)
    cached = cached_plan(method.planner, problem)
    if cached is not None:
        return cached.copy()
    watch = _DrawWatch(method.planner)
    plan = compute_plan(watch, problem, seed)
    if not watch.drew:
        keep_plan(method.planner, problem, plan)
    return plan


def run_inproc(
    scenario: Scenario, method: Method, seed: int, on_tick: Callable[[float], None] | None = None
) -> MissionResult:
    """Run one mission of ``scenario`` with ``method`` and root ``seed`` in this process.

    ``on_tick(time_s)`` (e.g. a progress bar) hears of every node tick, at simulated time ``time_s``.
    """
    mission = agent_mission(scenario)
    plan = plan_for(mission, method, seed)
    cores = build_mission_cores(mission, method, seed, plan)
    coordinator = Coordinator(
        InProcessLink(cores),
        make_channel(scenario.channel, seed, scenario.environment.sound_speed),
        scenario.mission.steps,
        scenario.mission.dt,
        on_tick,
    )
    records = coordinator.run()
    return MissionResult(scenario, method.name, seed, records, list(coordinator.deliveries), plan)
