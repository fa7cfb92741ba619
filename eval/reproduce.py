"""``cenav reproduce``: train on the paper scenario, evaluate every method, write Table 3, Figs. 6–14, a report.

Two trainings, batched over the training seeds:

* the default variant (``--variant phase-window``) — what reaches the accuracy goal, see ``VARIANTS``;
* ``table2`` — the paper's method read literally (Table 2 state, whole-trajectory elite,
  μ₁ = max(0.05, 0.4·0.99^m)), for comparison (skipped with ``--no-compare``), capped at
  ``COMPARE_MAX_ITERATIONS``: its η rarely settles (most seeds would run to the 2000-iteration cap), and
  the comparison is what it reaches in a bounded time, not the quick start's cost.

The evaluated policy is the best converged run of the default variant (lowest greedy cost, distance cost
0 first).  Every method runs over the same noise seeds (common random numbers).
"""

from __future__ import annotations

import math
import platform
import resource
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.methods import reproduce_methods
from eval.scenario import Scenario, with_override
from eval.training_runs import (
    DEFAULT_VARIANT,
    VARIANTS,
    apply_variant,
    choose_run,
    train_variant,
    variant_by_name,
)

METHODS = reproduce_methods()  # dr, ce, straight, zigzag, random
COMPARE_MAX_ITERATIONS = 300  # the table2 reference's iterations at most (``--max-iterations`` caps both)


def reference_scenario(base: Scenario, capped: bool = True) -> Scenario:
    """The ``table2`` reference's scenario: ``base`` read literally, its iterations capped at
    ``COMPARE_MAX_ITERATIONS`` (``capped=False``: as ``base`` says, e.g. a ``--max-iterations`` given)."""
    scenario = apply_variant(base, VARIANTS["table2"])
    if not capped or scenario.training.max_iterations <= COMPARE_MAX_ITERATIONS:
        return scenario
    return with_override(scenario, "training.max_iterations", COMPARE_MAX_ITERATIONS)


@dataclass
class Stage:
    """Wall time of each stage, for the report."""

    seconds: dict[str, float] = field(default_factory=dict)

    def timed(self, name: str, fn: Callable[[], Any]) -> Any:
        """Run ``fn`` and record its wall time under ``name``."""
        start = time.perf_counter()
        out = fn()
        self.seconds[name] = time.perf_counter() - start
        return out


def peak_memory_mib() -> dict[str, float]:
    """Peak resident memory of this process and of its (finished) children, MiB."""
    self_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"this_process": self_kib / 1024.0, "largest_child": child_kib / 1024.0}


def ship_policy(training_dir: Path, summary: Mapping[str, Any], run: int, dest: Path, stem: str) -> Path:
    """Copy run ``run``'s export to ``dest/<stem>.npz`` and write its own single-run ``dest/<stem>.pt``."""
    from training.checkpoint import load_checkpoint, save_checkpoint, single_run_state

    src = Path(summary["runs"][run]["directory"]) / "policy.npz"
    shutil.copyfile(src, dest / f"{stem}.npz")
    payload = load_checkpoint(training_dir / "policy.pt")
    config = dict(payload["config"])
    config["seeds"] = [config["seeds"][run]]
    save_checkpoint(dest / f"{stem}.pt", single_run_state(payload["trainer"], run), config)
    return dest / f"{stem}.pt"


def mission_errors(scenario: Scenario, policy: Path, seeds: Sequence[int]) -> tuple[dict[str, np.ndarray], Any]:
    """Per-node errors (seeds, S, N) of the cooperative run and of its dead reckoning; the first run's records."""
    from eval.methods import make_method
    from eval.metrics import by_agent, position_errors_m
    from eval.mission import run_inproc

    method = make_method("ce", scenario, policy)
    ce, dr, first = [], [], None
    for seed in seeds:
        result = run_inproc(scenario, method, seed)
        first = first or result
        groups = by_agent(result.records)
        ce.append([position_errors_m(groups[s.name]) for s in scenario.slaves])
        dr.append([position_errors_m(groups[s.name], "dr_m") for s in scenario.slaves])
    return {"ce": np.array(ce), "dr": np.array(dr)}, first


