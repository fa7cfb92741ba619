"""Whether a plan keeps every master–slave range in the window [r_min, r_fit], and the training's verdict.

A plan is feasible when no (slant) range at nodes 1..N leaves [``cost.r_min_m``, ``cost.r_fit_m``] by more than
``cost.window_tolerance_m``.  The verdict of a trained greedy policy has three outcomes:

* ``feasible``;
* ``short``: infeasible while a baseline plan (``straight``, ``zigzag``, ``random``) is feasible on the same
  scenario, so training fell short (by the largest violation it left);
* ``impossible``: infeasible, and so is every baseline tried; the reason says why when the scenario shows
  it (masters slower than the slaves cannot keep up with them).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.planning.planners import (
    PlanningProblem,
    RandomPlanner,
    StraightPlanner,
    ZigzagPlanner,
    master_tracks_m,
    window_excess_m,
)
from training.config import CostConfig
from training.cost import depth_offsets_m, slant_ranges_m

ROUNDING_M = 1e-6
"""Excursions up to a micrometre beyond the tolerance are rounding (the trainer's rollout and this one
compute the tracks in different orders), not violations."""
BASELINES = {"straight": StraightPlanner, "zigzag": ZigzagPlanner, "random": RandomPlanner}
"""The plans a verdict tries besides the trained one (``random`` with generator seed 0)."""


def window_violation_m(problem: PlanningProblem, plan: np.ndarray, cost: CostConfig) -> np.ndarray:
    """How far each master–slave range leaves [r_min, r_fit] at nodes 1..N under ``plan``, shape (N, M, S), m."""
    masters, _ = master_tracks_m(problem, np.asarray(plan, dtype=np.int64))
    offsets = masters[:, None, 1:, :] - problem.slave_nodes_m[None, :, 1:, :]  # (M, S, N, 2)
    ranges = np.hypot(offsets[..., 0], offsets[..., 1]).transpose(2, 0, 1)
    depth = depth_offsets_m(problem)
    ranges = slant_ranges_m(ranges, None if depth is None else depth[1:])  # slant between depths
    return window_excess_m(ranges, (cost.r_min_m, cost.r_fit_m))


def plan_feasibility(problem: PlanningProblem, plan: np.ndarray, cost: CostConfig) -> dict[str, Any]:
    """The largest violation (m), the pair-steps outside the window (beyond the tolerance) and the verdict."""
    violation = window_violation_m(problem, plan, cost)
    outside = violation > cost.window_tolerance_m + ROUNDING_M
    return {
        "largest_violation_m": float(violation.max()) if violation.size else 0.0,
        "pair_steps_outside": int(outside.sum()),
        "pair_steps": int(violation.size),
        "feasible": not bool(outside.any()),
    }


def baseline_feasibility(problem: PlanningProblem, cost: CostConfig) -> dict[str, dict[str, Any]]:
    """``plan_feasibility`` of every baseline plan on ``problem``."""
    out = {}
    for name, planner in BASELINES.items():
        plan = planner().plan(problem, np.random.default_rng(0))
        out[name] = plan_feasibility(problem, plan, cost)
    return out


def _why_impossible(problem: PlanningProblem, cost: CostConfig) -> str:
    master = float(np.max(problem.master_speeds_mps))
    steps = np.diff(problem.slave_nodes_m, axis=1)
    slave = float(np.mean(np.hypot(steps[..., 0], steps[..., 1]))) / problem.dt_s
    if master < slave:
        return (
            f"the masters ({master:g} m/s at most) are slower than the slaves ({slave:.3g} m/s on average) "
            "and cannot keep up with them"
        )
    return f"no plan tried keeps every master-slave range within [{cost.r_min_m:g}, {cost.r_fit_m:g}] m"


def feasibility_verdict(
    problem: PlanningProblem,
    plan: np.ndarray,
    cost: CostConfig,
    baselines: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """The verdict of a trained plan: its ``plan_feasibility``, ``outcome``, the feasible baselines and a
    one-sentence ``message``."""
    mine = plan_feasibility(problem, plan, cost)
    tried = dict(baselines) if baselines is not None else baseline_feasibility(problem, cost)
    feasible = [name for name, b in tried.items() if b["feasible"]]
    window = f"[{cost.r_min_m:g}, {cost.r_fit_m:g}] m"
    if mine["feasible"]:
        outcome, message = "feasible", f"every master-slave range stays within {window}"
    elif feasible:
        outcome = "short"
        message = (
            f"training fell short: the greedy policy leaves {window} by up to {mine['largest_violation_m']:.3g} m "
            f"on {mine['pair_steps_outside']} of {mine['pair_steps']} pair-steps while {', '.join(feasible)} "
            "is feasible; train longer (--max-iterations), on another seed, or allow cost.window_tolerance_m"
        )
    else:
        outcome = "impossible"
        message = (
            f"no plan tried is feasible: {_why_impossible(problem, cost)} (the greedy policy leaves {window} "
            f"by up to {mine['largest_violation_m']:.3g} m on {mine['pair_steps_outside']} of "
            f"{mine['pair_steps']} pair-steps)"
        )
    return {
        **mine,
        "tolerance_m": cost.window_tolerance_m,
        "outcome": outcome,
        "feasible_baselines": feasible,
        "message": message,
    }
