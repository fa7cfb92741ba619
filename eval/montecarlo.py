"""Monte Carlo evaluation: every method over the same noise seeds (common random numbers), in parallel.

Every method runs on each seed, so all methods see exactly the same noise draws.  A task is a chunk of
seeds; tasks run on the executor of ``eval.executor`` (this machine's cores or a Dask cluster) behind a
progress bar, and the results do not depend on where they ran.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from pathlib import Path
from typing import Any

import msgspec
from tqdm import tqdm

from agents.planning.policy import export_path
from agents.registry import check_filter_name
from common.atomic import atomic_write
from common.errors import BadInput, Interrupted, RunFailed
from eval.executor import (
    HEALTH_PERIOD_S,
    LOCAL_EXECUTOR,
    POLL_S,
    ExecutorSpec,
    InlineExecutor,
    TaskPool,
    deferred_interrupt,
    open_pool,
    seed_chunks,
)
from eval.methods import Method, make_method
from eval.metrics import ENSEMBLE_HEADER, RUN_FIELDS, RUN_KEYS, aggregate, ensemble_cells, run_metrics
from eval.mission import run_inproc
from eval.results import metrics_file
from eval.scenario import Scenario, from_dict, to_dict
from eval.stats import CONFIDENCE, mean_ci, paired_difference_ci, rms_ci, verdict
from training.results import SCHEMA_VERSION, write_json

RunMetrics = dict[str, dict[str, float]]
_METHOD_CACHE: dict[tuple[str, bytes, str | None], Method] = {}


def _cached_method(name: str, scenario: Scenario, policy: Path | None) -> Method:
    """The method, built once per worker for each (name, whole scenario, policy).

    The key holds the whole scenario, not its name: a sweep evaluates variants of one scenario that may
    change a planner's parameters (e.g. ``baselines.zigzag_leg_steps``).
    """
    key = (name, msgspec.msgpack.encode(scenario), str(policy) if policy else None)
    if key not in _METHOD_CACHE:
        _METHOD_CACHE[key] = make_filtered_method(name, scenario, policy)
    return _METHOD_CACHE[key]


_FILTERED = re.compile(r"^(?P<method>[^\[\]]+)\[(?P<kind>[^\[\]]+)\]$")


def filtered_method_names(methods: Sequence[str], filters: Sequence[str]) -> list[str]:
    """``--filters``: every method once per filter, ``"straight[pf]"`` (``dr`` once: it uses no filter)."""
    names: list[str] = []
    for m in methods:
        names.extend([m] if m == "dr" else [f"{m}[{kind}]" for kind in filters])
    return names


def parse_filters(text: str) -> list[str]:
    """``"ekf,pf"`` → ``["ekf", "pf"]``: known filter names, no empties or repeats (``BadInput``)."""
    kinds = [k.strip() for k in text.split(",")]
    if any(not k for k in kinds) or len(set(kinds)) != len(kinds):
        raise BadInput(f"--filters {text!r}: expected distinct comma-separated filter names")
    for kind in kinds:
        try:
            check_filter_name(kind)
        except BadInput as exc:
            raise BadInput(f"--filters: {exc}") from None
    return kinds


def make_filtered_method(name: str, scenario: Scenario, policy: Path | None = None) -> Method:
    """The method ``name``; ``"METHOD[KIND]"`` is METHOD with the slaves running filter KIND.

    Raises:
        BadInput: an unknown method or filter name.
    """
    match = _FILTERED.match(name)
    if match is None:
        return make_method(name, scenario, policy)
    check_filter_name(match["kind"])
    base = make_method(match["method"], scenario, policy)
    return dataclasses.replace(base, name=name, filter_kind=match["kind"])


def evaluate_seed(
    scenario: Scenario, methods: Sequence[str], seed: int, policy: Path | None = None
) -> dict[str, RunMetrics]:
    """Run every method on one seed; return method → slave → run metrics."""
    out: dict[str, RunMetrics] = {}
    for name in methods:
        method = _cached_method(name, scenario, policy)
        result = run_inproc(scenario, method, seed)
        out[name] = run_metrics(result.records, scenario, method.uses_ranges, result.deliveries)
    return out


PolicyFile = tuple[str, bytes | None]
"""A ``--policy`` as a task carries it: its path, and for a remote worker its export's bytes."""


