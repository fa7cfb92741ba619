"""``fim``'s tree search: every joint action sequence of the look-ahead scored by the slaves' predicted
information, exhaustively, by a beam, or by exact branch and bound on the last level."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from agents.estimation import information as info
from agents.planning.fim.mission import Levels, Mission, actions_of, children, own
from agents.planning.fim.options import FimOptions, checked

BOUND_ABOVE_LEAVES = 16384  # fewer leaves than this are all scored (no branch and bound)
LEAF_CHUNK = 2048  # leaves scored per chunk (the chunk's arrays stay in cache)


class Rule(NamedTuple):
    """How a search orders its nodes: ``hard`` (the violation first, then the criterion) or soft (the
    criterion plus ``penalty`` per metre outside the window, the violation 0)."""

    hard: bool
    penalty: float


@dataclass(frozen=True)
class DecisionNode:
    """One decision of the search: the mission, the node k it is taken at, the masters' poses there and
    what the slaves know there.

    Attributes:
        mission: The mission's precomputed data.
        step: The node k.
        x_m, y_m, heading_rad: The masters' planned poses at node k, shape (M,).
        information: Every slave's J_k, components of shape (S,).
    """

    mission: Mission
    step: int
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    information: info.Sym2


def floor(node: DecisionNode) -> DecisionNode:
    """``node`` with its window reduced to its lower bound, [r_min, ∞) (``keep_r_min``)."""
    mission = node.mission
    return replace(node, mission=replace(mission, window_m=(mission.window_m[0], math.inf)))


def floored(mission: Mission) -> bool:
    """Whether ``mission``'s window is a lower bound alone (``floor``)."""
    return math.isinf(mission.window_m[1])


