"""``fim`` in closed loop: a decision from the masters' belief of the slaves, guarded by the incumbent plan
so that no slave is predicted worse than under it (``docs/closed_loop.md``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from agents.estimation import information as info
from agents.models.kinematics import advance_pose
from agents.planning.fim.mission import Mission
from agents.planning.fim.search import DecisionNode, TreeSearch


class GuardedSearch(TreeSearch):
    """The tree search, and the guarded choice among its leaves from a belief (``decide_from_belief``)."""

    def decide_from_belief(
        self,
        mission: Mission,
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
        than the incumbent leaf over the tree and the ``guard_cycles`` after it (``leaf_scores``,
        ``incumbent_leaf``, ``guarded_leaf``), the cheapest by the tree's cost; its held joint actions
        become the committed sequence of the next decision.
        """
        shifted = replace(mission, slave_nodes_m=mission.slave_nodes_m + offsets_m[:, None, :])
        cycles = self.level_cycles(mission.steps - step)
        width = mission.actions**mission.masters
        if (
            not self.options.guard
            or mission.incumbent is None
            or width ** len(cycles) > self.options.max_leaves
        ):
            mission.committed.clear()
            return self.decide(shifted, step, x_m, y_m, heading_rad, information)[0]
        per_slave, total, roots, violation = self.leaf_scores(
            shifted, step, x_m, y_m, heading_rad, information
        )
        leaf = guarded_leaf(per_slave, total, roots, self.incumbent_leaf(mission, step), violation)
        mission.committed.clear()
        node = step
        for count in cycles:  # the leaf's joint action of each level, over the cycles it is held
            for held in range(node, node + min(count, self.options.hold_cycles)):
                mission.committed[held] = leaf % width
            leaf //= width
            node += count
        return np.array(np.unravel_index(mission.committed[step], (mission.actions,) * mission.masters))

    def incumbent_leaf(self, mission: Mission, step: int) -> int:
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
        mission: Mission,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        information: info.Sym2,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``leaf_scores``' first three values: each slave's criterion, every leaf's cost, its first action."""
        per_slave, total, roots, _ = self.leaf_scores(mission, step, x_m, y_m, heading_rad, information)
        return per_slave, total, roots

    def leaf_scores(
        self,
        mission: Mission,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        information: info.Sym2,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every leaf of the tree at node ``step``, exhaustively (no beam, no bound), leaf Σ_l d_l·(Aᴹ)^l
        taking joint action d_l at level l, with each slave's criterion continued past the tree: what the
        guard compares.

        After the tree's last node n_L, every leaf is continued through the cycles n_L .. n_L + G − 1 (G =
        ``guard_cycles``, cut at the mission's end) by the incumbent's joint action of each of those nodes
        (``Mission.incumbent_joint``), from the masters' poses the leaf left them in, and every slave's
        criterion of those cycles is added to its tree criterion.  A turn costs a slave little within the
        tree's cycles but moves the masters for long after; the continuation prices what the leaf leaves
        behind against what the incumbent leaves behind (the incumbent leaf continued is the incumbent
        itself).  The cost (second value) stays the tree's.

        Returns:
            The criterion of every slave summed over the tree's cycles and the continuation's, (S, L) (the
            tree's alone with ``guard_cycles`` 0); every leaf's cost as ``decide`` scores it (the criterion
            summed over slaves and the tree's cycles, the criterion of ``TreeSearch.scored``: with the soft
            window plus the weighted window excess), (L,); every leaf's first joint action, (L,); every
            leaf's violation as ``scored`` orders it (the hard window: metres outside the window summed over
            pairs and cycles; soft: 0), (L,).
        """
        mission = self.referenced(mission, step, information)
        tree = self.tree(DecisionNode(mission, step, x_m, y_m, heading_rad, information))
        per_slave, total, roots, last, seqs, levels, violation = tree
        node = step + sum(self.level_cycles(mission.steps - step))
        end = min(mission.steps, node + self.options.guard_cycles)
        if node >= end:
            return per_slave, total, roots, violation
        continued = per_slave + self.continuation(mission, node, end, last, seqs, levels.end_poses)
        return continued, total, roots, violation

    def continuation(
        self,
        mission: Mission,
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
            summed = summed + self.criterion_value(j)
        return summed[:, grid]


def guarded_leaf(
    per_slave: np.ndarray,
    total: np.ndarray,
    roots: np.ndarray,
    incumbent: int,
    violation: np.ndarray | None = None,
) -> int:
    """The guarded choice among the leaves of ``GuardedSearch.leaf_costs``: of the leaves whose criterion
    c_s ≤ c_s^inc for every slave s (the incumbent leaf's; a Pareto improvement on it, the incumbent
    itself included), the cheapest by ``total``.  Ties: the lowest first joint action, then the lowest leaf.

    With the hard window (``violation`` (L,), metres) the window comes first: only the leaves of least
    violation are candidates; when the incumbent is one of them the guard applies among them, else (the
    incumbent leaves the window where another leaf does less) the cheapest of them is taken unguarded.
    """
    floor = per_slave[:, incumbent : incumbent + 1]
    allowed = (per_slave <= floor + 1e-12 * np.abs(floor)).all(axis=0)
    allowed[incumbent] = True
    if violation is not None:
        least = violation == violation.min()
        allowed = (allowed & least) if least[incumbent] else least
    cost = np.where(allowed, total, np.inf)
    cheapest = np.flatnonzero(cost == cost.min())
    return int(cheapest[roots[cheapest] == roots[cheapest].min()].min())