def _policy_file(policy: Path | None, remote: bool) -> PolicyFile | None:
    if policy is None:
        return None
    return (str(policy), export_path(policy).read_bytes() if remote else None)


def _worker_policy(policy: PolicyFile | None) -> Path | None:
    """The policy path a worker reads: the given path, or a copy of the shipped bytes (keyed by content)."""
    if policy is None:
        return None
    path, blob = policy
    if blob is None:
        return Path(path)
    copy = Path(tempfile.gettempdir()) / "cenav-policies" / f"{hashlib.sha256(blob).hexdigest()}.npz"
    if not copy.is_file():
        atomic_write(copy, blob)
    return copy


def _worker(
    scenario_data: dict[str, Any], methods: list[str], seeds: list[int], policy: PolicyFile | None
) -> dict[int, dict[str, RunMetrics]]:
    """One task: every method on every seed of a chunk."""
    scenario, path = from_dict(scenario_data), _worker_policy(policy)
    return {seed: evaluate_seed(scenario, methods, seed, path) for seed in seeds}


def run_seeds(
    scenario: Scenario,
    methods: Sequence[str],
    seeds: Sequence[int],
    policy: Path | None = None,
    jobs: int | None = None,
    progress: bool = True,
    desc: str = "evaluate",
    executor: ExecutorSpec | TaskPool = LOCAL_EXECUTOR,
) -> dict[int, dict[str, RunMetrics]]:
    """Per-seed metrics of every method: seed → method → slave → run metrics.

    The progress bar advances per seed.  On Ctrl-C every task stops at once and ``Interrupted`` carries the
    seeds that finished (seed → method → slave → run metrics, in seed order).

    Args:
        scenario: The scenario.
        methods: Method names.
        seeds: Noise seeds.
        policy: Trained policy for ``ce``.
        jobs: Local worker processes (default: one per core).
        progress: Show a progress bar.
        desc: The bar's label.
        executor: Where the tasks run (``eval.executor``): a spec to open, or an already open pool (a sweep
            runs every point on one pool).

    Raises:
        Interrupted: Ctrl-C; ``partial`` holds the finished seeds.
    """
    for m in methods:  # fail fast, in this process, on a bad method or policy
        _cached_method(m, scenario, policy)
    if isinstance(executor, ExecutorSpec):
        with open_pool(executor, jobs, len(seeds)) as pool:
            return run_seeds(scenario, methods, seeds, policy, jobs, progress, desc, pool)
    results: dict[int, dict[str, RunMetrics]] = {}
    data, pol = to_dict(scenario), _policy_file(policy, executor.remote)
    inline = isinstance(executor.executor, InlineExecutor)  # Ctrl-C may land anywhere: no executor lock is held
    try:
        with (
            tqdm(total=len(seeds), desc=desc, unit="seed", disable=not progress) as bar,
            deferred_interrupt(enabled=not inline) as interrupted,
        ):

            def take(future: Future[dict[int, dict[str, RunMetrics]]]) -> None:
                done = future.result()
                results.update(done)
                bar.update(len(done))

            pending = set()
            for chunk in seed_chunks(seeds):
                future = executor.executor.submit(_worker, data, list(methods), chunk, pol)
                take(future) if future.done() else pending.add(future)
                interrupted.check()
            last_check = time.monotonic()
            while pending:
                finished, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                interrupted.check()
                for future in finished:
                    take(future)
                now = time.monotonic()
                if finished:
                    last_check = now
                elif now - last_check >= HEALTH_PERIOD_S:
                    last_check = now
                    if (why := executor.health()) is not None:
                        raise RunFailed(f"{why}; {len(results)} of {len(seeds)} seeds finished")
    except KeyboardInterrupt:  # Ctrl-C: stop every task now, keep the seeds that finished
        executor.stop()
        raise Interrupted({seed: results[seed] for seed in seeds if seed in results}) from None
    except RunFailed:
        executor.stop()
        raise
    return {seed: results[seed] for seed in seeds}


ERROR_KEYS = ("avg_error_m", "max_error_m", "rms_error_m")


