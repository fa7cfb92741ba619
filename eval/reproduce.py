"""``cenav reproduce``: train on the paper scenario, evaluate every method, write Table 3, Figs. 6–14, a report.

Two trainings, batched over the training seeds:

* the default variant (``--variant phase-window``) — what reaches the accuracy goal, see ``VARIANTS``;
* ``table2`` — the paper's method read literally (Table 2 state, whole-trajectory elite,
  μ₁ = max(0.05, 0.4·0.99^m)), for comparison (skipped with ``--no-compare``), capped at
  ``COMPARE_MAX_ITERATIONS``: its η rarely settles (most seeds would run to the 2000-iteration cap), and
  the comparison is what it reaches in a bounded time, not the quick start's cost.

The evaluated policy is the best converged run of the default variant (lowest greedy cost, distance cost
0 first).  Every method runs over the same noise seeds (common random numbers).  The trainings run in a
process of their own, the evaluations on a pool, at once where they can (``eval.reproduce_tasks``); this
process imports neither torch nor numba.
"""

from __future__ import annotations

import math
import platform
import resource
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.methods import reproduce_methods
from eval.reproduce_tasks import Overlap, TrainingTask, compile_ahead
from eval.scenario import Scenario, with_override
from eval.training_runs import (  # choose_run and train_variant: also read from here (eval.generalisation)
    DEFAULT_VARIANT,
    VARIANTS,
    apply_variant,
    choose_run,
    train_variant,
    variant_by_name,
)

__all__ = ["DEFAULT_VARIANT", "METHODS", "apply_variant", "choose_run", "reproduce", "train_variant", "variant_by_name"]

METHODS = reproduce_methods()  # dr, ce, straight, zigzag, random
COMPARE_MAX_ITERATIONS = 300  # the table2 reference's iterations at most (``--max-iterations`` caps both)


def reference_scenario(base: Scenario, capped: bool = True) -> Scenario:
    """The ``table2`` reference's scenario: ``base`` read literally, its iterations capped at
    ``COMPARE_MAX_ITERATIONS`` (``capped=False``: as ``base`` says, e.g. a ``--max-iterations`` given)."""
    scenario = apply_variant(base, VARIANTS["table2"])
    if not capped or scenario.training.max_iterations <= COMPARE_MAX_ITERATIONS:
        return scenario
    return with_override(scenario, "training.max_iterations", COMPARE_MAX_ITERATIONS)


def peak_memory_mib() -> dict[str, float]:
    """Peak resident memory of this process and of its largest (finished) child, MiB."""
    self_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"this_process": self_kib / 1024.0, "largest_child": child_kib / 1024.0}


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
    threads: int | None = None,
) -> dict[str, Any]:
    """Run the whole reproduction into ``out``; return the metrics.json content.

    The tasks overlap on the cores (``eval.reproduce_tasks``); the results are those of a serial run.
    """
    from eval.montecarlo import seed_list, summarize
    from eval.scenario import check_training_fits, load_scenario

    start = time.perf_counter()
    chosen_variant = variant_by_name(variant)
    base = load_scenario(scenario_name)
    if max_iterations is not None:
        base = with_override(base, "training.max_iterations", max_iterations)
    trained = apply_variant(base, chosen_variant)
    check_training_fits(trained, train_seeds)  # before any work: seeds are trained batched, in one process
    out.mkdir(parents=True, exist_ok=True)
    train_list = tuple(base.seed + i for i in range(train_seeds))
    main_task = TrainingTask(trained, train_list, out / "training", out, "policy", f"train {chosen_variant.name}")
    ref_task: TrainingTask | None = None
    ref_scenario = base
    if compare and chosen_variant.name != "table2":
        ref_scenario = reference_scenario(base, capped=max_iterations is None)
        ref_task = TrainingTask(ref_scenario, train_list, out / "training_table2", out, "policy_table2", "train table2")
    noise_seeds = seed_list(base, seeds)
    main, reference, per_seed, stage_seconds = _run_tasks(
        base, main_task, ref_task, noise_seeds, RunOptions(jobs, device, progress, threads)
    )
    metrics = summarize(base, list(METHODS), per_seed["main"])
    if reference is not None:
        metrics["methods"]["ce_table2"] = summarize(base, ["ce"], per_seed["table2"])["methods"]["ce"]
    run = int(main["chosen_run"])
    extras = {
        "reference_table2": _training_block(reference, int(reference["chosen_run"])) if reference else None,
        "reference_max_iterations": ref_scenario.training.max_iterations if reference else None,
        "command": {"seeds": seeds, "train_seeds": train_seeds, "variant": variant, "compare": compare,
                    "device": device, "jobs": jobs},
    }  # fmt: skip
    _write_outputs(out, base, trained, chosen_variant, main, run, metrics, stage_seconds, extras, start)
    return metrics


