"""One Cross-Entropy iteration in plain numpy, read top to bottom: the statement both engines are tested against.

This is the paper's training loop (Sec. III, steps (c)–(e)) for one run, written for reading, not speed:
numpy only (no torch, no numba), the agents' own equations (``agents.models.kinematics.advance_pose``, the
Table 2 state of ``agents.planning.policy`` / ``agents.planning.state``) and the cost of ``training.cost``.
Every line that carries an equation names it: (16)–(18) the cost, (19)–(22) the elite, (23)–(25) the
counting update, (26) the weights, (27) the stop rule.

It is the oracle: ``tests/test_reference.py`` trains the paper scenario with the same seed here, with the
kernel engine and with the torch engine, and finds the same elite, η, and table probabilities.  To be
comparable draw for draw it takes the uniforms as an argument — the (N, L, M) array the trainer's
per-run generator draws each iteration (``training.ce.CETrainer.draw_uniforms``) — and it computes every
sum in the trainer's order (``training.cost.ordered_sum``) and every update with the trainer's operations
(μ₂·(N_sa/N_s), an inverse-CDF whose last entry is 2).

A new state feature, cost or update goes here first, then into the engines (``training.mdp`` /
``training.rollout`` for torch, ``training.kernel`` for the compiled loops), with the tests that hold them
equal (``docs/training.md``, "Adding a feature").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agents.models.kinematics import advance_pose
from agents.planning.planners import PlanningProblem
from agents.planning.policy import StateSpec, check_words, encode_features, pair_geometry, state_keys
from training.config import CostConfig, TrainingConfig, calm_step
from training.cost import depth_offsets_m, node_costs, ordered_sum, slant_ranges_m
from training.cost_information import information_model, information_node, start_information
from training.table import collision_error


@dataclass
class ReferencePolicy:
    """P_sa of eq. (15) over the visited states only: state key → action probabilities (M, A) per master.

    A state that is not in ``table`` has the initial distribution, uniform over the A actions.  For
    hashed keys (a state space of 2^63 states or more) ``words`` holds each visited key's words: a key
    held with other words is another state, which has not been visited.
    """

    masters: int
    n_actions: int
    table: dict[int, np.ndarray] = field(default_factory=dict)
    words: dict[int, tuple[int, ...]] = field(default_factory=dict)

    def probabilities(self, key: int, words: tuple[int, ...] = ()) -> np.ndarray:
        """p(· | s) per master, (M, A), of the state of ``key`` and ``words`` (``check_words``)."""
        if key in self.table and self.words.get(key, ()) == words:
            return self.table[key]
        return np.full((self.masters, self.n_actions), 1.0 / self.n_actions)

    def sorted(self) -> tuple[np.ndarray, np.ndarray]:
        """``(keys (R,), probabilities (R, M, A))`` in ascending key order (as ``TabularPolicy.export``)."""
        keys = np.array(sorted(self.table), dtype=np.int64)
        probs = np.stack([self.table[int(k)] for k in keys]) if len(keys) else np.zeros((0, self.masters, self.n_actions))
        return keys, probs


@dataclass(frozen=True)
class Iteration:
    """What one CE iteration m computed.

    Attributes:
        states: State keys of every trajectory at nodes 0..N-1, (N, L), int64.
        words: Their stored words, (N, L, W) (none for exact keys, ``StateSpec.stored_words``).
        actions: Actions at nodes 0..N-1, (N, L, M).
        angle_cost, distance_cost: R¹ and R² at nodes 1..N, (N, L).
        costs: C_l of eq. (19), (L,).
        elite: The Co cheapest trajectories, in the order of eq. (20) (stable: ties keep sample order), (E,).
        eta: η_m of eq. (21).
        mu1: μ_{m,1} of eq. (25).
        history: The trainer's history row (``training.ce.HISTORY_COLUMNS`` but ``seconds``).
    """

    states: np.ndarray
    words: np.ndarray
    actions: np.ndarray
    angle_cost: np.ndarray
    distance_cost: np.ndarray
    costs: np.ndarray
    elite: np.ndarray
    eta: float
    mu1: float
    history: dict[str, float]


@dataclass
class StopRule:
    """Eq. (27) over the iterations: |η_m − η_{m−1}| ≤ φ_end for ``stop_patience`` iterations in a row."""

    iterations: int = 0
    calm: int = 0
    last_eta: float = float("nan")
    stopped: bool = False
    converged: bool = False

    def observe(self, eta: float, cfg: TrainingConfig) -> None:
        """Count iteration m with its η_m; stop on (27) held ``stop_patience`` times, or at ``max_iterations``."""
        calm = self.iterations > 0 and calm_step(eta, self.last_eta, cfg)  # (27), with a relative band
        self.calm = self.calm + 1 if calm else 0
        self.last_eta, self.iterations = eta, self.iterations + 1
        if self.calm >= cfg.stop_patience:
            self.stopped, self.converged = True, True
        elif self.iterations >= cfg.max_iterations:
            self.stopped = True


def check_supported(cost: CostConfig, cfg: TrainingConfig) -> None:
    """Raise ``ValueError`` for what the reference does not state (yet): the counting update of a tabular policy.

    Both costs are stated: the paper's (``cost.kind = "paper"``) and the information cost.
    """
    if cfg.update != "counting" or cfg.policy != "tabular":
        raise ValueError("the reference CE states the counting update of a tabular policy (eq. 25) only")


def ce_iteration(
    problem: PlanningProblem,
    spec: StateSpec,
    cost: CostConfig,
    cfg: TrainingConfig,
    policy: ReferencePolicy,
    uniforms: np.ndarray,
    m: int,
) -> Iteration:
    """CE iteration ``m`` (0-based) of one run: roll out, cost, select the elite, update ``policy`` in place.

    Args:
        problem: The planning problem (planned slave nodes, master starts, actions).
        spec: The Table 2 state encoding.
        cost: Eqs. (16)–(18).
        cfg: The trainer's parameters (L = ``samples``, Co = ``elite``, μ schedule, elite window).
        policy: P_sa, updated in place by eq. (25).
        uniforms: U[0, 1) draws (N, L, M): the action of master i at node k of trajectory l is drawn
            with ``uniforms[k, l, i]``.
        m: The iteration index (μ₁ decays with it).
    """
    check_supported(cost, cfg)
    n, samples, masters = problem.steps, cfg.samples, len(problem.master_names)
    slave_x, slave_y = problem.slave_nodes_m[:, :, 0], problem.slave_nodes_m[:, :, 1]  # (S, N+1)

    # (c) L trajectories from the start S_1: at each node the state, an action drawn from P_sa, the move
    x = np.tile(problem.master_starts_m[:, 0], (samples, 1))  # (L, M)
    y = np.tile(problem.master_starts_m[:, 1], (samples, 1))
    h = np.tile(problem.master_headings_rad.astype(float), (samples, 1))
    states = np.zeros((n, samples), dtype=np.int64)
    words = np.zeros((n, samples, spec.stored_words), dtype=np.int64)
    actions = np.zeros((n, samples, masters), dtype=np.int64)
    angle, distance = np.zeros((n, samples)), np.zeros((n, samples))
    model = information_model(problem) if cost.kind == "information" else None  # not in the paper
    depth = depth_offsets_m(problem)  # slave − master depth (N+1, M, S), None in the flat world (not in the paper)
    information = None if model is None else start_information(model, samples)  # J_0 = P_0⁻¹ of every slave
    for k in range(n):
        features = encode_features(x, y, h, slave_x[:, k], slave_y[:, k], k, spec)  # Table 2 state at node k
        states[k] = state_keys(features, spec)  # the joint state s (mixed radix, or the hash of its words)
        words[k] = check_words(features, spec)  # what tells two states of one hashed key apart
        probs = np.stack([policy.probabilities(int(s), tuple(w)) for s, w in zip(states[k], words[k], strict=True)])
        cdf = np.cumsum(probs, axis=-1)
        cdf[..., -1] = 2.0  # every u < 1 lands in the last action at the latest
        actions[k] = (cdf <= uniforms[k][..., None]).sum(axis=-1)  # inverse CDF: a ~ p(· | s)
        rates = problem.actions_rps[actions[k]]  # ω of eq. (28), held for Δt
        x, y, h = advance_pose(x, y, h, problem.master_speeds_mps, rates, problem.dt_s)  # the move to node k+1
        ranges, cos_abs = pair_geometry(x, y, slave_x[:, k + 1], slave_y[:, k + 1], spec)
        ranges = slant_ranges_m(ranges, None if depth is None else depth[k + 1])  # √(r² + dz²) between depths
        angle[k], distance[k] = node_costs(ranges, cos_abs, spec.pairs, cost)  # R¹_{k+1} (16), R²_{k+1} (17)
        if model is not None and information is not None:  # cost.kind = "information": R¹_{k+1} = Σ_slaves tr J⁻¹
            # J_{k+1} = (Q_k + J_k⁻¹)⁻¹ + Σ_i p_i h_i h_iᵀ / σ_r², h_i from master i to the slave at node k+1
            information, trace = information_node(
                information, x, y, slave_x[:, k + 1], slave_y[:, k + 1], model.process_m2[k], model.weights_per_m2,
                delivery=model.delivery, depth_m=model.depth_at(k + 1),
            )
            angle[k] = np.nan_to_num(trace, nan=np.inf, posinf=np.inf)

    # (d) the trajectories' costs and the elite
    node_cost = angle + distance  # R_k = R¹_k + R²_k (18)
    costs = ordered_sum(angle, np, 0) + ordered_sum(distance, np, 0)  # C_l = Σ_{k=1..N} R_k (19), as Σ R¹ + Σ R²
    clean = np.nan_to_num(costs, nan=np.inf)  # a NaN cost counts +∞ (and +∞ the largest double, as torch)
    order = np.argsort(clean, kind="stable")  # C sorted from small to large (20), ties in sample order
    if cost.hard_window:  # not in the paper: Σ R² first, Σ R¹ second (cost.window = "hard")
        order = lexicographic_order(ordered_sum(distance, np, 0), ordered_sum(angle, np, 0))
    elite = order[: cfg.elite]  # the Co cheapest trajectories C_B (22)
    eta = float(clean[elite[-1]])  # η_m = C_Co (21)

    # (23)-(24): the (state, action) samples the update counts — every node of the elite trajectories
    # (elite_window = 0, the paper), or per node k the Co trajectories cheapest over nodes k+1..k+W
    if cfg.elite_window == 0:
        picked = [(k, l_) for l_ in elite for k in range(n)]
    else:
        window_cost = (angle, distance) if cost.hard_window else node_cost
        picked = [(k, l_) for k in range(n) for l_ in _window_elite(window_cost, k, cfg.elite_window, cfg.elite)]
    count_s: dict[int, float] = {}
    count_sa: dict[int, np.ndarray] = {}
    seen = dict(policy.words)
    for k, l_ in picked:
        s, w = int(states[k, l_]), tuple(int(v) for v in words[k, l_])
        if s < 0:  # NO_KEY (a NaN heading) is no state: never a row
            continue
        if seen.setdefault(s, w) != w:  # two distinct states of one hashed key: reported, never merged
            raise collision_error(s, 0)
        count_s[s] = count_s.get(s, 0.0) + 1.0  # N_s (23)
        n_sa = count_sa.setdefault(s, np.zeros((masters, problem.actions_rps.size)))
        n_sa[np.arange(masters), actions[k, l_]] += 1.0  # N_sa per master (24)

    # (e) the counting update of every state the elite visited; the other rows are untouched
    mu1 = max(cfg.smoothing_floor, cfg.smoothing_start * cfg.smoothing_decay**m)  # μ_{m,1}, decreasing in m
    mu2 = 1.0 - mu1  # μ_{m,1} + μ_{m,2} = 1 (26)
    for s, n_s in count_s.items():
        p = policy.probabilities(s, seen[s])
        policy.table[s] = p * mu1 + (count_sa[s] / n_s) * mu2  # p_sa ← μ₁ p_sa + μ₂ N_sa / N_s (25)
        if seen[s]:
            policy.words[s] = seen[s]

    history = {
        "iteration": float(m),
        "eta": eta,
        "elite_angle_cost": float(ordered_sum(ordered_sum(angle, np, 0)[elite], np, 0)) / cfg.elite,
        "elite_distance_cost": float(ordered_sum(ordered_sum(distance, np, 0)[elite], np, 0)) / cfg.elite,
        "best_cost": float(clean.min()),
    }
    return Iteration(states, words, actions, angle, distance, costs, elite, eta, mu1, history)


def lexicographic_order(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Indices sorting by ``first``, ties by ``second``, ties in index order (NaN after +inf, as torch)."""
    a, b = np.nan_to_num(first, nan=np.inf), np.nan_to_num(second, nan=np.inf)
    by_second = np.argsort(b, kind="stable")
    return by_second[np.argsort(a[by_second], kind="stable")]


