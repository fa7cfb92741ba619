"""The masters' planning MDP as a PettingZoo ``ParallelEnv`` and a single-agent Gymnasium ``Env``.

The environment is the problem the CE trainer solves, stepped one node at a time in numpy:

* **Agents:** the masters, by name (``possible_agents``, scenario order).
* **Actions:** ``Discrete(A)``: the index of the eq. (28) turn rate ``mdp.actions_rps[a]`` a master holds for
  one cycle (``advance_pose``, the same motion the trainer rolls out).
* **Observations:** every master sees the joint state.  ``observation="table2"``: the Table 2 features of
  ``agents.planning.policy.encode_features`` (plus the phase when ``time_bins`` > 1) as ``MultiDiscrete``
  (the trained CE policy acts on exactly these); ``observation="geometric"``: a continuous ``Box`` of the
  master–slave ranges (m), the bearings from each master to each slave (rad, [−π, π]), the master
  headings (rad, wrapped to [−π, π)) and the mission progress k/N.
* **Node cost:** by default the scenario's ``cost.kind``, the cost the trainer minimises.
  ``cost="paper"`` is R_k = R¹_k + R²_k of eqs. (16)–(18) (``training.cost.node_costs``);
  ``cost="information"`` replaces R¹ with the slaves' predicted position variance Σ trace(J_k⁻¹)
  (``training.cost_information``).  The parts are in ``infos[agent]["costs"]``; ``COSTS`` maps each name
  to its node cost.
* **Reward:** the same for every master (a team reward).  ``reward="normalised"`` (default) is bounded,
  r_k = clip(1 − R¹_k / R¹_ref,k, −1, 1) − v_k ∈ [−2, 1]: R¹_ref,k is the node cost R¹ that masters
  holding their heading (the zero turn rate, the straight baseline) reach at node k, and v_k ∈ [0, 1]
  the fraction of master–slave ranges outside the window [r_min, r_fit] (eq. 17's penalty, clipped to
  one per range); ``reward="cost"`` is the raw −R_k (unbounded: eq. 17 grows exponentially outside the
  window).  ``infos[agent]["cost_reward"]`` is −R_k under either.
* **Termination:** every master terminates at node N; nothing truncates.
* **Seeding:** ``reset(seed=...)`` reseeds ``np_random`` (Gymnasium's ``Generator(PCG64(SeedSequence))``)
  and the action spaces; the dynamics are deterministic (the planned, noise-free positions).

Under ``reward="cost"`` an episode's return is minus the trajectory cost the trainer reports for the same
actions; the sum of ``cost_reward`` is that under either reward.
Build the envs from a scenario with ``parallel_env(scenario, ...)`` / ``gym_env(scenario, ...)``; the
evaluation layer's ``eval.env`` accepts a scenario name or TOML path.  Needs the ``rl`` extra
(``pip install 'cenav[rl]'``: pettingzoo and gymnasium).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import msgspec
import numpy as np

from agents.models.kinematics import advance_pose, wrap_angle_rad, zero_turn_action
from agents.planning.planners import PlanningProblem
from agents.planning.policy import StateSpec, encode_features, pair_geometry
from common.errors import BadInput
from training.config import CostConfig
from training.cost import depth_offsets_m, distance_cost, node_costs, slant_ranges_m
from training.job import ProblemScenario, training_problem

try:
    import gymnasium
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError("training.env needs the rl extra: pip install 'cenav[rl]' (pettingzoo, gymnasium)") from exc

OBSERVATIONS = ("table2", "geometric")
JOINT_ACTIONS = ("discrete", "multidiscrete")
REWARDS = ("normalised", "cost")


@dataclass(frozen=True)
class NodeState:
    """The planned geometry at one node, what a node cost is a function of.

    Attributes:
        step: Node index k (0..N).
        x_m, y_m: Master positions, shape (M,), metres.
        heading_rad: Master headings (unwrapped), shape (M,), radians.
        slave_x_m, slave_y_m: Planned slave positions, shape (S,), metres.
        ranges_m: Master–slave ranges, shape (M, S), metres.
        cos_abs: |cos| of the angle each slave subtends between each master pair, shape (P, S).
    """

    step: int
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    slave_x_m: np.ndarray
    slave_y_m: np.ndarray
    ranges_m: np.ndarray
    cos_abs: np.ndarray


class NodeCost(Protocol):
    """A node cost: named parts whose sum is the cost R_k of reaching node k (it may carry state along)."""

    def reset(self) -> None:
        """Back to node 0."""

    def __call__(self, node: NodeState) -> dict[str, float]:
        """The parts of R_k at ``node`` (nodes 1..N, in order after a reset)."""
        ...


class PaperCost:
    """R¹_k (angle, eq. 16) and R²_k (distance, eq. 17) of ``training.cost.node_costs``; +inf for a broken geometry."""

    def __init__(self, problem: PlanningProblem, spec: StateSpec, cost: CostConfig) -> None:
        self.pairs, self.cost, self.depth_m = spec.pairs, cost, depth_offsets_m(problem)

    def reset(self) -> None:
        """Stateless."""

    def __call__(self, node: NodeState) -> dict[str, float]:
        """``{"angle_cost": R¹_k, "distance_cost": R²_k}``."""
        depth = None if self.depth_m is None else self.depth_m[node.step]
        r1, r2 = node_costs(slant_ranges_m(node.ranges_m, depth), node.cos_abs, self.pairs, self.cost)
        return {"angle_cost": float(r1), "distance_cost": float(r2)}


class InformationCost:
    """R¹_k = Σ_slaves trace(J_k⁻¹) of ``training.cost_information`` (m²) and the distance penalty R²_k.

    Each slave's information J is carried from node to node by ``cost_information.information_node``, the
    recursion the trainer runs, so an episode's costs equal ``information_node_costs`` of its master track.
    """

    def __init__(self, problem: PlanningProblem, spec: StateSpec, cost: CostConfig) -> None:
        from training import cost_information

        self.model, self.cost = cost_information.information_model(problem), cost
        self.reset()

    def reset(self) -> None:
        """J_0 = P_0⁻¹ of every slave."""
        from training.cost_information import start_information

        self.information = start_information(self.model, 1)

    def __call__(self, node: NodeState) -> dict[str, float]:
        """``{"information_cost": Σ trace J_k⁻¹ (m²), "distance_cost": R²_k}``."""
        from training.cost_information import information_node

        self.information, r1 = information_node(
            self.information, node.x_m[None], node.y_m[None], node.slave_x_m, node.slave_y_m,
            self.model.process_m2[node.step - 1], self.model.weights_per_m2, delivery=self.model.delivery,
            depth_m=self.model.depth_at(node.step),
        )  # fmt: skip
        r2 = distance_cost(slant_ranges_m(node.ranges_m, self.model.depth_at(node.step)), self.cost)
        inf = math.inf
        return {
            "information_cost": float(np.nan_to_num(r1[0], nan=inf, posinf=inf)),
            "distance_cost": float(np.nan_to_num(r2, nan=inf, posinf=inf)),
        }


COSTS: dict[str, Callable[[PlanningProblem, StateSpec, CostConfig], NodeCost]] = {
    "paper": PaperCost,
    "information": InformationCost,
}
"""Node costs by ``cost.kind``: ``paper`` (eqs. 16–18) and ``information`` (predicted position variance)."""


ScenarioLike = ProblemScenario  # the parts of a scenario the environment reads (as a training does)


class MastersMDP:
    """The joint dynamics and cost, one node at a time (shared by both environments).

    Args:
        problem: The planning problem (starts, speeds, planned slave nodes, turn rates).
        spec: The Table 2 encoding.
        cost: Cost parameters.
        node_cost: The node cost function.
    """

    def __init__(self, problem: PlanningProblem, spec: StateSpec, cost: CostConfig, node_cost: NodeCost) -> None:
        self.problem, self.spec, self.cost, self.node_cost = problem, spec, cost, node_cost
        self.step_index = 0
        self.reset()

    @property
    def masters(self) -> int:
        """Number of masters M."""
        return len(self.problem.master_names)

    @property
    def n_actions(self) -> int:
        """Number of turn rates A."""
        return int(self.problem.actions_rps.shape[0])

    def reset(self) -> None:
        """Back to node 0: the launch positions and headings."""
        p = self.problem
        self.x_m = p.master_starts_m[:, 0].astype(float).copy()
        self.y_m = p.master_starts_m[:, 1].astype(float).copy()
        self.heading_rad = p.master_headings_rad.astype(float).copy()
        self.step_index = 0
        self.node_cost.reset()

    @property
    def done(self) -> bool:
        """Whether node N is reached."""
        return self.step_index >= self.problem.steps

    def node(self) -> NodeState:
        """The geometry at the current node."""
        k = self.step_index
        sx, sy = self.problem.slave_nodes_m[:, k, 0], self.problem.slave_nodes_m[:, k, 1]
        ranges, cos_abs = pair_geometry(self.x_m, self.y_m, sx, sy, self.spec)
        return NodeState(k, self.x_m.copy(), self.y_m.copy(), self.heading_rad.copy(), sx, sy, ranges, cos_abs)

    def advance(self, actions: np.ndarray) -> dict[str, float]:
        """Hold turn rates ``actions_rps[actions]`` (M,) for one cycle; return the cost parts of the new node."""
        if self.done:
            raise RuntimeError("the mission is over (node N reached); call reset()")
        p = self.problem
        turn_rps = p.actions_rps[np.asarray(actions, dtype=np.int64)]
        self.x_m, self.y_m, self.heading_rad = advance_pose(
            self.x_m, self.y_m, self.heading_rad, p.master_speeds_mps, turn_rps, p.dt_s
        )
        self.step_index += 1
        return self.node_cost(self.node())

    def features(self) -> np.ndarray:
        """The Table 2 feature vector (F,), int64, of the current node (phase of node k)."""
        k = self.step_index
        sx, sy = self.problem.slave_nodes_m[:, k, 0], self.problem.slave_nodes_m[:, k, 1]
        return encode_features(self.x_m, self.y_m, self.heading_rad, sx, sy, k, self.spec).astype(np.int64)

    def geometric(self) -> np.ndarray:
        """Ranges (M·S, m), bearings master→slave (M·S, rad), headings (M, rad), progress k/N: float64."""
        node = self.node()
        dx = node.slave_x_m[None, :] - node.x_m[:, None]
        dy = node.slave_y_m[None, :] - node.y_m[:, None]
        heading = wrap_angle_rad(node.heading_rad)
        progress = np.array([node.step / max(self.problem.steps, 1)])
        return np.concatenate([node.ranges_m.ravel(), np.arctan2(dy, dx).ravel(), heading, progress])


def primary_cost(parts: Mapping[str, float]) -> float:
    """R¹_k of a node cost's parts: every part but the distance penalty R²_k (``distance_cost``)."""
    return math.fsum(v for k, v in parts.items() if k != "distance_cost")


