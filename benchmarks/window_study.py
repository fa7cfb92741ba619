"""``planner.fim.window``: the soft penalty, the hard window and the feasible window on embedded scenarios.

For every scenario: each method's open-loop plan (root seed of the scenario) and the master–slave ranges
it leaves outside [r_min, r_fit] (pairs × cycles outside, metres outside summed, the largest range), and
the slaves' average error over common noise seeds: each window − soft and − the best baseline on the fleet
mean (paired 95 % bootstrap intervals).

    python benchmarks/window_study.py --seeds 30 paper one-master six-slaves
    python benchmarks/window_study.py --seeds 10 --windows soft,feasible wide-start lawnmower
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from eval.generalisation import plan_window
from eval.mission import agent_mission
from eval.montecarlo import evaluate, seed_list
from eval.scenario import Scenario, load_scenario, with_override
from eval.stats import paired_difference_ci

BASELINES = ("zigzag", "straight", "random")


def plan_violation(scenario: Scenario, method: str) -> dict[str, float]:
    """The ranges of ``method``'s open-loop plan outside the window: count, metres summed, largest range
    (``eval.generalisation.plan_window``, the one place that measures a plan's window)."""
    window = plan_window(scenario, method)
    return {"outside": window["outside"], "metres": window["outside_m"], "max_range_m": window["max_range_m"]}


def fleet(metrics: dict[str, Any], method: str) -> tuple[np.ndarray, np.ndarray, int]:
    """Per seed: the fleet mean and the worst slave of the average error, and the lost tracks."""
    per = metrics["methods"][method]["per_seed"]
    errors = np.array([per[s]["avg_error_m"] for s in sorted(per)])  # (S, seeds)
    lost = metrics["methods"][method]["lost_tracks"]
    return errors.mean(axis=0), errors.max(axis=0), int(sum(lost.values()) if isinstance(lost, dict) else lost)


WINDOWS = ("soft", "hard", "feasible")


def study(name: str, seeds: int, windows: tuple[str, ...] = WINDOWS) -> dict[str, Any]:
    """One scenario: every window's plan violation, fleet mean, lost tracks, and each window minus soft and
    minus the best baseline (paired 95 % intervals over common seeds)."""
    base = load_scenario(name)
    seed_ids = seed_list(base, seeds)
    variants = {w: with_override(base, "planner.fim.window", w) for w in windows}
    baselines = evaluate(base, list(BASELINES), seed_ids, progress=False)
    row: dict[str, Any] = {"scenario": name, "seeds": seeds, "window_m": agent_mission(base).range_window_m}
    row["violation"] = {f"fim-{w}": plan_violation(v, "fim") for w, v in variants.items()}
    row["violation"].update({b: plan_violation(base, b) for b in BASELINES})
    runs = {f"fim-{w}": fleet(evaluate(v, ["fim"], seed_ids, progress=False), "fim") for w, v in variants.items()}
    runs.update({b: fleet(baselines, b) for b in BASELINES})
    best = min(BASELINES, key=lambda b: float(np.mean(runs[b][0])))
    row["fleet_mean_m"] = {k: float(v[0].mean()) for k, v in runs.items()}
    row["lost"] = {k: v[2] for k, v in runs.items()}
    row["best_baseline"] = best
    for w in windows:
        mean = runs[f"fim-{w}"][0]
        row[f"{w}_minus_best"] = paired_difference_ci(mean, runs[best][0])
        if w != "soft" and "soft" in windows:
            row[f"{w}_minus_soft"] = paired_difference_ci(mean, runs["fim-soft"][0])
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="+")
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--windows", default=",".join(WINDOWS), help="comma-separated planner.fim.window values")
    args = parser.parse_args()
    for name in args.scenarios:
        row = study(name, args.seeds, tuple(args.windows.split(",")))
        print(json.dumps(row, default=lambda v: None if isinstance(v, float) and math.isnan(v) else v), flush=True)


if __name__ == "__main__":
    main()
