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

with the range window [r_min, r_fit] of eq. (18) kept as ``window`` says: ``"feasible"`` (the default)
takes, among the sequences that keep every master–slave range inside over the look-ahead, the best one,
and where none does, the best by the criterion alone (plus ``infeasible_penalty`` × the metres outside);
``"hard"`` always puts the metres outside first (lexicographically); ``"soft"`` adds ``penalty`` × those
metres to the criterion (so that an infeasible geometry still points back to the window).  It executes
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

The package, one concern a module: ``options`` (``[planner.fim]``, ``FimOptions``), ``mission`` (what a
mission's decisions share, the masters' own sequences level by level, the range information),
``search`` (the tree: exhaustive, beam, branch and bound), ``guard`` (the closed loop's guarded choice),
``planner`` (``FimPlanner``: the mission loop, the open-loop plan in ``agents.planning.plan_cache``); the
channel's delivery model is ``channel.acoustic.delivery``.
"""

from __future__ import annotations

from agents.planning.fim.guard import GuardedSearch, guarded_leaf
from agents.planning.fim.mission import Mission
from agents.planning.fim.options import CRITERIA, GUARD_CYCLES, Criterion, FimOptions
from agents.planning.fim.planner import FimPlanner
from agents.planning.fim.search import TreeSearch
from channel.acoustic.delivery import delivery_probability

__all__ = [
    "CRITERIA",
    "GUARD_CYCLES",
    "Criterion",
    "FimOptions",
    "FimPlanner",
    "GuardedSearch",
    "Mission",
    "TreeSearch",
    "delivery_probability",
    "guarded_leaf",
]