def window_violation(ranges_m: np.ndarray, cost: CostConfig) -> float:
    """The fraction of master–slave ranges outside [r_min, r_fit] (NaN counts as outside), in [0, 1]."""
    r = np.asarray(ranges_m, dtype=float)
    inside = (r >= cost.r_min_m) & (r <= cost.r_fit_m)
    return float(1.0 - inside.mean()) if r.size else 0.0


def normalised_reward(primary: float, reference: float, violation: float) -> float:
    """r_k = clip(1 − R¹_k / R¹_ref,k, −1, 1) − v_k, in [−2, 1] (see the module docstring).

    A reference of 0 (nothing to improve on) gives 0 where R¹_k is 0 too and −1 otherwise; a non-finite
    R¹_k (a broken geometry) gives −1.
    """
    if not math.isfinite(primary):
        gain = -1.0
    elif reference > 0.0 and math.isfinite(reference):
        gain = min(1.0, max(-1.0, 1.0 - primary / reference))
    else:
        gain = 0.0 if primary <= 0.0 else -1.0
    return gain - min(1.0, max(0.0, violation))


def reference_costs(problem: PlanningProblem, spec: StateSpec, cost: CostConfig) -> np.ndarray:
    """R¹_ref,k, k = 1..N: the node cost R¹ of every master holding its heading (zero turn rate), (N,)."""
    node_cost, config = make_node_cost(cost.kind, problem, spec, cost)
    mdp = MastersMDP(problem, spec, config, node_cost)
    hold = np.full(mdp.masters, zero_turn_action(problem.actions_rps), dtype=np.int64)
    return np.array([primary_cost(mdp.advance(hold)) for _ in range(problem.steps)])