def summarize(
    scenario: Scenario, methods: Sequence[str], per_seed: Mapping[int, Mapping[str, RunMetrics]]
) -> dict[str, Any]:
    """The metrics.json content (``eval.results.MetricsFile``) from per-seed results.

    Every mean gets its 95 % bootstrap interval (``_ci95``); every pair of methods its paired difference
    per slave and error metric (``comparisons``).
    """
    seeds = sorted(per_seed)
    out: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "scenario": scenario.name,
        "seeds": seeds,
        "confidence": CONFIDENCE,
        "methods": {},
    }
    for m in methods:
        runs = [per_seed[s][m] for s in seeds]
        slaves = aggregate(runs)
        lists = {sl: {k: [r[sl][k] for r in runs] for k in RUN_FIELDS} for sl in slaves}
        for sl, entry in slaves.items():
            entry.update({f"{k}_ci95": list(mean_ci(lists[sl][k])) for k in RUN_KEYS})
            entry["rmse_m_ci95"] = list(rms_ci([v**2 for v in lists[sl]["rms_error_m"]]))
        out["methods"][m] = {
            "slaves": slaves,
            "lost_tracks": int(sum(v["lost_tracks"] for v in slaves.values())),
            "per_seed": lists,
        }
    out["comparisons"] = comparisons(out["methods"])
    return out


