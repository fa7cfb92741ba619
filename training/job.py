"""What to train: a ``TrainingJob`` (problem, state encoding, configs, seeds, engine) built from a scenario.

The engine is chosen here, once (``training.engine.Engine.choose``); ``training.session.Session`` and
``training.ce.CETrainer`` carry it.  ``training_job`` is the one way the CLI (``cenav train``) and the
reproduction (``cenav reproduce``) turn a scenario into a job.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import msgspec

from agents.config import FilterConfig, MasterConfig, MdpConfig, MissionConfig, NoiseConfig, SlaveConfig
from agents.planning.planners import PlanningProblem, planning_problem, sensing_model, vehicle_depth_offsets_m
from agents.planning.policy import StateSpec, state_spec
from channel.acoustic.config import ChannelConfig
from training.config import CostConfig, TrainingConfig
from training.engine import KERNEL, Engine


class ProblemScenario(Protocol):
    """The parts of a scenario (``eval.scenario.Scenario``, a msgspec struct) a planning problem is built of."""

    @property
    def mission(self) -> MissionConfig: ...
    @property
    def masters(self) -> list[MasterConfig]: ...
    @property
    def slaves(self) -> list[SlaveConfig]: ...
    @property
    def mdp(self) -> MdpConfig: ...
    @property
    def cost(self) -> CostConfig: ...
    @property
    def noise(self) -> NoiseConfig: ...
    @property
    def filter(self) -> FilterConfig: ...
    @property
    def channel(self) -> ChannelConfig: ...


class TrainingScenario(ProblemScenario, Protocol):
    """The parts of a scenario a training reads."""

    @property
    def name(self) -> str: ...
    @property
    def training(self) -> TrainingConfig: ...


def training_problem(scenario: ProblemScenario) -> tuple[PlanningProblem, StateSpec]:
    """The planning problem of a scenario, with the slaves' sensing model (what the information cost
    reads: odometry and range noise, launch std, the channel, the range window [r_min, r_fit] of
    ``[cost]``, the vehicles' depth offsets, whose slant ranges the costs see), and its state encoding
    (every state feature checked to fit a 64-bit word).

    Raises:
        BadInput: a state feature without values (``StateSpec.check``).
    """
    window_m = (scenario.cost.r_min_m, scenario.cost.r_fit_m)
    mission = scenario.mission
    depths = vehicle_depth_offsets_m(scenario.masters, scenario.slaves, mission.steps, mission.dt)
    sensing = sensing_model(scenario.noise, scenario.filter, scenario.channel, window_m, depths, scenario.masters)
    problem = planning_problem(scenario.mission, scenario.masters, scenario.slaves, scenario.mdp, sensing)
    spec = state_spec(scenario.mdp, len(scenario.masters), len(scenario.slaves), scenario.mission.steps)
    spec.check()
    return problem, spec


@dataclass(frozen=True)
class TrainingJob:
    """What to train.

    Attributes:
        problem: The planning problem.
        spec: The state encoding.
        cost: Cost parameters.
        training: Trainer parameters.
        seeds: One training seed per run.
        provenance: Plain data identifying the job (scenario name and content); a resumed job must match.
        engine: Which code trains, on which device (chosen once, by ``Engine.choose``).
    """

    problem: PlanningProblem
    spec: StateSpec
    cost: CostConfig
    training: TrainingConfig
    seeds: tuple[int, ...]
    provenance: dict[str, Any] = field(default_factory=dict)
    engine: Engine = KERNEL


def training_job(
    scenario: TrainingScenario, seeds: Sequence[int], device: str = "cpu", engine: str = "auto"
) -> TrainingJob:
    """The ``TrainingJob`` of a scenario for ``seeds``, with the engine ``engine`` on ``device``.

    Raises:
        BadInput: a state feature without values, an unknown engine, the kernel off the CPU or a
            CUDA device torch does not see.
    """
    problem, spec = training_problem(scenario)
    chosen = Engine.choose(engine, device)
    provenance = {"scenario": scenario.name, "scenario_content": msgspec.to_builtins(scenario)}
    cost = resolved_window(problem, scenario.cost)
    return TrainingJob(problem, spec, cost, scenario.training, tuple(int(s) for s in seeds), provenance, chosen)


def resolved_window(problem: PlanningProblem, cost: CostConfig) -> CostConfig:
    """``cost`` with ``window = "auto"`` of the information cost decided for ``problem``: ``"hard"`` where a
    baseline plan keeps every range in the window (a feasible plan exists, so feasibility comes first),
    ``"soft"`` where none does (every plan leaves the window; the weighted sum keeps the information in play).
    Other settings are returned as they are."""
    if not cost.window_by_job:
        return cost
    from training.feasibility import baseline_feasibility

    feasible = any(b["feasible"] for b in baseline_feasibility(problem, cost).values())
    return msgspec.structs.replace(cost, window="hard" if feasible else "soft")
