"""What ``fim``'s decisions over one mission share: the slaves' nodes and odometry covariances, the masters'
own action sequences level by level, and the range information of every candidate position."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agents.estimation import information as info
from agents.models.kinematics import advance_pose
from agents.models.odometry import OdometryModel
from agents.planning.planners import PlanningProblem, SensingModel, window_excess_m
from channel.acoustic.delivery import DeliveryFn, delivery_probability
from channel.acoustic.link_noise import LinkBudget, drawn_budget, range_std_array_m
from common.errors import BadInput


@dataclass(frozen=True)
class Levels:
    """Each master's own action sequences of depth 1..H from the current poses, cycle by cycle.

    Level l spans ``cycles[l]`` cycles (the held action's cycles; the last level also the tail's cycles in
    which every master holds its course).  ``terms[l][c]``: the range information at cycle c of level l of
    every (master, slave, own sequence of depth l+1), components of shape (M, S, A^(l+1)), m⁻²;
    ``penalty[l]``: the metres outside the range window summed over the slaves and the level's cycles,
    shape (M, A^(l+1)).  Sequence indices are prefix-major (index = prefix·A + last action).
    ``ceiling[c]`` (components (M, S, A^(H−1)), only for H > 1) bounds, in the Loewner order, the range
    information at cycle c of the last level of the A sequences that extend each own prefix of depth H−1;
    ``least_penalty`` (M, A^(H−1)) is their least penalty.  ``end_poses``: x, y (m) and heading (rad) of
    every own sequence of depth H at the end of the last level, each (M, A^H).
    """

    terms: list[list[info.Sym2]]
    penalty: list[np.ndarray]
    ceiling: list[info.Sym2]
    least_penalty: list[np.ndarray]
    end_poses: tuple[np.ndarray, np.ndarray, np.ndarray]

def children(
    mission: Mission, cycle: int, parents: info.Sym2, terms: list[info.Sym2], seqs: np.ndarray, actions: int
) -> list[info.Sym2]:
    """J of every child (S, Aᴹ·n) at each cycle of a level: the parents' J at node ``cycle`` (S, n)
    predicted through each cycle, plus each master's own range terms of that cycle.

    Child d·n + p is parent p followed by joint action d (the parent index runs fastest, so every
    broadcast runs along the long node axis).

    Args:
        mission: The mission data (the slaves' process covariances).
        cycle: The node the parents' J belongs to.
        parents: J of the parents, components (S, n).
        terms: Every master's range information at each cycle of the level, components (M, S, A^(l+1)).
        seqs: The parents' own sequence index per master, (n, M).
        actions: A.
    """
    n, m = seqs.shape
    out: list[info.Sym2] = []
    j = mission.predicted(cycle, parents)
    for c, cycle_terms in enumerate(terms):
        if c:
            j = mission.predicted(cycle + c, j)
        grid = (-1,) + ((1,) if c == 0 else (actions,)) * m + (n,)  # parents, then children
        parts = []
        for comp_pred, comp_terms in zip(j, cycle_terms, strict=True):
            total = comp_pred.reshape(grid)
            for i in range(m):
                total = total + own(comp_terms[i], seqs[:, i], m, i, actions)
            parts.append(total.reshape(-1, actions**m * n))
        j = info.Sym2(*parts)
        out.append(j)
    return out

def own(values: np.ndarray, prefix: np.ndarray, masters: int, master: int, actions: int) -> np.ndarray:
    """Master ``master``'s per-sequence values (S, A^(l+1)) for the children of the nodes whose own prefix
    is ``prefix`` (n,), shaped (S, 1, .., A, .., 1, n) with A on that master's axis (broadcastable)."""
    rows = values.shape[0]
    per_child = values.reshape(rows, -1, actions).transpose(0, 2, 1)[:, :, prefix]  # (S, A, n)
    shape = [rows] + [1] * masters + [len(prefix)]
    shape[1 + master] = actions
    return per_child.reshape(shape)

def actions_of(levels: Levels) -> int:
    """A: the number of actions (depth 1 holds A own sequences per master)."""
    return int(levels.penalty[0].shape[1])


def depth_offsets_array_m(offsets_m: tuple[tuple[tuple[float, ...], ...], ...]) -> np.ndarray | None:
    """The sensing model's slave − master depths as an (M, S, N+1) array; None for the flat world."""
    return np.asarray(offsets_m, dtype=float) if offsets_m else None


@dataclass(frozen=True)
class Mission:
    """What one mission's decisions share: slave nodes, odometry covariances, noise, window, delivery."""

    steps: int
    masters: int
    actions: int
    dt_s: float
    speeds_mps: np.ndarray
    turn_rates_rps: np.ndarray
    slave_nodes_m: np.ndarray  # (S, N+1, 2)
    process: info.Sym2  # Q_k per slave, components (N, S)
    drift: info.Sym2  # Σ_{j<n} Q_j per slave, components (N+1, S)
    initial: info.Sym2  # J_0 per slave, components (S,)
    range_std_m: float
    window_m: tuple[float, float]
    delivery: DeliveryFn | None
    incumbent: np.ndarray | None = None  # the open-loop plan (N, M) the closed loop guards (``prepare``)
    committed: dict[int, int] = field(default_factory=dict)  # node -> joint action of the last decision
    reference: tuple[int, info.Sym2, float] | None = None  # the curvature factor's: (node k, J_k⁻¹ (S,), κ²)
    depth_offsets_m: np.ndarray | None = None  # slave − master depth (M, S, N+1); None: the flat world
    link_budget: LinkBudget | None = None  # each range's σ from the link (``channel.range_noise = "snr"``)
    master_position_var_m2: np.ndarray | None = None  # (M, 1, 1): the masters' broadcast-position variance

    @classmethod
    def of(cls, problem: PlanningProblem) -> Mission:
        """Precompute a problem's mission data; raise ``BadInput`` without a sensing model."""
        sensing = problem.sensing
        if sensing is None:
            raise BadInput(
                "planner fim: the planning problem carries no sensing model (noise, channel, window)"
            )
        process = process_covariances(problem.slave_nodes_m, sensing)
        return cls(
            steps=problem.steps,
            masters=len(problem.master_names),
            actions=len(problem.actions_rps),
            dt_s=problem.dt_s,
            speeds_mps=np.asarray(problem.master_speeds_mps, dtype=float),
            turn_rates_rps=np.asarray(problem.actions_rps, dtype=float),
            slave_nodes_m=np.asarray(problem.slave_nodes_m, dtype=float),
            process=process,
            drift=info.Sym2(*(np.concatenate([np.zeros_like(c[:1]), np.cumsum(c, axis=0)]) for c in process)),
            initial=info.sym2(
                np.broadcast_to(np.eye(2) / sensing.initial_std_m**2, (len(problem.slave_names), 2, 2))
            ),
            range_std_m=sensing.range_std_m,
            window_m=sensing.range_window_m,
            delivery=delivery_probability(sensing.channel, len(problem.master_names)),
            depth_offsets_m=depth_offsets_array_m(sensing.depth_offsets_m),
            link_budget=drawn_budget(sensing.channel),
            master_position_var_m2=(
                np.asarray(sensing.master_position_var_m2, dtype=float)[:, None, None]
                if sensing.master_position_var_m2
                else None
            ),
        )

    def incumbent_joint(self, node: int) -> int:
        """The incumbent's joint action (ravelled) at ``node``: the one committed for it at the last
        decision, else the open-loop plan's."""
        assert self.incumbent is not None
        if node in self.committed:
            return self.committed[node]
        return int(np.ravel_multi_index(tuple(self.incumbent[node]), (self.actions,) * self.masters))

    def predicted(self, step: int, information: info.Sym2) -> info.Sym2:
        """(Q_k + J⁻¹)⁻¹ over cycle ``step`` → ``step`` + 1 of every node's J (S, n)."""
        q = info.Sym2(*(c[step][:, None] for c in self.process))
        return info.predict(information, q)

    def sensed(
        self, node: int, x_m: np.ndarray, y_m: np.ndarray
    ) -> tuple[info.Sym2, np.ndarray, np.ndarray, np.ndarray, np.ndarray | float]:
        """What the masters' pings at positions (``x_m``, ``y_m``) (M, n) tell every slave at node ``node``.

        Returns:
            The range information p·h hᵀ/σ_r² of every (master, slave, position), components (M, S, n),
            m⁻²; the master-minus-slave offsets dx, dy and ranges, each (M, S, n), metres; the delivery
            probability p (M, S, n), or 1.0 without a loss model.  Between vehicles at different depths
            the ranges are slant ranges and the information is the slant one (the horizontal share
            (horizontal distance / slant range)² of the flat one; ``information.range_information``).
        """
        slaves = self.slave_nodes_m[:, node][None, :, None, :]  # (1, S, 1, 2)
        master_m = np.stack([x_m, y_m], axis=-1)[:, None, :, :]  # (M, 1, n, 2)
        dx = master_m[..., 0] - slaves[..., 0]
        dy = master_m[..., 1] - slaves[..., 1]
        dz = None if self.depth_offsets_m is None else self.depth_offsets_m[:, :, node, None]  # (M, S, 1)
        flat2 = dx * dx + dy * dy
        ranges = np.sqrt(flat2) if dz is None else np.sqrt(flat2 + dz * dz)  # (M, S, n)
        p = 1.0 if self.delivery is None else self.delivery(ranges)
        if self.link_budget is not None or self.master_position_var_m2 is not None:
            p = p * self.noise_share(flat2, ranges)
        if self.reference is not None:
            p = p * info.curvature_factor(dx, dy, self.covariance_at(node), self.range_std_m)
        if dz is None:
            return info.range_information(slaves, master_m, self.range_std_m, p), dx, dy, ranges, p
        terms = info.range_information(slaves, master_m, self.range_std_m, p, dz)
        return terms, dx, dy, ranges, p

    def noise_share(self, flat2_m2: np.ndarray, ranges_m: np.ndarray) -> np.ndarray:
        """σ_r² / σ², the share of a fixed-σ range's information each range keeps (M, S, n): σ² is the
        link's σ_r(r)² at that range (``link_noise.range_std_m``, else the fixed σ_r²) plus the master's
        broadcast-position variance along the line of sight, σ_m² · (horizontal / slant)² (the bound's)."""
        fixed_m2 = info.range_variance_m2(self.range_std_m)
        var_m2 = fixed_m2 if self.link_budget is None else range_std_array_m(self.link_budget, ranges_m) ** 2
        if self.master_position_var_m2 is not None:
            slant2 = np.maximum(ranges_m * ranges_m, 1e-12)
            var_m2 = var_m2 + self.master_position_var_m2 * flat2_m2 / slant2
        return np.asarray(fixed_m2 / var_m2, dtype=float)

    def covariance_at(self, node: int) -> info.Sym2:
        """The reference covariance predicted to ``node`` by the odometry alone, κ² (P_k + Σ_{j=k}^{node−1} Q_j),
        components (1, S, 1) (to broadcast against the (M, S, n) offsets of ``sensed``), m²."""
        assert self.reference is not None
        start, covariance, scale = self.reference
        return info.Sym2(
            *(scale * (p + d[node] - d[start])[None, :, None] for p, d in zip(covariance, self.drift, strict=True))
        )

    def levels(
        self,
        step: int,
        cycles: list[int],
        hold_cycles: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
    ) -> Levels:
        """Each master's own sequences of depth 1..len(``cycles``) from its pose at node ``step``.

        Level l spans ``cycles[l]`` cycles: its action is held for the first ``hold_cycles`` of them, the
        course for the rest (the tail, on the last level).
        """
        terms: list[list[info.Sym2]] = []
        penalty: list[np.ndarray] = []
        ceiling: list[info.Sym2] = []
        least_penalty: list[np.ndarray] = []
        m, a, depth = self.masters, len(self.turn_rates_rps), len(cycles)
        x, y, h = x_m[:, None], y_m[:, None], heading_rad[:, None]  # (M, 1): one own sequence of depth 0
        speed = self.speeds_mps[:, None, None]
        node = step
        for level, count in enumerate(cycles):
            leaves = level and level + 1 == depth  # the bounds of the leaves' branch and bound
            level_terms: list[info.Sym2] = []
            level_penalty = np.zeros(0)
            for c in range(count):
                if c == 0:  # every own sequence branches into its A extensions
                    x, y, h = advance_pose(
                        x[:, :, None],
                        y[:, :, None],
                        h[:, :, None],
                        speed,
                        self.turn_rates_rps[None, None, :],
                        self.dt_s,
                    )
                    x, y, h = x.reshape(m, -1), y.reshape(m, -1), h.reshape(m, -1)  # (M, A^(l+1))
                else:  # the level's action held, then (the tail) the course
                    rate = self.turn_rates_rps if c < hold_cycles else np.zeros(a)
                    x, y, h = advance_pose(
                        x, y, h, self.speeds_mps[:, None], np.tile(rate, x.shape[1] // a)[None, :], self.dt_s
                    )
                node += 1
                cycle_terms, dx, dy, ranges, p = self.sensed(node, x, y)
                level_terms.append(cycle_terms)
                excess = window_excess_m(ranges, self.window_m).sum(axis=1)
                level_penalty = excess if c == 0 else level_penalty + excess
                if leaves:
                    var_m2 = info.range_variance_m2(self.range_std_m)
                    weight = np.broadcast_to(np.asarray(p, dtype=float), ranges.shape) / var_m2
                    ceiling.append(rank_one_ceiling(dx, dy, ranges, weight, a))
            terms.append(level_terms)
            penalty.append(level_penalty)
            if leaves:
                least_penalty.append(level_penalty.reshape(m, -1, a).min(axis=-1))
        return Levels(terms, penalty, ceiling, least_penalty, (x, y, h))

def process_covariances(slave_nodes_m: np.ndarray, sensing: SensingModel) -> info.Sym2:
    """Q_k of every slave and cycle, linearised at the planned chord between nodes k and k+1, (N, S), m²."""
    odometry = OdometryModel(sensing.distance_std_m, sensing.heading_std_rad)
    chords = np.diff(np.asarray(slave_nodes_m, dtype=float), axis=1)  # (S, N, 2)
    q = np.array(
        [[odometry.chord_covariance_m2(chord) for chord in slave] for slave in chords]
    )  # (S, N, 2, 2)
    return info.sym2(q.transpose(1, 0, 2, 3))

def rank_one_ceiling(
    dx: np.ndarray, dy: np.ndarray, range_m: np.ndarray, weight: np.ndarray, actions: int
) -> info.Sym2:
    """A matrix U ≥ g_a u_a u_aᵀ (Loewner) for every group of A rank-one terms, components (..., A^l).

    The groups are the last axis taken A at a time (the A extensions of one prefix).  With ū the mean
    (sign-aligned) direction, v̄ ⊥ ū and s = max_a |u_a·v̄|: every unit u_a = cos φ ū + sin φ v̄ has
    |sin φ| ≤ s, so uᵀ D⁻¹ u ≤ 1/(1+s) + s²/(s(1+s)) = 1 for D = (1+s) ū ūᵀ + s(1+s) v̄ v̄ᵀ, i.e.
    u uᵀ ≤ D; then U = max_a g_a · D.
    """
    shape = (*dx.shape[:-1], -1, actions)
    safe = np.where(range_m > 0.0, range_m, 1.0)
    ux = np.where(range_m > 0.0, dx / safe, 0.0).reshape(shape)
    uy = np.where(range_m > 0.0, dy / safe, 0.0).reshape(shape)
    sign = np.where(ux * ux[..., :1] + uy * uy[..., :1] < 0.0, -1.0, 1.0)
    mx, my = (sign * ux).sum(axis=-1), (sign * uy).sum(axis=-1)
    norm = np.hypot(mx, my)
    mx, my = (
        np.where(norm > 0.0, mx / np.where(norm > 0.0, norm, 1.0), 1.0),
        np.where(norm > 0.0, my / np.where(norm > 0.0, norm, 1.0), 0.0),
    )
    spread = np.abs(ux * -my[..., None] + uy * mx[..., None]).max(axis=-1)  # s = max |u·v̄|, v̄ = (−ū_y, ū_x)
    g = weight.reshape(shape).max(axis=-1)
    along, across = g * (1.0 + spread), g * spread * (1.0 + spread)
    return info.Sym2(
        along * mx * mx + across * my * my,
        (along - across) * mx * my,
        along * my * my + across * mx * mx,
    )