def reproduce(
    out: Path,
    *,
    seeds: int = 30,
    train_seeds: int = 3,
    variant: str = DEFAULT_VARIANT,
    compare: bool = True,
    jobs: int | None = None,
    device: str = "cpu",
    progress: bool = True,
    scenario_name: str = "paper",
    max_iterations: int | None = None,
) -> dict[str, Any]:
    """Run the whole reproduction into ``out``; return the metrics.json content."""
    from agents.planning.planners import planning_problem
    from agents.planning.policy import load_policy, policy_rollout, state_spec
    from eval.figures import FigureData, fig_methods, write_figures
    from eval.montecarlo import evaluate, seed_list, write_eval_outputs, write_metrics_json
    from eval.ocean_plots import plot_sound_speed
    from eval.ocean_summary import SOUND_SPEED_FIGURE, depth_series, has_profile
    from eval.reproduce_report import write_report, write_table3
    from eval.scenario import check_training_fits, load_scenario

    start = time.perf_counter()
    stages = Stage()
    chosen_variant = variant_by_name(variant)
    base = load_scenario(scenario_name)
    if max_iterations is not None:
        base = with_override(base, "training.max_iterations", max_iterations)
    trained = apply_variant(base, chosen_variant)
    check_training_fits(trained, train_seeds)  # before any work: seeds are trained batched, in one process
    out.mkdir(parents=True, exist_ok=True)
    train_list = [base.seed + i for i in range(train_seeds)]
    main = stages.timed(
        f"train {chosen_variant.name}",
        lambda: train_variant(trained, train_list, out / "training", device, progress, f"train {chosen_variant.name}"),
    )
    run = choose_run(main["runs"])
    policy = ship_policy(out / "training", main, run, out, "policy")
    reference: dict[str, Any] | None = None
    ref_policy: Path | None = None
    ref_scenario = base
    if compare and chosen_variant.name != "table2":
        ref_scenario = reference_scenario(base, capped=max_iterations is None)
        reference = stages.timed(
            "train table2",
            lambda: train_variant(ref_scenario, train_list, out / "training_table2", device, progress, "train table2"),
        )
        ref_policy = ship_policy(out / "training_table2", reference, choose_run(reference["runs"]), out, "policy_table2")
    noise_seeds = seed_list(base, seeds)
    metrics = stages.timed("evaluate", lambda: evaluate(base, list(METHODS), noise_seeds, policy, jobs, progress))
    if ref_policy is not None:
        ref = stages.timed("evaluate table2", lambda: evaluate(base, ["ce"], noise_seeds, ref_policy, jobs, progress))
        metrics["methods"]["ce_table2"] = ref["methods"]["ce"]
    errors, first = stages.timed("error curves", lambda: mission_errors(base, policy, noise_seeds))
    problem = planning_problem(base.mission, base.masters, base.slaves, base.mdp)
    loaded = load_policy(policy)
    trace = policy_rollout(problem, loaded)
    data = FigureData(
        histories=main["histories"],
        chosen_seed=main["runs"][run]["seed"],
        problem=problem,
        spec=loaded.spec,
        trace=trace,
        records=first.records,
        record_seed=first.seed,
        errors_m=errors,
        slave_names=[s.name for s in base.slaves],
        master_names=[m.name for m in base.masters],
        depths=depth_series(base),
    )
    figures = stages.timed("figures", lambda: write_figures(data, out / "figures"))
    figures["methods"] = fig_methods(metrics, out / "figures" / "methods.png")
    if has_profile(base):
        figures["sound_speed"] = plot_sound_speed(base, out / "figures" / SOUND_SPEED_FIGURE)
    metrics["reproduce"] = {
        "variant": {
            "name": chosen_variant.name,
            "summary": chosen_variant.summary,
            "overrides": dict(chosen_variant.overrides),
        },
        "training": _training_block(main, run),
        "reference_table2": _training_block(reference, choose_run(reference["runs"])) if reference else None,
        "reference_max_iterations": ref_scenario.training.max_iterations if reference else None,
        "greedy_plan_check": bool(np.array_equal(trace.plan, main["greedy_plans"][:, run])),
        "spec": state_spec(trained.mdp, len(base.masters), len(base.slaves), base.mission.steps).to_dict(),
        "stage_seconds": stages.seconds,
        "total_seconds": time.perf_counter() - start,
        "peak_memory_mib": peak_memory_mib(),
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "command": {
            "seeds": seeds,
            "train_seeds": train_seeds,
            "variant": variant,
            "compare": compare,
            "device": device,
            "jobs": jobs,
        },
    }
    write_eval_outputs(metrics, out)
    write_table3(metrics, out / "table3.md")
    write_report(metrics, figures, out, base)
    metrics["reproduce"]["total_seconds"] = time.perf_counter() - start
    write_metrics_json(metrics, out)
    return metrics


def _training_block(summary: Mapping[str, Any] | None, run: int) -> dict[str, Any] | None:
    if summary is None:
        return None
    runs = summary["runs"]
    ok = [r["converged"] and r["greedy_distance_cost"] == 0 for r in runs]
    return {
        "runs": runs,
        "evaluated_seed": runs[run]["seed"],
        "converged_with_zero_distance_cost": int(sum(ok)),
        "iterations": summary["iterations"],
        "seconds": summary["seconds"],
        "mean_iteration_ms": 1e3 * summary["seconds"] / max(summary["iterations"], 1),
        "config": {"training": summary["training"], "cost": summary["cost"], "spec": summary["spec"]},
        "finite_eta": all(math.isfinite(r["final_eta"]) for r in runs),
    }