def comparisons(methods: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Paired differences a − b of every pair of methods (in order), per slave and error metric."""
    out = []
    names = list(methods)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            for slave in methods[a]["per_seed"]:
                for key in ERROR_KEYS:
                    xa, xb = methods[a]["per_seed"][slave][key], methods[b]["per_seed"][slave][key]
                    mean, low, high = paired_difference_ci(xa, xb)
                    out.append(
                        {"a": a, "b": b, "slave": slave, "metric": key, "mean_difference_m": mean,
                         "ci95_m": [low, high], "verdict": verdict(low, high)}
                    )  # fmt: skip
    return out


def evaluate(
    scenario: Scenario,
    methods: Sequence[str],
    seeds: Sequence[int],
    policy: Path | None = None,
    jobs: int | None = None,
    progress: bool = True,
    executor: ExecutorSpec | TaskPool = LOCAL_EXECUTOR,
) -> dict[str, Any]:
    """Evaluate ``methods`` over ``seeds`` and return the metrics.json content.

    Raises:
        Interrupted: Ctrl-C; ``partial`` is the metrics.json content of the seeds that finished, marked
            ``partial`` (``None`` when none finished).
    """
    try:
        per_seed = run_seeds(scenario, methods, seeds, policy, jobs, progress, executor=executor)
    except Interrupted as exc:
        raise Interrupted(partial_summary(scenario, methods, exc.partial)) from None
    return summarize(scenario, methods, per_seed)


def partial_summary(scenario: Scenario, methods: Sequence[str], per_seed: object | None) -> dict[str, Any] | None:
    """The metrics.json content of the seeds an interrupted study finished (``Interrupted.partial`` of
    ``run_seeds``), marked ``partial``; ``None`` when no seed finished."""
    if not per_seed:
        return None
    assert isinstance(per_seed, Mapping)
    return {**summarize(scenario, methods, per_seed), "partial": True}


def seed_list(scenario: Scenario, count: int) -> list[int]:
    """The ``count`` Monte Carlo root seeds of a scenario: its seed, seed+1, ..."""
    return [scenario.seed + i for i in range(count)]


def _cell(entry: Mapping[str, Any], key: str) -> str:
    return f"{entry[key]:.1f} ± {entry[key + '_std']:.1f}"


def markdown_table(metrics: Mapping[str, Any], fmt: Callable[[Mapping[str, Any], str], str] = _cell) -> str:
    """A Markdown table of mean ± std per method and slave, then the paired comparisons."""
    lines = [
        f"Scenario `{metrics['scenario']}`, {len(metrics['seeds'])} noise seeds: the per-run errors as mean ± std "
        "over seeds; the ensemble RMSE over seeds and nodes beside the bound on it; the average NEES with its "
        "two-sided 95 % χ² interval (docs/metrics.md).",
        "",
        f"| method | slave | avg error (m) | max error (m) | RMS error (m) | PCRLB (m) | {ENSEMBLE_HEADER} "
        "| lost tracks | rejected ranges |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    notes = []
    for method, data in metrics["methods"].items():
        verdict = data.get("feasibility") or {}
        label = method
        if verdict and not verdict["feasible"]:
            label = f"{method} (INFEASIBLE)"
            notes.append(f"{method}: the trained policy is INFEASIBLE: {verdict['message']}.")
        for slave, e in data["slaves"].items():
            lines.append(
                f"| {label} | {slave} | {fmt(e, 'avg_error_m')} | {fmt(e, 'max_error_m')} | "
                f"{fmt(e, 'rms_error_m')} | {e['pcrlb_m']:.1f} | {ensemble_cells(e)} | {e['lost_tracks']}/{e['runs']} | "
                f"{e['rejected_ranges']:.1f} |"
            )
    if notes:
        lines += ["", *notes]
    return "\n".join(lines) + "\n" + comparison_table(metrics)


def _interval(ci: Sequence[float | None]) -> str:
    low, high = ci
    if low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
        return "—"
    return f"[{low:+.2f}, {high:+.2f}]"


def comparison_sentence(c: Mapping[str, Any]) -> str:
    """``"ce better than zigzag"``, ``"ce worse than dr"`` or ``"ce and random: no significant difference"``."""
    if c["verdict"] == "tie":
        return f"{c['a']} and {c['b']}: no significant difference"
    return f"{c['a']} {c['verdict']} than {c['b']}"


def comparison_table(metrics: Mapping[str, Any], metric: str = "avg_error_m", involving: str | None = None) -> str:
    """The paired differences of ``metric`` as Markdown (only pairs with method ``involving`` when given;
    empty with fewer than two methods)."""
    rows = [
        c for c in metrics.get("comparisons", [])
        if c["metric"] == metric and (involving is None or involving in (c["a"], c["b"]))
    ]  # fmt: skip
    if not rows:
        return ""
    pct = f"{100 * metrics['confidence']:g} %"
    lines = [
        "",
        f"Paired differences of the {metric.removesuffix('_m').replace('_', ' ')} (a − b over the same seeds, "
        f"metres; {pct} bootstrap interval).  “Better” only where the interval excludes 0.",
        "",
        "| a | b | slave | mean a − b (m) | interval (m) | verdict |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for c in rows:
        mean = c["mean_difference_m"]
        text = "—" if mean is None or not math.isfinite(mean) else f"{mean:+.2f}"
        lines.append(
            f"| {c['a']} | {c['b']} | {c['slave']} | {text} | {_interval(c['ci95_m'])} | {comparison_sentence(c)} |"
        )
    return "\n".join(lines) + "\n"


def policy_feasibility(policy: Path) -> dict[str, Any] | None:
    """The feasibility verdict of a trained policy, from the ``training.json`` beside it (or one directory
    up, for a run of a batched training); ``None`` where there is none."""
    from training.results import TrainingFile, read_json

    for folder in (policy.parent, policy.parent.parent):
        path = folder / "training.json"
        if not path.is_file():
            continue
        try:
            runs = read_json(path, TrainingFile).runs
        except (OSError, ValueError, msgspec.ValidationError):
            return None
        run = next((r for r in runs if Path(r.directory).resolve() == policy.parent.resolve()), runs[0] if len(runs) == 1 else None)
        return msgspec.structs.asdict(run.feasibility) if run is not None and run.feasibility is not None else None
    return None


def write_metrics_json(metrics: Mapping[str, Any], out_dir: Path) -> Path:
    """Write ``metrics.json`` (``eval.results.MetricsFile``, strict JSON) into ``out_dir``; return its path."""
    path = out_dir / "metrics.json"
    write_json(path, metrics_file(dict(metrics)))
    return path


def write_eval_outputs(metrics: Mapping[str, Any], out_dir: Path, more_markdown: str = "") -> None:
    """Write ``metrics.json`` and ``metrics.md`` (ending with ``more_markdown``) into ``out_dir`` (created if
    missing)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_metrics_json(metrics, out_dir)
    atomic_write(out_dir / "metrics.md", markdown_table(metrics) + more_markdown)