def table2_space(spec: StateSpec) -> spaces.MultiDiscrete:
    """The Table 2 observation space: one ``Discrete`` radix per feature."""
    return spaces.MultiDiscrete(np.asarray(spec.radices, dtype=np.int64))


def max_range_m(problem: PlanningProblem) -> float:
    """An upper bound of any master–slave range over the mission, metres.

    A master is at most v·k·Δt from its start at node k, so r ≤ max_k ‖slave_k − start‖ + v·N·Δt.
    """
    delta = problem.slave_nodes_m[None, :, :, :] - problem.master_starts_m[:, None, None, :]
    reach_m = problem.master_speeds_mps * problem.steps * problem.dt_s
    return float(np.max(np.hypot(delta[..., 0], delta[..., 1]).max(axis=(1, 2)) + reach_m))


def geometric_space(problem: PlanningProblem) -> spaces.Box:
    """The geometric observation space (see ``MastersMDP.geometric``)."""
    masters, pairs = len(problem.master_names), len(problem.master_names) * len(problem.slave_names)
    low = np.concatenate([np.zeros(pairs), np.full(pairs, -math.pi), np.full(masters, -math.pi), [0.0]])
    high = np.concatenate(
        [np.full(pairs, max_range_m(problem)), np.full(pairs, math.pi), np.full(masters, math.pi), [1.0]]
    )
    return spaces.Box(low=low, high=high, dtype=np.float64)