@dataclass(frozen=True)
class RunOptions:
    """How the tasks run: evaluation workers (``None``: one per core), torch device and CPU threads, bars."""

    jobs: int | None
    device: str
    progress: bool
    threads: int | None


def _run_tasks(
    base: Scenario,
    main_task: TrainingTask,
    ref_task: TrainingTask | None,
    noise_seeds: Sequence[int],
    options: RunOptions,
) -> tuple[dict[str, Any], dict[str, Any] | None, dict[str, dict[int, Any]], dict[str, float]]:
    """Compile, train, ship and evaluate (``eval.reproduce_tasks.Overlap``); Ctrl-C stops every process.

    Returns:
        The main training's summary, the reference's (or ``None``), per-seed results by label (``main``:
        every method of ``METHODS``, ``table2``: ``ce`` with the reference's policy) and the stage times.
    """
    from eval.executor import LOCAL_EXECUTOR, cores, deferred_interrupt, open_pool, open_processes
    from training.warmup import groups_for

    baselines = [m for m in METHODS if m != "ce"]
    start = time.perf_counter()
    with open_processes(1) as trainer, deferred_interrupt() as interrupted:
        try:
            compiled = options.device == "cpu" and min(options.jobs or cores(), cores()) >= 2
            groups = groups_for([t.scenario.cost for t in (main_task, ref_task) if t is not None])
            seconds = {"compile kernels": compile_ahead(groups, interrupted, trainer)} if compiled else {}
        except BaseException:
            trainer.stop()
            raise
        with open_pool(LOCAL_EXECUTOR, options.jobs, len(noise_seeds)) as pool:
            work = Overlap(pool, trainer, interrupted, options.progress, seconds, start)
            try:
                main_future = work.train(main_task, options.device, options.progress, options.threads)
                ref_future = work.train(ref_task, options.device, options.progress, options.threads) if ref_task else None
                work.evaluate("main", base, baselines, noise_seeds, None)
                main = work.result(main_future, main_task.desc)
                work.evaluate("main", base, ["ce"], noise_seeds, Path(main["policy"]))
                reference = work.result(ref_future, "train table2") if ref_future is not None else None
                if reference is not None:
                    work.evaluate("table2", base, ["ce"], noise_seeds, Path(reference["policy"]))
                per_seed = work.evaluations()
            except BaseException:  # Ctrl-C, or a task that failed: end every process now, not after the queue
                work.stop()
                raise
    return main, reference, per_seed, work.seconds


def _write_outputs(
    out: Path,
    base: Scenario,
    trained: Scenario,
    chosen_variant: Any,
    main: Mapping[str, Any],
    run: int,
    metrics: dict[str, Any],
    stage_seconds: dict[str, float],
    extras: Mapping[str, Any],
    start: float,
) -> None:
    """The error curves, the figures, metrics.json/md, table3.md and report.md (in this process)."""
    from agents.planning.planners import planning_problem
    from agents.planning.policy import load_policy, policy_rollout, state_spec
    from eval.figures import FigureData, fig_methods, write_figures
    from eval.montecarlo import write_eval_outputs, write_metrics_json
    from eval.ocean_plots import plot_sound_speed
    from eval.ocean_summary import SOUND_SPEED_FIGURE, depth_series, has_profile
    from eval.reproduce_report import write_report, write_table3

    policy = out / "policy.pt"
    noise_seeds = metrics["seeds"]
    errors, first = mission_errors(base, policy, noise_seeds)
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
    figures = write_figures(data, out / "figures")
    figures["methods"] = fig_methods(metrics, out / "figures" / "methods.png")
    if has_profile(base):
        figures["sound_speed"] = plot_sound_speed(base, out / "figures" / SOUND_SPEED_FIGURE)
    stage_seconds = {**stage_seconds, "figures": time.perf_counter() - start}
    metrics["reproduce"] = {
        "variant": {
            "name": chosen_variant.name,
            "summary": chosen_variant.summary,
            "overrides": dict(chosen_variant.overrides),
        },
        "training": _training_block(main, run),
        "reference_table2": extras["reference_table2"],
        "reference_max_iterations": extras["reference_max_iterations"],
        "greedy_plan_check": bool(np.array_equal(trace.plan, main["greedy_plans"][:, run])),
        "spec": state_spec(trained.mdp, len(base.masters), len(base.slaves), base.mission.steps).to_dict(),
        "stage_seconds": stage_seconds,
        "total_seconds": time.perf_counter() - start,
        "peak_memory_mib": peak_memory_mib(),
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "command": dict(extras["command"]),
    }
    write_eval_outputs(metrics, out)
    write_table3(metrics, out / "table3.md")
    write_report(metrics, figures, out, base)
    metrics["reproduce"]["total_seconds"] = time.perf_counter() - start
    write_metrics_json(metrics, out)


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
