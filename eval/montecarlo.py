"""Monte Carlo evaluation: every method over the same noise seeds (common random numbers), in parallel.

One task per seed runs every method on that seed, so all methods see exactly the same noise draws.
Tasks run on a spawn-context process pool (one worker per core by default) behind a progress bar.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import msgspec
from tqdm import tqdm

from eval.methods import Method, make_method
from eval.metrics import RUN_KEYS, aggregate, run_metrics
from eval.mission import run_inproc
from eval.scenario import Scenario, from_dict, to_dict

RunMetrics = dict[str, dict[str, float]]
_METHOD_CACHE: dict[tuple[str, bytes, str | None], Method] = {}


def _cached_method(name: str, scenario: Scenario, policy: Path | None) -> Method:
    """The method, built once per worker for each (name, whole scenario, policy).

    The key holds the whole scenario, not its name: a sweep evaluates variants of one scenario that may
    change a planner's parameters (e.g. ``baselines.zigzag_leg_steps``).
    """
    key = (name, msgspec.msgpack.encode(scenario), str(policy) if policy else None)
    if key not in _METHOD_CACHE:
        _METHOD_CACHE[key] = make_method(name, scenario, policy)
    return _METHOD_CACHE[key]


def evaluate_seed(
    scenario: Scenario, methods: Sequence[str], seed: int, policy: Path | None = None
) -> dict[str, RunMetrics]:
    """Run every method on one seed; return method → slave → run metrics."""
    out: dict[str, RunMetrics] = {}
    for name in methods:
        method = _cached_method(name, scenario, policy)
        result = run_inproc(scenario, method, seed)
        out[name] = run_metrics(result.records, scenario, uses_ranges=method.uses_ranges)
    return out


def _worker(
    scenario_data: dict[str, Any], methods: list[str], seed: int, policy: str | None
) -> dict[str, RunMetrics]:
    scenario = from_dict(scenario_data)
    return evaluate_seed(scenario, methods, seed, Path(policy) if policy else None)


def default_jobs(tasks: int) -> int:
    """Worker processes: one per available core, never more than the tasks."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, tasks))


def run_seeds(
    scenario: Scenario,
    methods: Sequence[str],
    seeds: Sequence[int],
    policy: Path | None = None,
    jobs: int | None = None,
    progress: bool = True,
    desc: str = "evaluate",
) -> dict[int, dict[str, RunMetrics]]:
    """Per-seed metrics of every method: seed → method → slave → run metrics."""
    for m in methods:  # fail fast, in this process, on a bad method or policy
        _cached_method(m, scenario, policy)
    jobs = jobs or default_jobs(len(seeds))
    results: dict[int, dict[str, RunMetrics]] = {}
    with tqdm(total=len(seeds), desc=desc, unit="seed", disable=not progress) as bar:
        if jobs == 1:
            for seed in seeds:
                results[seed] = evaluate_seed(scenario, methods, seed, policy)
                bar.update()
            return results
        data, pol = to_dict(scenario), str(policy) if policy else None
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(_worker, data, list(methods), s, pol): s for s in seeds}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.update()
    return results


def summarize(
    scenario: Scenario, methods: Sequence[str], per_seed: Mapping[int, Mapping[str, RunMetrics]]
) -> dict[str, Any]:
    """The metrics.json content (SPEC §3 schema) from per-seed results."""
    seeds = sorted(per_seed)
    out: dict[str, Any] = {"scenario": scenario.name, "seeds": seeds, "methods": {}}
    for m in methods:
        runs = [per_seed[s][m] for s in seeds]
        slaves = aggregate(runs)
        out["methods"][m] = {
            "slaves": slaves,
            "lost_tracks": int(sum(v["lost_tracks"] for v in slaves.values())),
            "per_seed": {sl: {k: [r[sl][k] for r in runs] for k in RUN_KEYS} for sl in slaves},
        }
    return out


def evaluate(
    scenario: Scenario,
    methods: Sequence[str],
    seeds: Sequence[int],
    policy: Path | None = None,
    jobs: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate ``methods`` over ``seeds`` and return the metrics.json content."""
    return summarize(scenario, methods, run_seeds(scenario, methods, seeds, policy, jobs, progress))


def seed_list(scenario: Scenario, count: int) -> list[int]:
    """The ``count`` Monte Carlo root seeds of a scenario: its seed, seed+1, ..."""
    return [scenario.seed + i for i in range(count)]


def _cell(entry: Mapping[str, Any], key: str) -> str:
    return f"{entry[key]:.1f} ± {entry[key + '_std']:.1f}"


def markdown_table(metrics: Mapping[str, Any], fmt: Callable[[Mapping[str, Any], str], str] = _cell) -> str:
    """A Markdown table of mean ± std per method and slave."""
    lines = [
        f"Scenario `{metrics['scenario']}`, {len(metrics['seeds'])} noise seeds (mean ± std over seeds).",
        "",
        "| method | slave | avg error (m) | max error (m) | RMS error (m) | PCRLB (m) | lost tracks |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for method, data in metrics["methods"].items():
        for slave, e in data["slaves"].items():
            lines.append(
                f"| {method} | {slave} | {fmt(e, 'avg_error_m')} | {fmt(e, 'max_error_m')} | "
                f"{fmt(e, 'rms_error_m')} | {e['pcrlb_m']:.1f} | {e['lost_tracks']}/{e['runs']} |"
            )
    return "\n".join(lines) + "\n"


def write_eval_outputs(metrics: Mapping[str, Any], out_dir: Path) -> None:
    """Write ``metrics.json`` and ``metrics.md`` into ``out_dir`` (created if missing)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / "metrics.json.tmp"
    tmp.write_text(json.dumps(metrics, indent=2, allow_nan=True) + "\n", encoding="utf-8")
    tmp.replace(out_dir / "metrics.json")
    (out_dir / "metrics.md").write_text(markdown_table(metrics), encoding="utf-8")