def _window_elite(
    node_cost: np.ndarray | tuple[np.ndarray, np.ndarray], k: int, window: int, elite: int
) -> np.ndarray:
    """The ``elite`` trajectories cheapest over nodes k+1..k+W (``training.elite_window``, not in the paper).

    A pair (R¹, R²) of node costs ranks by the window's Σ R² first, Σ R¹ second (``cost.window = "hard"``).
    """
    if isinstance(node_cost, tuple):
        w1, w2 = (_window_sum(c, k, window) for c in node_cost)
        return lexicographic_order(w2, w1)[:elite]
    return np.argsort(np.nan_to_num(_window_sum(node_cost, k, window), nan=np.inf), kind="stable")[:elite]


def _window_sum(node_cost: np.ndarray, k: int, window: int) -> np.ndarray:
    """Σ_{i=k}^{k+W-1} of ``node_cost`` (N, L), term by term in node order (nodes past N add 0)."""
    n = node_cost.shape[0]
    windowed = node_cost[k].copy()
    for w in range(1, window):  # Σ_{i=k}^{k+W-1} R_{i+1}, term by term in node order (nodes past N add 0)
        windowed = windowed + (node_cost[k + w] if k + w < n else 0.0)
    return windowed


def train(
    problem: PlanningProblem,
    spec: StateSpec,
    cost: CostConfig,
    cfg: TrainingConfig,
    uniforms: list[np.ndarray],
) -> tuple[ReferencePolicy, list[Iteration], StopRule]:
    """Steps (a)–(e) of the paper for one run: iterate ``ce_iteration`` until (27) or the uniforms run out.

    Args:
        problem, spec, cost, cfg: As in ``ce_iteration``.
        uniforms: One (N, L, M) array per iteration, in the order they were drawn.
    """
    policy = ReferencePolicy(len(problem.master_names), int(problem.actions_rps.size))  # (a) P_sa uniform
    rule, done = StopRule(), []
    for m, u in enumerate(uniforms):
        if rule.stopped:
            break
        done.append(ce_iteration(problem, spec, cost, cfg, policy, u, m))
        rule.observe(done[-1].eta, cfg)
    return policy, done, rule
