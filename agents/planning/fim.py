"""``fim``: a receding-horizon information planner for the masters.

Every cycle k the planner looks ``horizon`` cycles ahead over the joint actions of all masters (Aᴹ per
cycle: every master picks one turn rate of eq. (28)), predicts each slave's position information along its
planned path with the recursion of ``agents.estimation.information``

    J_{k+1} = (Q_k + J_k⁻¹)⁻¹ + Σ_i p_i · h_i h_iᵀ / σ_r²

(Q_k the slave's odometry covariance linearised at its planned displacement, p_i the probability that
master i's ping reaches the slave) and scores a candidate sequence by

    Σ_{h=1..H} Σ_slaves trace J_{k+h}⁻¹   (criterion "trace", m², A-optimal)
    Σ_{h=1..H} Σ_slaves −log det J_{k+h}  (criterion "logdet", D-optimal)
    Σ_{h=1..H} Σ_slaves λ_max(J_{k+h}⁻¹)  (criterion "max-eig", m², E-optimal: the worst direction)

plus ``penalty`` × the metres by which every master–slave range falls outside [r_min, r_fit] (eq. 18's
window measured in metres, so that an infeasible geometry still points back to the window).  It executes
the first joint action of the cheapest sequence, carries the J of that action forward and plans again.
Like the paper's policy it plans from planned (noise-free) positions, so the plan is a deterministic
function of the planning problem.

With ``range_curvature`` κ > 0 each range term is scaled by ``information.curvature_factor``: the
range's second-order error, of variance σ⊥⁴ / (2 r²) with σ⊥² the slave's variance across the line of sight,
counts as extra noise, σ⊥ taken κ times over (a margin for an estimate whose error outgrows its covariance).
σ⊥² is read from the slave's covariance at the decision node, J_k⁻¹, predicted through the look-ahead's cycles
by the odometry alone (P_n = J_k⁻¹ + Σ_{j=k}^{n−1} Q_j, the same for every candidate), so a pass closer than
the slave's uncertainty across the line of sight is worth less than the bound says.  The recursion is then
no longer the bound of ``eval/bound.py``; with κ = 0 (the default) it is.

The search expands the tree level by level: each master's own positions, range information and range
penalty are computed once per own action sequence (Aˡ per master at depth l) and shared by every joint
node that contains that sequence; a joint node adds its masters' terms by broadcasting.  The search is
exhaustive while the tree has at most ``max_leaves`` leaves; a larger tree keeps, at each level, only the
cheapest parents that fit the budget (a beam: then the result may differ from the exhaustive optimum).

Closed loop (``decide_from_belief``): a master replans every cycle from its belief of the slaves, guarded by
an incumbent sequence: the joint actions it committed to at its previous decision (the held levels of the
leaf it chose), and beyond them the open-loop plan of the same planner (``prepare``; before the first
decision, the open-loop plan alone).  At node k the planner scores every leaf (exhaustively) per slave,
c_s = Σ_h criterion_s(J_{k+h}) along the believed paths, over the tree's cycles and then ``guard_cycles``
more in which every leaf is continued by the incumbent's own joint actions (what a turn leaves behind shows
long after the tree's cycles), and keeps only the leaves with c_s ≤ c_s^inc for every slave, c^inc the
incumbent leaf's (a Pareto improvement on the incumbent, which always qualifies); of those it takes the
cheapest by the tree's cost above, and that leaf becomes the next incumbent.  A tree of more than
``max_leaves`` leaves is replanned unguarded.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from agents.estimation import information as info
from agents.models.kinematics import advance_pose
from agents.models.odometry import OdometryModel
from agents.planning.planners import PlanningProblem, SensingModel
from channel.acoustic.config import ChannelConfig, packet_duration_s
from channel.acoustic.model import success_probability
from channel.common.errors import BadInput
from channel.common.memo import BoundedMemo

Criterion = Literal["trace", "logdet", "max-eig"]
CRITERIA: tuple[Criterion, ...] = ("trace", "logdet", "max-eig")
DeliveryFn = Callable[[np.ndarray], np.ndarray]

BOUND_ABOVE_LEAVES = 16384  # fewer leaves than this are all scored (no branch and bound)
LEAF_CHUNK = 2048  # leaves scored per chunk (the chunk's arrays stay in cache)
GUARD_CYCLES = 12  # cycles after the tree over which the guarded replanning compares each slave (docs/closed_loop.md)
DELIVERY_GRID_STEP_M = 5.0  # the loss model's delivery probability is tabulated at this spacing ...
DELIVERY_GRID_MAX_M = 50_000.0  # ... up to this range (held constant beyond)
_PLANNED: BoundedMemo[bytes, np.ndarray] = BoundedMemo(1)  # the last plan of any FimPlanner (read-only), by options and problem


def delivery_probability(channel: ChannelConfig, master_count: int) -> DeliveryFn | None:
    """Probability that a master's ping reaches a slave at range r, as the planner predicts it.

    ``None`` when every ping is delivered (the ideal channel; an acoustic channel without loss or slot
    limit).  Otherwise the loss model's delivery probability of the path length (tabulated every
    ``DELIVERY_GRID_STEP_M`` metres, linear in between), times 0 beyond the reach of a TDMA slot,
    (slot − packet)·c, when several masters share the cycle (a later arrival runs into the next slot).
    Collisions of pings sent at once (no TDMA) are not predicted.
    """
    if channel.kind == "ideal":
        return None
    reach_m = float("inf")
    if channel.tdma.enabled and master_count > 1:
        reach_m = (channel.tdma.slot_s - packet_duration_s(channel)) * channel.sound_speed_mps
    if channel.loss.model == "none" and reach_m == float("inf"):
        return None
    grid_m = np.arange(0.0, DELIVERY_GRID_MAX_M + DELIVERY_GRID_STEP_M, DELIVERY_GRID_STEP_M)
    table = np.array([success_probability(channel, float(r)) for r in grid_m])

    def probability(range_m: np.ndarray) -> np.ndarray:
        p = np.interp(range_m, grid_m, table)
        return np.where(range_m <= reach_m, p, 0.0)

    return probability


@dataclass(frozen=True)
class _Levels:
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


class FimPlanner:
    """Receding-horizon planner minimising the slaves' predicted covariance (see the module docstring).

    Args:
        horizon: Cycles looked ahead H (at least 1).
        criterion: ``"trace"`` (Σ trace J⁻¹, m²), ``"logdet"`` (Σ −log det J) or ``"max-eig"``
            (Σ λ_max(J⁻¹), m²: the variance across the weakest direction, e.g. across a single master's
            line of sight).
        penalty: Weight of one metre of range outside [r_min, r_fit], per pair and cycle, in the units of
            the criterion (m² per metre for ``"trace"`` and ``"max-eig"``).
        max_leaves: Largest tree searched exhaustively; deeper levels of a larger tree keep only the
            cheapest parents that fit (a beam).
        hold_cycles: Cycles each looked-ahead action is held (a level of the tree spans this many cycles,
            so the look-ahead reaches H·hold cycles with the same (Aᴹ)ᴴ leaves); the first cycle of the
            best sequence is executed and the plan is redone every cycle.
        tail_cycles: Cycles after the tree's last level in which every master holds its course (turn rate
            0), scored like the others: the leaf's value of the geometry it leaves behind.
        guard_cycles: Closed loop only: cycles after the tree over which the guard compares each slave's
            criterion, every leaf continued by the incumbent's own joint actions (``leaf_costs``); 0 compares
            over the tree alone.
        range_curvature: κ ≥ 0: scale every range term by ``information.curvature_factor`` at κ² times the
            slave's odometry-predicted covariance (see the module docstring); 0: the bound's recursion.
    """

    def __init__(
        self,
        horizon: int = 2,
        criterion: Criterion = "trace",
        penalty: float = 10.0,
        max_leaves: int = 250_000,
        hold_cycles: int = 1,
        tail_cycles: int = 0,
        guard_cycles: int = GUARD_CYCLES,
        range_curvature: float = 0.0,
    ) -> None:
        if int(horizon) < 1:
            raise BadInput(f"planner.horizon: {horizon} (must be at least 1)")
        if criterion not in CRITERIA:
            raise BadInput(f"planner.criterion: {criterion!r} (expected one of {', '.join(CRITERIA)})")
        if not penalty >= 0.0:
            raise BadInput(f"planner.penalty: {penalty} (must be non-negative)")
        if int(max_leaves) < 1:
            raise BadInput(f"planner.max_leaves: {max_leaves} (must be at least 1)")
        if int(hold_cycles) < 1:
            raise BadInput(f"planner.hold_cycles: {hold_cycles} (must be at least 1)")
        if int(tail_cycles) < 0:
            raise BadInput(f"planner.tail_cycles: {tail_cycles} (must be non-negative)")
        if int(guard_cycles) < 0:
            raise BadInput(f"planner.guard_cycles: {guard_cycles} (must be non-negative)")
        if not range_curvature >= 0.0:
            raise BadInput(f"planner.range_curvature: {range_curvature} (must be non-negative)")
        self.horizon, self.criterion = int(horizon), criterion
        self.penalty, self.max_leaves = float(penalty), int(max_leaves)
        self.hold_cycles, self.tail_cycles = int(hold_cycles), int(tail_cycles)
        self.guard_cycles = int(guard_cycles)
        self.range_curvature = float(range_curvature)

    # -- mission --------------------------------------------------------------------------------------

    def plan(self, problem: PlanningProblem, rng: np.random.Generator) -> np.ndarray:
        """The joint plan (N, M): the first action of the best sequence, replanned every cycle.

        The plan depends on ``problem`` and the options alone (``rng`` is unused), so it is computed once per
        process for equal ones (``_open_loop``) and returned as a copy: a Monte Carlo study plans once.
        """
        return self._open_loop(problem).copy()

    def _plan(self, problem: PlanningProblem) -> np.ndarray:
        mission = _Mission.of(problem)
        n, m = problem.steps, len(problem.master_names)
        plan = np.zeros((n, m), dtype=np.int64)
        x, y = problem.master_starts_m[:, 0].astype(float), problem.master_starts_m[:, 1].astype(float)
        heading = problem.master_headings_rad.astype(float)
        j = mission.initial
        for k in range(n):
            joint, j = self.decide(mission, k, x, y, heading, j)
            plan[k] = joint
            x, y, heading = advance_pose(
                x, y, heading, problem.master_speeds_mps, problem.actions_rps[joint], problem.dt_s
            )
        return plan

    # -- planning from a belief (closed loop) ---------------------------------------------------------

    def prepare(self, problem: PlanningProblem) -> _Mission:
        """The mission data every decision of ``problem`` shares (``decide``, ``decide_from_belief``),
        with this planner's open-loop plan of ``problem`` as the incumbent of the guarded replanning.

        One master's decisions from a belief go through one prepared mission, node after node (it holds
        the sequence the master committed to at its last decision).
        """
        return replace(_Mission.of(problem), incumbent=self._open_loop(problem), committed={})

    def _open_loop(self, problem: PlanningProblem) -> np.ndarray:
        """This planner's open-loop plan (N, M) of ``problem``, read-only, once per process for equal problems
        and options (every seed of a study, and every master replanning against it, share it)."""
        options = (
            self.horizon, self.criterion, self.penalty, self.max_leaves, self.hold_cycles, self.tail_cycles,
            self.range_curvature,
        )
        key = pickle.dumps((problem, options), protocol=pickle.HIGHEST_PROTOCOL)
        plan = _PLANNED.get(key)
        if plan is None:
            plan = self._plan(problem)
            plan.flags.writeable = False
            _PLANNED.put(key, plan)
        return plan

    def decide_from_belief(
        self,
        mission: _Mission,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        offsets_m: np.ndarray,
        information: info.Sym2,
    ) -> np.ndarray:
        """The joint action (M,) at node ``step`` planned from a belief of the slaves, not their plan.

        The belief moves each slave's planned path by ``offsets_m`` (S, 2) (its latest report's shift) and
        starts the recursion from ``information`` (every slave's J_k = Σ_k⁻¹), ``agents.planning.belief``.
        With the incumbent of ``prepare`` the choice is guarded: of the leaves that predict no slave worse
        than the incumbent leaf over the tree and the ``guard_cycles`` after it (``leaf_costs``,
        ``incumbent_leaf``, ``guarded_leaf``), the cheapest by the tree's cost; its held joint actions
        become the committed sequence of the next decision.
        """
        shifted = replace(mission, slave_nodes_m=mission.slave_nodes_m + offsets_m[:, None, :])
        cycles = self.level_cycles(mission.steps - step)
        width = mission.actions**mission.masters
        if mission.incumbent is None or width ** len(cycles) > self.max_leaves:
            mission.committed.clear()
            return self.decide(shifted, step, x_m, y_m, heading_rad, information)[0]
        per_slave, total, roots = self.leaf_costs(shifted, step, x_m, y_m, heading_rad, information)
        leaf = guarded_leaf(per_slave, total, roots, self.incumbent_leaf(mission, step))
        mission.committed.clear()
        node = step
        for count in cycles:  # the leaf's joint action of each level, over the cycles it is held
            for held in range(node, node + min(count, self.hold_cycles)):
                mission.committed[held] = leaf % width
            leaf //= width
            node += count
        return np.array(np.unravel_index(mission.committed[step], (mission.actions,) * mission.masters))

    def incumbent_leaf(self, mission: _Mission, step: int) -> int:
        """The leaf of the tree at node ``step`` that follows the incumbent (``leaf_costs``' index
        Σ_l d_l·(Aᴹ)^l): level l, from node n_l, takes the joint action committed for n_l at the last
        decision, else the open-loop plan's joint action at n_l."""
        width = mission.actions**mission.masters
        leaf, node = 0, step
        for level, count in enumerate(self.level_cycles(mission.steps - step)):
            leaf += mission.incumbent_joint(node) * width**level
            node += count
        return leaf

    def leaf_costs(
        self,
        mission: _Mission,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        information: info.Sym2,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every leaf of the tree at node ``step``, exhaustively (no beam, no bound), leaf Σ_l d_l·(Aᴹ)^l
        taking joint action d_l at level l, with each slave's criterion continued past the tree: what the
        guard compares.

        After the tree's last node n_L, every leaf is continued through the cycles n_L .. n_L + G − 1 (G =
        ``guard_cycles``, cut at the mission's end) by the incumbent's joint action of each of those nodes
        (``_Mission.incumbent_joint``), from the masters' poses the leaf left them in, and every slave's
        criterion of those cycles is added to its tree criterion.  A turn costs a slave little within the
        tree's cycles but moves the masters for long after; the continuation prices what the leaf leaves
        behind against what the incumbent leaves behind (the incumbent leaf continued is the incumbent
        itself).  The cost (second value) stays the tree's.

        Returns:
            The criterion of every slave summed over the tree's cycles and the continuation's, (S, L) (the
            tree's alone with ``guard_cycles`` 0); every leaf's cost as ``decide`` scores it (the criterion
            summed over slaves and the tree's cycles plus the weighted window excess), (L,); every leaf's
            first joint action, (L,).
        """
        mission = self._referenced(mission, step, information)
        per_slave, total, roots, last, seqs, levels = self._tree(mission, step, x_m, y_m, heading_rad, information)
        node = step + sum(self.level_cycles(mission.steps - step))
        end = min(mission.steps, node + self.guard_cycles)
        if node >= end:
            return per_slave, total, roots
        return per_slave + self._continuation(mission, node, end, last, seqs, levels.end_poses), total, roots

    def _continuation(
        self,
        mission: _Mission,
        node: int,
        end: int,
        information: info.Sym2,
        seqs: np.ndarray,
        poses: tuple[np.ndarray, np.ndarray, np.ndarray],
    ) -> np.ndarray:
        """Every slave's criterion summed over cycles ``node`` .. ``end`` − 1, (S, L): leaf l's J at ``node``
        (``information``, components (S, L)) carried through each cycle by the incumbent's joint action,
        each master from its pose of the leaf's own sequence (``poses``, each (M, A^H); ``seqs`` (L, M)
        the leaves' own sequence indices)."""
        x, y, heading = poses
        m, own = mission.masters, poses[0].shape[1]
        # every leaf is one combination of the masters' own sequences: on their grid (S, A^H, .., A^H),
        # flattened, each master's terms add by broadcasting
        grid = np.ravel_multi_index(tuple(seqs.T), (own,) * m)  # leaf -> grid index (a permutation)
        slaves = information[0].shape[0]
        j = info.Sym2(*(np.empty_like(c) for c in information))
        for part, leaf in zip(j, information, strict=True):
            part[:, grid] = leaf
        summed = np.zeros(information[0].shape)
        speeds = mission.speeds_mps[:, None]
        for n in range(node, end):
            joint = np.unravel_index(mission.incumbent_joint(n), (mission.actions,) * m)
            rates = mission.turn_rates_rps[np.array(joint)][:, None]  # (M, 1): every own sequence alike
            x, y, heading = advance_pose(x, y, heading, speeds, rates, mission.dt_s)
            terms = mission.sensed(n + 1, x, y)[0]  # (M, S, A^H)
            added = []
            for part in terms:
                total = np.zeros((slaves,) + (1,) * m)
                for i in range(m):
                    shape = [slaves] + [1] * m
                    shape[1 + i] = own
                    total = total + part[i].reshape(shape)
                added.append(total.reshape(slaves, -1))
            j = mission.predicted(n, j) + info.Sym2(*added)
            summed = summed + self._criterion(j)
        return summed[:, grid]

    def _tree(
        self,
        mission: _Mission,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        information: info.Sym2,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, info.Sym2, np.ndarray, _Levels]:
        """``leaf_costs``' three values, then every leaf's J at the tree's last node (S, L), its own
        sequence index per master (L, M) and the tree's levels."""
        cycles = self.level_cycles(mission.steps - step)
        levels = mission.levels(step, cycles, self.hold_cycles, x_m, y_m, heading_rad)
        m, a = mission.masters, mission.actions
        width = a**m
        digits = np.array(np.unravel_index(np.arange(width), (a,) * m), dtype=np.int64).T  # (Aᴹ, M)
        seqs = np.zeros((1, m), dtype=np.int64)
        j = info.Sym2(*(c[:, None] for c in information))
        slaves = j[0].shape[0]
        per_slave = np.zeros((slaves, 1))
        penalty = np.zeros(1)
        roots = np.zeros(1, dtype=np.int64)
        cycle = step
        for level in range(len(cycles)):
            n = len(seqs)
            js = _children(mission, cycle, j, levels.terms[level], seqs, a)
            summed = self._criterion(js[0])
            for jc in js[1:]:
                summed = summed + self._criterion(jc)
            per_slave = (summed.reshape(slaves, width, n) + per_slave[:, None, :]).reshape(slaves, -1)
            excess = np.zeros((a,) * m + (n,))
            for i in range(m):
                excess = excess + _own(levels.penalty[level][i][None, :], seqs[:, i], m, i, a)[0]
            penalty = (self.penalty * excess.reshape(width, n) + penalty[None, :]).reshape(-1)
            seqs = (digits[:, None, :] + a * seqs[None, :, :]).reshape(-1, m)
            roots = np.arange(width) if level == 0 else np.tile(roots, width)
            j = js[-1]
            cycle += len(levels.terms[level])
        return per_slave, per_slave.sum(axis=0) + penalty, roots, j, seqs, levels

    # -- one decision ---------------------------------------------------------------------------------

    def decide(
        self,
        mission: _Mission,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        information: info.Sym2,
    ) -> tuple[np.ndarray, info.Sym2]:
        """The joint action (M,) to take at node ``step`` and the slaves' information after it (S,).

        Args:
            mission: The mission's precomputed data.
            step: The node k the action is taken at.
            x_m, y_m, heading_rad: The masters' planned poses at node k, shape (M,).
            information: Every slave's J_k, components of shape (S,).
        """
        mission = self._referenced(mission, step, information)
        cycles = self.level_cycles(mission.steps - step)
        depth = len(cycles)
        levels = mission.levels(step, cycles, self.hold_cycles, x_m, y_m, heading_rad)
        m, a = mission.masters, mission.actions
        width = a**m  # joint actions per node
        digits = np.array(np.unravel_index(np.arange(width), (a,) * m), dtype=np.int64).T  # (Aᴹ, M)
        seqs = np.zeros((1, m), dtype=np.int64)  # each node's own sequence index per master (root: empty)
        cost = np.zeros(1)
        roots = np.zeros(1, dtype=np.int64)
        j = info.Sym2(*(c[:, None] for c in information))  # nodes on the last axis: (S, n)
        first = j
        cycle = step  # the node the current level starts from
        for level in range(depth):
            if level:
                keep = self._beam(cost, width)
                seqs, cost, roots = seqs[keep], cost[keep], roots[keep]
                j = info.Sym2(*(c[:, keep] for c in j))
            if level and level + 1 == depth:  # the leaves: bounded, scored by chunks, J never stored
                best = self._best_leaf_root(mission, cycle, j, levels, level, seqs, cost, roots)
                return digits[best], info.Sym2(*(c[:, best] for c in first))
            js = _children(mission, cycle, j, levels.terms[level], seqs, a)
            cost = (self._score(js, levels.penalty[level], seqs, a) + cost[None, :]).reshape(-1)
            seqs = (digits[:, None, :] + a * seqs[None, :, :]).reshape(-1, m)
            roots = np.arange(width) if level == 0 else np.tile(roots, width)
            if level == 0:
                first = js[0]
            j = js[-1]
            cycle += len(levels.terms[level])
        best = int(roots[cost == cost.min()].min())  # ties: the lowest first joint action
        return digits[best], info.Sym2(*(c[:, best] for c in first))

    def _referenced(self, mission: _Mission, step: int, information: info.Sym2) -> _Mission:
        """``mission`` with κ² J_k⁻¹ (S,) at decision node ``step`` as the reference covariance of the
        curvature factor (``range_curvature`` κ > 0), else ``mission`` itself."""
        if self.range_curvature == 0.0:
            return mission
        return replace(mission, reference=(step, info.inverse(information), self.range_curvature**2))

    def level_cycles(self, remaining: int) -> list[int]:
        """Cycles of each level of the tree with ``remaining`` cycles left in the mission (the last level
        also holds the tail's cycles): H levels of ``hold_cycles``, then the tail, cut at the mission's end."""
        cycles: list[int] = []
        left = remaining
        for _ in range(self.horizon):
            if left <= 0:
                break
            cycles.append(min(self.hold_cycles, left))
            left -= cycles[-1]
        if cycles and left > 0:
            cycles[-1] += min(self.tail_cycles, left)
        return cycles

    def _beam(self, cost: np.ndarray, width: int) -> np.ndarray:
        """Indices (ascending) of the parents kept for the next level: all, or the cheapest that fit."""
        budget = max(1, self.max_leaves // width)
        if len(cost) <= budget:
            return np.arange(len(cost))
        return np.sort(np.argsort(cost, kind="stable")[:budget])

    def _best_leaf_root(
        self,
        mission: _Mission,
        cycle: int,
        parents: info.Sym2,
        levels: _Levels,
        level: int,
        seqs: np.ndarray,
        cost: np.ndarray,
        roots: np.ndarray,
    ) -> int:
        """The first joint action of the cheapest leaf below ``parents`` (J at node ``cycle``, (S, n)) of
        cost ``cost`` (n,).

        Exact branch and bound: at every cycle c of the last level a parent's children hold J ≤ B_c, with
        B_0 = pred + Σ_i U_i,0 and B_c = (Q + B_{c−1}⁻¹)⁻¹ + Σ_i U_i,c (the prediction is monotone in the
        Loewner order), so they all cost at least ``cost`` + Σ_c criterion(B_c) + Σ_i least penalty (every
        criterion falls as J grows).  Parents are scored cheapest bound first, in chunks, until the next
        bound exceeds the best leaf found.
        """
        n, m = seqs.shape
        a = _actions(levels)
        width = a**m
        chunk = max(1, LEAF_CHUNK // width)
        terms = levels.terms[level]
        if n * width <= BOUND_ABOVE_LEAVES:  # a small tree: score every leaf at once
            js = _children(mission, cycle, parents, terms, seqs, a)
            leaf = self._score(js, levels.penalty[level], seqs, a) + cost[None, :]
            return int(roots[(leaf == leaf.min()).any(axis=0)].min())
        floor = cost.copy()
        for i in range(m):
            floor += self.penalty * levels.least_penalty[0][i][seqs[:, i]]
        ceiling = parents
        for c, bound in enumerate(levels.ceiling):
            ceiling = mission.predicted(cycle + c, ceiling)
            for i in range(m):
                ceiling = ceiling + info.Sym2(*(part[i][:, seqs[:, i]] for part in bound))
            floor += self._criterion(ceiling).sum(axis=0)
        order = np.argsort(floor, kind="stable")
        best_cost, best_root = np.inf, -1
        for lo in range(0, n, chunk):
            idx = order[lo : lo + chunk]
            if floor[idx[0]] > best_cost + 1e-9 * abs(best_cost):
                break  # every parent left is bounded above the best leaf
            part = info.Sym2(*(c[:, idx] for c in parents))
            js = _children(mission, cycle, part, terms, seqs[idx], a)
            leaf = self._score(js, levels.penalty[level], seqs[idx], a) + cost[None, idx]
            low = float(leaf.min())
            if low <= best_cost:
                root = int(roots[idx][(leaf == low).any(axis=0)].min())
                best_root = root if low < best_cost else min(best_root, root)
                best_cost = low
        return best_root

    def _criterion(self, j: info.Sym2) -> np.ndarray:
        """trace J⁻¹, −log det J or λ_max(J⁻¹) of every matrix of the batch."""
        if self.criterion == "trace":
            return info.trace_of_inverse_m2(j)
        if self.criterion == "logdet":
            return info.negative_log_determinant(j)
        return info.largest_eigenvalue_of_inverse_m2(j)

    def _score(
        self, js: list[info.Sym2], penalty_m: np.ndarray, seqs: np.ndarray, actions: int
    ) -> np.ndarray:
        """Cost of every child (Aᴹ, n): the criterion summed over slaves and the level's cycles (J of each
        cycle in ``js``) plus the weighted window excess."""
        n, m = seqs.shape
        summed = self._criterion(js[0]).sum(axis=0)
        for j in js[1:]:
            summed = summed + self._criterion(j).sum(axis=0)
        total = summed.reshape((actions,) * m + (n,))
        if self.penalty > 0.0:
            for i in range(m):
                total = total + self.penalty * _own(penalty_m[i][None, :], seqs[:, i], m, i, actions)[0]
        return total.reshape(actions**m, n)


def guarded_leaf(per_slave: np.ndarray, total: np.ndarray, roots: np.ndarray, incumbent: int) -> int:
    """The guarded choice among the leaves of ``FimPlanner.leaf_costs``: of the leaves whose criterion
    c_s ≤ c_s^inc for every slave s (the incumbent leaf's; a Pareto improvement on it, the incumbent
    itself included), the cheapest by ``total``.  Ties: the lowest first joint action, then the lowest leaf.
    """
    floor = per_slave[:, incumbent : incumbent + 1]
    allowed = (per_slave <= floor + 1e-12 * np.abs(floor)).all(axis=0)
    allowed[incumbent] = True
    cost = np.where(allowed, total, np.inf)
    cheapest = np.flatnonzero(cost == cost.min())
    return int(cheapest[roots[cheapest] == roots[cheapest].min()].min())


def _children(
    mission: _Mission, cycle: int, parents: info.Sym2, terms: list[info.Sym2], seqs: np.ndarray, actions: int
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
                total = total + _own(comp_terms[i], seqs[:, i], m, i, actions)
            parts.append(total.reshape(-1, actions**m * n))
        j = info.Sym2(*parts)
        out.append(j)
    return out


def _own(values: np.ndarray, prefix: np.ndarray, masters: int, master: int, actions: int) -> np.ndarray:
    """Master ``master``'s per-sequence values (S, A^(l+1)) for the children of the nodes whose own prefix
    is ``prefix`` (n,), shaped (S, 1, .., A, .., 1, n) with A on that master's axis (broadcastable)."""
    rows = values.shape[0]
    per_child = values.reshape(rows, -1, actions).transpose(0, 2, 1)[:, :, prefix]  # (S, A, n)
    shape = [rows] + [1] * masters + [len(prefix)]
    shape[1 + master] = actions
    return per_child.reshape(shape)


def _actions(levels: _Levels) -> int:
    """A: the number of actions (depth 1 holds A own sequences per master)."""
    return int(levels.penalty[0].shape[1])


@dataclass(frozen=True)
class _Mission:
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

    @classmethod
    def of(cls, problem: PlanningProblem) -> _Mission:
        """Precompute a problem's mission data; raise ``BadInput`` without a sensing model."""
        sensing = problem.sensing
        if sensing is None:
            raise BadInput(
                "planner fim: the planning problem carries no sensing model (noise, channel, window)"
            )
        process = _process_covariances(problem.slave_nodes_m, sensing)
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
            probability p (M, S, n), or 1.0 without a loss model.
        """
        slaves = self.slave_nodes_m[:, node][None, :, None, :]  # (1, S, 1, 2)
        master_m = np.stack([x_m, y_m], axis=-1)[:, None, :, :]  # (M, 1, n, 2)
        dx = master_m[..., 0] - slaves[..., 0]
        dy = master_m[..., 1] - slaves[..., 1]
        ranges = np.sqrt(dx * dx + dy * dy)  # (M, S, n)
        p = 1.0 if self.delivery is None else self.delivery(ranges)
        if self.reference is not None:
            p = p * info.curvature_factor(dx, dy, self.covariance_at(node), self.range_std_m)
        return info.range_information(slaves, master_m, self.range_std_m, p), dx, dy, ranges, p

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
    ) -> _Levels:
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
        lo, hi = self.window_m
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
                excess = (np.clip(lo - ranges, 0.0, None) + np.clip(ranges - hi, 0.0, None)).sum(axis=1)
                level_penalty = excess if c == 0 else level_penalty + excess
                if leaves:
                    var_m2 = info.range_variance_m2(self.range_std_m)
                    weight = np.broadcast_to(np.asarray(p, dtype=float), ranges.shape) / var_m2
                    ceiling.append(_rank_one_ceiling(dx, dy, ranges, weight, a))
            terms.append(level_terms)
            penalty.append(level_penalty)
            if leaves:
                least_penalty.append(level_penalty.reshape(m, -1, a).min(axis=-1))
        return _Levels(terms, penalty, ceiling, least_penalty, (x, y, h))


def _process_covariances(slave_nodes_m: np.ndarray, sensing: SensingModel) -> info.Sym2:
    """Q_k of every slave and cycle, linearised at the planned chord between nodes k and k+1, (N, S), m²."""
    odometry = OdometryModel(sensing.distance_std_m, sensing.heading_std_rad)
    chords = np.diff(np.asarray(slave_nodes_m, dtype=float), axis=1)  # (S, N, 2)
    q = np.array(
        [[odometry.chord_covariance_m2(chord) for chord in slave] for slave in chords]
    )  # (S, N, 2, 2)
    return info.sym2(q.transpose(1, 0, 2, 3))


def _rank_one_ceiling(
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