def make_node_cost(name: str | None, problem: PlanningProblem, spec: StateSpec, cost: CostConfig) -> tuple[NodeCost, CostConfig]:
    """The node cost ``name`` (``None``: the scenario's ``cost.kind``) and the cost config it runs with.

    Raises:
        BadInput: an unknown name.
    """
    kind = cost.kind if name is None else name
    if kind not in COSTS:
        raise BadInput(f"cost: {kind!r} is not a node cost (known: {', '.join(sorted(COSTS))})")
    config = cost if kind == cost.kind else msgspec.structs.replace(cost, kind=kind)
    return COSTS[kind](problem, spec, config), config


def _check_choice(option: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise BadInput(f"{option}: {value!r} is not one of {', '.join(choices)}")


class MastersParallelEnv(ParallelEnv[str, np.ndarray, int]):
    """The masters' MDP as a PettingZoo parallel environment (see the module docstring).

    Args:
        problem: The planning problem.
        spec: The Table 2 encoding.
        cost_config: Cost parameters.
        observation: ``"table2"`` (``MultiDiscrete`` features) or ``"geometric"`` (``Box``).
        cost: Name of the node cost in ``COSTS``; ``None`` (default) is ``cost_config.kind``, the cost the
            trainer minimises.
        reward: ``"normalised"`` (default, bounded) or ``"cost"`` (the raw −R_k); see the module docstring.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "cenav_masters_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        problem: PlanningProblem,
        spec: StateSpec,
        cost_config: CostConfig,
        observation: str = "table2",
        cost: str | None = None,
        reward: str = "normalised",
    ) -> None:
        _check_choice("observation", observation, OBSERVATIONS)
        _check_choice("reward", reward, REWARDS)
        node_cost, config = make_node_cost(cost, problem, spec, cost_config)
        self.mdp = MastersMDP(problem, spec, config, node_cost)
        self.observation_kind, self.cost_name, self.reward_kind = observation, config.kind, reward
        self.reference_m = reference_costs(problem, spec, config) if reward == "normalised" else None
        self.possible_agents = list(problem.master_names)
        self.agents: list[str] = []
        self.render_mode = None
        self._observation_space = (
            table2_space(spec) if observation == "table2" else geometric_space(problem)
        )
        self._action_space = spaces.Discrete(self.mdp.n_actions)
        self.np_random, _ = gymnasium.utils.seeding.np_random(None)

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        """The joint observation space (every master sees the joint state; one object, as PettingZoo asks)."""
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Space[Any]:
        """``Discrete(A)``: an index into ``mdp.actions_rps``."""
        return self._action_space

    def observe(self) -> np.ndarray:
        """The joint observation at the current node (a fresh array)."""
        return self.mdp.features() if self.observation_kind == "table2" else self.mdp.geometric()

    def state(self) -> np.ndarray:
        """The global state: the geometric observation."""
        return self.mdp.geometric()

    def reset(
        self, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Back to node 0; ``seed`` reseeds ``np_random`` and the action spaces."""
        if seed is not None:
            self.np_random, _ = gymnasium.utils.seeding.np_random(seed)
            for i, agent in enumerate(self.possible_agents):
                self.action_space(agent).seed(int(self.np_random.integers(2**31)) + i)
        self.mdp.reset()
        self.agents = list(self.possible_agents)
        obs = self.observe()
        return {a: obs.copy() for a in self.agents}, {a: {"node": 0} for a in self.agents}

    def step(self, actions: Mapping[str, int]) -> tuple[
        dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]
    ]:
        """Every master holds its turn rate for one cycle; the team reward of the new node (``reward``)."""
        if not self.agents:
            raise RuntimeError("the mission is over (node N reached); call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: no action for {', '.join(missing)}")
        joint = np.array([int(actions[a]) for a in self.possible_agents], dtype=np.int64)
        if joint.min() < 0 or joint.max() >= self.mdp.n_actions:
            raise ValueError(f"actions: indices must be in [0, {self.mdp.n_actions})")
        parts = self.mdp.advance(joint)
        cost_reward = -math.fsum(parts.values())
        reward = cost_reward if self.reference_m is None else self._normalised(parts)
        done = self.mdp.done
        obs = self.observe()
        agents = self.agents
        info = {"node": self.mdp.step_index, "costs": parts}
        if done:
            self.agents = []
        return (
            {a: obs.copy() for a in agents},
            dict.fromkeys(agents, reward),
            dict.fromkeys(agents, done),
            dict.fromkeys(agents, False),
            {a: {"node": info["node"], "costs": dict(parts), "cost_reward": cost_reward} for a in agents},
        )

    def _normalised(self, parts: Mapping[str, float]) -> float:
        assert self.reference_m is not None
        k = self.mdp.step_index
        violation = window_violation(self.mdp.node().ranges_m, self.mdp.cost)
        return normalised_reward(primary_cost(parts), float(self.reference_m[k - 1]), violation)