class TreeSearch:
    """The receding-horizon search of ``fim`` with its options (``agents.planning.fim``'s docstring).

    Every node of the tree is scored by a pair (violation, criterion), compared lexicographically
    (``scored``): with ``window = "hard"`` the violation is the metres outside the range window and the
    criterion the slaves' information alone; with ``"soft"`` the violation is 0 and the criterion carries
    ``penalty`` per metre outside.  The beam, the branch and bound, the final choice and the guard all
    order nodes by that pair.

    Args:
        options: ``[planner.fim]``, validated here.
    """

    def __init__(self, options: FimOptions) -> None:
        self.options = checked(options)

    @property
    def rule(self) -> Rule:
        """How this search orders nodes first: ``"hard"`` and ``"feasible"`` (whose fallback is ``search``'s)
        by the violation, ``"soft"`` by the criterion plus ``penalty`` per metre outside."""
        if self.options.window == "soft":
            return Rule(hard=False, penalty=self.options.penalty)
        return Rule(hard=True, penalty=0.0)

    def scored(
        self, criterion: np.ndarray, excess_m: np.ndarray, rule: Rule | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The (violation, criterion) pair of nodes of criterion ``criterion`` and ``excess_m`` metres
        outside the range window (same shapes) under ``rule`` (default ``self.rule``): hard, (excess,
        criterion); soft, (0, criterion + penalty · excess)."""
        rule = self.rule if rule is None else rule
        if rule.hard:
            return excess_m, criterion
        return np.zeros_like(excess_m), criterion + rule.penalty * excess_m

    def tree(
        self, node: DecisionNode
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, info.Sym2, np.ndarray, Levels, np.ndarray]:
        """Every leaf of the tree at ``node``, exhaustively: each slave's criterion (S, L), every leaf's cost
        (the criterion of ``scored``, (L,)) and first joint action (L,), its J at the tree's last node (S,
        L), its own sequence index per master (L, M), the tree's levels and its violation (``scored``, (L,),
        m)."""
        mission, step = node.mission, node.step
        cycles = self.level_cycles(mission.steps - step)
        levels = mission.levels(step, cycles, self.options.hold_cycles, node.x_m, node.y_m, node.heading_rad)
        m, a = mission.masters, mission.actions
        width = a**m
        digits = np.array(np.unravel_index(np.arange(width), (a,) * m), dtype=np.int64).T  # (Aᴹ, M)
        seqs = np.zeros((1, m), dtype=np.int64)
        j = info.Sym2(*(c[:, None] for c in node.information))
        slaves = j[0].shape[0]
        per_slave = np.zeros((slaves, 1))
        penalty = np.zeros(1)
        violation = np.zeros(1)
        roots = np.zeros(1, dtype=np.int64)
        cycle = step
        for level in range(len(cycles)):
            n = len(seqs)
            js = children(mission, cycle, j, levels.terms[level], seqs, a)
            summed = self.criterion_value(js[0])
            for jc in js[1:]:
                summed = summed + self.criterion_value(jc)
            per_slave = (summed.reshape(slaves, width, n) + per_slave[:, None, :]).reshape(slaves, -1)
            excess = np.zeros((a,) * m + (n,))
            for i in range(m):
                excess = excess + own(levels.penalty[level][i][None, :], seqs[:, i], m, i, a)[0]
            excess = excess.reshape(width, n)
            level_violation, level_penalty = self.scored(np.zeros_like(excess), excess)
            penalty = (level_penalty + penalty[None, :]).reshape(-1)
            violation = (level_violation + violation[None, :]).reshape(-1)
            seqs = (digits[:, None, :] + a * seqs[None, :, :]).reshape(-1, m)
            roots = np.arange(width) if level == 0 else np.tile(roots, width)
            j = js[-1]
            cycle += len(levels.terms[level])
        total = per_slave.sum(axis=0) + penalty
        if self.options.window == "feasible" and violation.min() > 0.0 and not floored(mission):
            if self.options.keep_r_min:  # no leaf keeps the window: r_min alone, hard
                return self.tree(floor(node))
            total, violation = total + self.options.infeasible_penalty * violation, np.zeros_like(violation)
        return per_slave, total, roots, j, seqs, levels, violation

    # -- one decision ---------------------------------------------------------------------------------

    def decide(
        self,
        mission: Mission,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        information: info.Sym2,
    ) -> tuple[np.ndarray, info.Sym2]:
        """The joint action (M,) to take at node ``step`` and the slaves' information after it (S,)
        (``DecisionNode``'s fields, ``search``)."""
        return self.search(DecisionNode(mission, step, x_m, y_m, heading_rad, information))

    def search(self, node: DecisionNode) -> tuple[np.ndarray, info.Sym2]:
        """The joint action (M,) to take at ``node`` and the slaves' information after it (S,): the first
        action of the leaf first in (violation, criterion) order (``scored``; ties: the lowest first joint
        action), found exhaustively, by the beam and by branch and bound on the last level.

        ``window = "feasible"``: the hard search, kept where its leaf keeps every range inside the window;
        where none of the leaves searched does (the fleet has outgrown the window over the look-ahead), the
        soft search with ``infeasible_penalty`` instead, which does not chase the violation; with
        ``keep_r_min``, the hard search of the window [r_min, ∞) instead (``floor``).
        """
        if self.options.window != "feasible":
            return self.search_by(node, self.rule)[:2]
        joint, j, least_m = self.search_by(node, Rule(hard=True, penalty=0.0))
        if least_m == 0.0:
            return joint, j
        if self.options.keep_r_min:
            return self.search_by(floor(node), Rule(hard=True, penalty=0.0))[:2]
        joint, j, _ = self.search_by(node, Rule(hard=False, penalty=self.options.infeasible_penalty))
        return joint, j

    def search_by(self, node: DecisionNode, rule: Rule) -> tuple[np.ndarray, info.Sym2, float]:
        """``search`` under ``rule``, and the chosen leaf's violation (metres; 0 under a soft rule)."""
        mission = self.referenced(node.mission, node.step, node.information)
        step = node.step
        cycles = self.level_cycles(mission.steps - step)
        depth = len(cycles)
        levels = mission.levels(step, cycles, self.options.hold_cycles, node.x_m, node.y_m, node.heading_rad)
        m, a = mission.masters, mission.actions
        width = a**m  # joint actions per node
        digits = np.array(np.unravel_index(np.arange(width), (a,) * m), dtype=np.int64).T  # (Aᴹ, M)
        seqs = np.zeros((1, m), dtype=np.int64)  # each node's own sequence index per master (root: empty)
        cost = np.zeros(1)
        violation = np.zeros(1)
        roots = np.zeros(1, dtype=np.int64)
        j = info.Sym2(*(c[:, None] for c in node.information))  # nodes on the last axis: (S, n)
        first = j
        cycle = step  # the node the current level starts from
        for level in range(depth):
            if level:
                keep = self.beam_hard(violation, cost, width)
                seqs, cost, violation, roots = seqs[keep], cost[keep], violation[keep], roots[keep]
                j = info.Sym2(*(c[:, keep] for c in j))
            if level and level + 1 == depth:  # the leaves: bounded, scored by chunks, J never stored
                best, least_m = self.best_leaf_root(
                    mission, cycle, j, levels, level, seqs, cost, violation, roots, rule
                )
                return digits[best], info.Sym2(*(c[:, best] for c in first)), least_m
            js = children(mission, cycle, j, levels.terms[level], seqs, a)
            level_violation, level_cost = self.score(js, levels.penalty[level], seqs, a, rule)
            cost = (level_cost + cost[None, :]).reshape(-1)
            violation = (level_violation + violation[None, :]).reshape(-1)
            seqs = (digits[:, None, :] + a * seqs[None, :, :]).reshape(-1, m)
            roots = np.arange(width) if level == 0 else np.tile(roots, width)
            if level == 0:
                first = js[0]
            j = js[-1]
            cycle += len(levels.terms[level])
        best = lexicographic_best(violation, cost, roots)
        return digits[best], info.Sym2(*(c[:, best] for c in first)), float(violation.min())

    def beam(self, cost: np.ndarray, width: int) -> np.ndarray:
        """Indices (ascending) of the parents kept for the next level by cost alone: all, or the cheapest
        that fit ``max_leaves`` (ties: the lower index)."""
        budget = max(1, self.options.max_leaves // width)
        if len(cost) <= budget:
            return np.arange(len(cost))
        return np.sort(np.argsort(cost, kind="stable")[:budget])

    def beam_hard(self, violation: np.ndarray, cost: np.ndarray, width: int) -> np.ndarray:
        """Indices (ascending) of the parents kept for the next level in (violation, cost) order (ties: the
        lower index); where no parent violates (always with the soft window) that is ``beam``'s."""
        if not violation.any():
            return self.beam(cost, width)
        budget = max(1, self.options.max_leaves // width)
        if len(cost) <= budget:
            return np.arange(len(cost))
        return np.sort(np.lexsort((cost, violation))[:budget])

    def best_leaf_root(
        self,
        mission: Mission,
        cycle: int,
        parents: info.Sym2,
        levels: Levels,
        level: int,
        seqs: np.ndarray,
        cost: np.ndarray,
        violation: np.ndarray,
        roots: np.ndarray,
        rule: Rule | None = None,
    ) -> tuple[int, float]:
        """The first joint action of the leaf first in (violation, criterion) order (``scored``) below
        ``parents`` (J at node ``cycle``, (S, n)) of score (``violation``, ``cost``) (n,).

        Exact branch and bound: at every cycle c of the last level a parent's children hold J ≤ B_c, with
        B_0 = pred + Σ_i U_i,0 and B_c = (Q + B_{c−1}⁻¹)⁻¹ + Σ_i U_i,c (the prediction is monotone in the
        Loewner order), so they all cost at least ``cost`` + Σ_c criterion(B_c) (every criterion falls as J
        grows) and exceed the window by at least each master's least excess of the last level, the two
        floors taken through ``scored``.  Parents are scored in (violation floor, criterion floor) order, in
        chunks, until the next floor comes after the best leaf found.  Also that leaf's violation (m).
        """
        n, m = seqs.shape
        a = actions_of(levels)
        width = a**m
        chunk = max(1, LEAF_CHUNK // width)
        terms = levels.terms[level]
        if n * width <= BOUND_ABOVE_LEAVES:  # a small tree: score every leaf at once
            js = children(mission, cycle, parents, terms, seqs, a)
            level_violation, level_cost = self.score(js, levels.penalty[level], seqs, a, rule)
            leaf = (level_cost + cost[None, :]).reshape(-1)
            excess = (level_violation + violation[None, :]).reshape(-1)
            return lexicographic_best(excess, leaf, np.tile(roots, width)), float(excess.min())
        least = np.zeros(n)
        for i in range(m):
            least = least + levels.least_penalty[0][i][seqs[:, i]]
        floor_violation, floor = self.scored(cost.copy(), least, rule)
        floor_violation = floor_violation + violation
        ceiling = parents
        for c, bound in enumerate(levels.ceiling):
            ceiling = mission.predicted(cycle + c, ceiling)
            for i in range(m):
                ceiling = ceiling + info.Sym2(*(part[i][:, seqs[:, i]] for part in bound))
            floor += self.criterion_value(ceiling).sum(axis=0)
        order = np.lexsort((floor, floor_violation))
        best_violation, best_cost, best_root = np.inf, np.inf, -1
        for lo in range(0, n, chunk):
            idx = order[lo : lo + chunk]
            head_violation, head_cost = floor_violation[idx[0]], floor[idx[0]]
            if head_violation > best_violation or (
                head_violation == best_violation and head_cost > best_cost + 1e-9 * abs(best_cost)
            ):
                break  # every parent left comes after the best leaf
            part = info.Sym2(*(c[:, idx] for c in parents))
            js = children(mission, cycle, part, terms, seqs[idx], a)
            level_violation, level_cost = self.score(js, levels.penalty[level], seqs[idx], a, rule)
            leaf = (level_cost + cost[None, idx]).reshape(-1)
            excess = (level_violation + violation[None, idx]).reshape(-1)
            tiled = np.tile(roots[idx], width)
            at = lexicographic_best(excess, leaf, tiled, index=True)
            low_violation, low = float(excess[at]), float(leaf[at])
            if low_violation < best_violation or (low_violation == best_violation and low < best_cost):
                best_violation, best_cost, best_root = low_violation, low, int(tiled[at])
            elif low_violation == best_violation and low == best_cost:
                best_root = min(best_root, int(tiled[at]))
        return best_root, float(best_violation)

    def score(
        self,
        js: list[info.Sym2],
        penalty_m: np.ndarray,
        seqs: np.ndarray,
        actions: int,
        rule: Rule | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The (violation, criterion) pair (``scored``) of every child (Aᴹ, n) over a level: the criterion
        summed over slaves and the level's cycles (J of each cycle in ``js``), the metres outside the
        window summed over the masters (``window_excess``)."""
        n, m = seqs.shape
        summed = self.criterion_value(js[0]).sum(axis=0)
        for j in js[1:]:
            summed = summed + self.criterion_value(j).sum(axis=0)
        return self.scored(summed.reshape(actions**m, n), window_excess(penalty_m, seqs, actions), rule)

    def referenced(self, mission: Mission, step: int, information: info.Sym2) -> Mission:
        """``mission`` with κ² J_k⁻¹ (S,) at decision node ``step`` as the reference covariance of the
        curvature factor (``range_curvature`` κ > 0), else ``mission`` itself."""
        if self.options.range_curvature == 0.0:
            return mission
        return replace(mission, reference=(step, info.inverse(information), self.options.range_curvature**2))

    def level_cycles(self, remaining: int) -> list[int]:
        """Cycles of each level of the tree with ``remaining`` cycles left in the mission (the last level
        also holds the tail's cycles): H levels of ``hold_cycles``, then the tail, cut at the mission's end."""
        cycles: list[int] = []
        left = remaining
        for _ in range(self.options.horizon):
            if left <= 0:
                break
            cycles.append(min(self.options.hold_cycles, left))
            left -= cycles[-1]
        if cycles and left > 0:
            cycles[-1] += min(self.options.tail_cycles, left)
        return cycles

    def criterion_value(self, j: info.Sym2) -> np.ndarray:
        """trace J⁻¹, −log det J, λ_max(J⁻¹) or trace J⁻¹ · trace J⁻¹ / scale of every matrix of the batch."""
        criterion = self.options.criterion
        if criterion == "trace":
            return info.trace_of_inverse_m2(j)
        if criterion == "logdet":
            return info.negative_log_determinant(j)
        if criterion == "trace-squared":
            t = info.trace_of_inverse_m2(j)
            return t * (t / self.options.criterion_scale_m2)
        return info.largest_eigenvalue_of_inverse_m2(j)


def window_excess(penalty_m: np.ndarray, seqs: np.ndarray, actions: int) -> np.ndarray:
    """Metres outside the range window of every child (Aᴹ, n) over a level: each master's own excess
    (``Levels.penalty``, (M, A^(l+1))) summed over the masters, in master order."""
    n, m = seqs.shape
    total = np.zeros((actions,) * m + (n,))
    for i in range(m):
        total = total + own(penalty_m[i][None, :], seqs[:, i], m, i, actions)[0]
    return total.reshape(actions**m, n)


def lexicographic_best(
    violation: np.ndarray, cost: np.ndarray, roots: np.ndarray, *, index: bool = False
) -> int:
    """The first joint action (``roots``) of the node first in (violation, cost) order; ties: the lowest
    first joint action.  ``index``: the node's own index instead (the lowest root's lowest node)."""
    feasible = violation == violation.min()
    cheapest = feasible & (cost == cost[feasible].min())
    at = np.flatnonzero(cheapest)
    at = at[roots[at] == roots[at].min()]
    return int(at.min()) if index else int(roots[at.min()])