class MastersGymEnv(gymnasium.Env[np.ndarray, Any]):
    """The masters' MDP as one Gymnasium agent choosing the joint action.

    Args:
        parallel: The parallel environment to drive.
        joint_action: ``"discrete"``: ``Discrete(A^M)``, master i's action is ``(a // A^i) % A``;
            ``"multidiscrete"``: ``MultiDiscrete([A] * M)`` in master order.
    """

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium declares it an instance attribute

    def __init__(self, parallel: MastersParallelEnv, joint_action: str = "discrete") -> None:
        _check_choice("joint_action", joint_action, JOINT_ACTIONS)
        self.parallel, self.joint_action = parallel, joint_action
        m, a = parallel.mdp.masters, parallel.mdp.n_actions
        self.observation_space = parallel.observation_space(parallel.possible_agents[0])
        self.action_space = (
            spaces.Discrete(a**m) if joint_action == "discrete" else spaces.MultiDiscrete(np.full(m, a, dtype=np.int64))
        )

    def joint(self, action: Any) -> np.ndarray:
        """The per-master action indices (M,) of a joint action."""
        m, a = self.parallel.mdp.masters, self.parallel.mdp.n_actions
        if self.joint_action == "multidiscrete":
            return np.asarray(action, dtype=np.int64).reshape(m)
        return (int(action) // a ** np.arange(m, dtype=np.int64)) % a

    def encode(self, per_master: np.ndarray) -> Any:
        """The joint action of per-master indices (M,) (the inverse of ``joint``)."""
        if self.joint_action == "multidiscrete":
            return np.asarray(per_master, dtype=np.int64)
        a = self.parallel.mdp.n_actions
        return int(np.dot(np.asarray(per_master, dtype=np.int64), a ** np.arange(len(per_master), dtype=np.int64)))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Back to node 0; ``seed`` reseeds ``np_random`` (Gymnasium's convention) and the parallel env."""
        super().reset(seed=seed)
        obs, infos = self.parallel.reset(seed=seed, options=options)
        return obs[self.parallel.possible_agents[0]], infos[self.parallel.possible_agents[0]]

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply the joint action; the team reward of the parallel environment."""
        names = self.parallel.possible_agents
        per_master = self.joint(action)
        obs, rew, term, trunc, infos = self.parallel.step({n: int(per_master[i]) for i, n in enumerate(names)})
        first = names[0]
        return obs[first], float(rew[first]), bool(term[first]), bool(trunc[first]), infos[first]


def problem_of(scenario: ScenarioLike) -> tuple[PlanningProblem, StateSpec]:
    """The planning problem (with the slaves' sensing model) and Table 2 encoding of a scenario, as the
    trainer builds them (``training.job.training_problem``)."""
    return training_problem(scenario)


def parallel_env(
    scenario: ScenarioLike, observation: str = "table2", cost: str | None = None, reward: str = "normalised"
) -> MastersParallelEnv:
    """The PettingZoo parallel environment of a loaded scenario's masters' MDP.

    Args:
        scenario: A loaded scenario (``eval.env.parallel_env`` takes a name or TOML path).
        observation: ``"table2"`` or ``"geometric"``.
        cost: The node cost: ``"paper"``, ``"information"`` or ``None`` for the scenario's ``cost.kind``.
        reward: ``"normalised"`` (bounded, default) or ``"cost"`` (the raw −R_k).
    """
    problem, spec = problem_of(scenario)
    return MastersParallelEnv(problem, spec, scenario.cost, observation, cost, reward)


def gym_env(
    scenario: ScenarioLike,
    observation: str = "table2",
    cost: str | None = None,
    joint_action: str = "discrete",
    reward: str = "normalised",
) -> MastersGymEnv:
    """The single-agent Gymnasium environment (joint action) of a loaded scenario's masters' MDP."""
    return MastersGymEnv(parallel_env(scenario, observation, cost, reward), joint_action)
