"""The generalisation benchmark: every method on N generated fleets (``eval.fleets``) with K noise seeds each,
and per method its win rate against the best baseline of each fleet (``docs/fleets.md``, "Benchmark").

For every fleet, the best baseline is the hand-made planner (``eval.methods.BASELINES``) of least mean
error, once on the fleet mean of the slaves' average errors and once on the worst slave's; a method wins a
fleet where the paired 95 % bootstrap interval of its difference to that baseline (over the same noise
seeds) lies below 0, loses where it lies above, and ties otherwise.  Lost tracks are summed over seeds and
slaves.  Each method's plan is checked against the range window (``plan_window``): a method *breaks* the
window on a fleet where it leaves [r_min, r_fit] although ``straight`` or ``zigzag`` keeps every range inside.

Each method's results on a fleet are written as soon as they are measured, one file per (fleet, method,
the scenario the method sees, seeds) (``run_benchmark``), so a run that stops resumes from them and a rerun
with other options of one method (``--set planner.fim.horizon=3``) measures that method alone.  The noise
seeds of every fleet run on one pool (``eval.executor``: this machine's cores or a Dask cluster); ``ce``'s
training per fleet and the plan windows run in this process.  The results do not depend on the pool.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from common.errors import Interrupted, RunFailed
from eval.executor import LOCAL_EXECUTOR, ExecutorSpec, TaskPool, open_pool
from eval.fleets import FleetRanges, fleet_toml, generate_fleet
from eval.scenario import Scenario, to_dict, with_overrides
from eval.stats import paired_difference_ci

WITH_TRAINING = "ce"


@dataclass(frozen=True)
class Benchmark:
    """What one benchmark runs.

    Attributes:
        generator_seed: The fleets' generator seed (``cenav scenario generate --seed``).
        count: Fleets 0 .. count − 1 of that seed.
        seeds: Noise seeds per fleet (the scenario's seed, seed + 1, ..).
        methods: Methods evaluated (``ce`` is trained first, one default ``cenav train`` per fleet).
        baselines: The hand-made planners among them, the references of the win rates.
        jobs: Local worker processes (``None``: one per core).
        overrides: Scenario keys set on every fleet (``--set KEY=VALUE``), e.g.
            ``(("planner.fim.horizon", 3),)``.
    """

    generator_seed: int
    count: int
    seeds: int
    methods: tuple[str, ...]
    baselines: tuple[str, ...]
    jobs: int | None = None
    overrides: tuple[tuple[str, Any], ...] = ()


def _per_seed(metrics: Mapping[str, Any], method: str) -> tuple[list[float], list[float], int]:
    """A method's fleet mean and worst slave of the average error per seed, metres, and its lost tracks."""
    per = metrics["methods"][method]["per_seed"]
    errors = np.array([per[name]["avg_error_m"] for name in sorted(per)], dtype=float)  # (S, seeds)
    lost = metrics["methods"][method]["lost_tracks"]
    total = sum(int(v) for v in lost.values()) if isinstance(lost, Mapping) else int(lost)
    return errors.mean(axis=0).tolist(), errors.max(axis=0).tolist(), total


def _kind(path: Any) -> str:
    return str(type(path).__struct_config__.tag)


def describe(scenario: Scenario) -> dict[str, Any]:
    """What a fleet is, in a few fields (for the tables and the figure)."""
    starts = np.array([s.start for s in scenario.slaves], dtype=float)
    return {
        "masters": len(scenario.masters),
        "slaves": len(scenario.slaves),
        "channel": scenario.channel.kind,
        "paths": [_kind(s.path) for s in scenario.slaves],
        "spread_m": float(2.0 * np.linalg.norm(starts, axis=1).max()),
        "duration_s": scenario.mission.steps * scenario.mission.dt,
        "window_m": [scenario.cost.r_min_m, scenario.cost.r_fit_m],
        "master_speeds_mps": [m.speed for m in scenario.masters],
        "slave_speeds_mps": [s.speed for s in scenario.slaves],
    }


def train_ce(scenario: Scenario, out: Path, progress: bool) -> tuple[Path, dict[str, Any]]:
    """A default ``cenav train`` of ``scenario`` (its seed, the default variant) into ``out``."""
    from eval.reproduce import DEFAULT_VARIANT, apply_variant, choose_run, train_variant, variant_by_name

    trained = apply_variant(scenario, variant_by_name(DEFAULT_VARIANT))
    start = time.perf_counter()
    summary = train_variant(trained, [scenario.seed], out, "cpu", progress, f"train {scenario.name}")
    run = summary["runs"][choose_run(summary["runs"])]
    info = {"seconds": time.perf_counter() - start, "feasible": bool(run["feasible"]), "converged": bool(run["converged"])}
    return Path(run["directory"]) / "policy.npz", info


def plan_window(scenario: Scenario, method: str) -> dict[str, float]:
    """The master–slave ranges of ``method``'s plan for the scenario's root seed, against the window
    [cost.r_min_m, cost.r_fit_m]: pair-cycles outside, metres outside (summed), the least and largest range.

    The plan is the masters' open-loop plan (``agents.cores.mission.mission_plan``) and the slaves' nominal
    tracks, the geometry an ideal channel and noiseless motion would fly.  Where the vehicles' depths differ
    (``docs/ocean.md``) the ranges are slant ranges, as the planners hold them against the window; where every
    vehicle is at the surface they are the horizontal ones.
    """
    from agents.cores.mission import mission_plan, mission_problem
    from agents.planning.planners import master_tracks_m, window_excess_m
    from eval.methods import make_method
    from eval.mission import agent_mission

    mission = agent_mission(scenario)
    problem = mission_problem(mission)
    plan = mission_plan(mission, make_method(method, scenario), scenario.seed)
    tracks, _ = master_tracks_m(problem, plan)
    slaves = np.asarray(problem.slave_nodes_m)[:, 1:]  # (S, N, 2)
    ranges = np.linalg.norm(tracks[:, None, 1:] - slaves[None], axis=-1)  # (M, S, N), horizontal
    depths_m = problem.sensing.depth_offsets_m if problem.sensing is not None else ()
    if depths_m:  # slave − master depth (M, S, N+1): the slant range of every pair-cycle
        ranges = np.hypot(ranges, np.asarray(depths_m, dtype=float)[:, :, 1:])
    excess = window_excess_m(ranges, mission.range_window_m)
    return {
        "outside": int((excess > 0).sum()),
        "outside_m": float(excess.sum()),
        "min_range_m": float(ranges.min()),
        "max_range_m": float(ranges.max()),
    }


def measure_methods(
    scenario: Scenario,
    methods: Sequence[str],
    bench: Benchmark,
    out: Path,
    executor: ExecutorSpec | TaskPool = LOCAL_EXECUTOR,
) -> tuple[dict[str, dict[str, Any]], dict[str, Any] | None]:
    """``methods`` on one fleet: per method its per-seed fleet means and worst slaves, lost tracks and plan
    window (``plan_window``); and ``ce``'s training when ``ce`` is among them (else ``None``).

    The seeds run on ``executor`` (a spec to open, or an open pool: ``run_benchmark`` runs every fleet on
    one); ``ce``'s training and the plan windows run in this process.

    Raises:
        Interrupted: Ctrl-C (nothing of this fleet is kept).
        RunFailed: the pool could not run the seeds (a Dask cluster gone).
    """
    from eval.montecarlo import evaluate, seed_list

    policy, training = None, None
    if WITH_TRAINING in methods:
        policy, training = train_ce(scenario, out / "training" / scenario.name, progress=False)
    seeds = seed_list(scenario, bench.seeds)
    metrics = evaluate(scenario, list(methods), seeds, policy, bench.jobs, progress=False, executor=executor)
    measured = {}
    for name in methods:
        fleet, worst, lost = _per_seed(metrics, name)
        window = plan_window(scenario, name) if name != WITH_TRAINING else None
        measured[name] = {"fleet_mean_m": fleet, "worst_slave_m": worst, "lost_tracks": lost, "window": window}
    return measured, training


def has_depths(scenario: Scenario) -> bool:
    """Whether some vehicle is below the surface (then ranges are slant ranges; ``docs/ocean.md``)."""
    from agents.planning.planners import vehicle_depth_offsets_m

    return bool(vehicle_depth_offsets_m(scenario.masters, scenario.slaves, 0, scenario.mission.dt))


def method_key(scenario: Scenario, method: str, seeds: int) -> dict[str, Any]:
    """What one method's results on one fleet depend on: the scenario without the other planners' own
    tables (``[planner.<other>]``), the method and the noise seeds.  A ``--set planner.fim.horizon=3``
    changes ``fim``'s key alone, so the baselines measured before are kept.

    A scenario with depths also holds ``"window_ranges": "slant"`` (its plan window is checked on slant
    ranges, ``plan_window``): results measured when that window held horizontal ranges are measured again,
    while a flat fleet's key, and so its cached results, are those of before.
    """
    data = to_dict(scenario)
    planner = data.get("planner", {})
    data["planner"] = {k: v for k, v in planner.items() if not isinstance(v, dict) or k == method}
    key: dict[str, Any] = {"scenario": data, "method": method, "seeds": seeds}
    if has_depths(scenario):
        key["window_ranges"] = "slant"
    return json.loads(json.dumps(key))


def _digest(key: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def fleet_scenario(bench: Benchmark, index: int) -> Scenario:
    """Fleet ``index`` of the benchmark's generator seed, with its overrides (``--set``) applied."""
    scenario = generate_fleet(bench.generator_seed, index, FleetRanges())
    return with_overrides(scenario, bench.overrides) if bench.overrides else scenario


def run_benchmark(
    bench: Benchmark, out: Path, progress: bool = True, executor: ExecutorSpec = LOCAL_EXECUTOR
) -> list[dict[str, Any]]:
    """Measure every (fleet, method) of ``bench`` not already measured in ``out``; return every fleet's cell.

    Each method's results on a fleet are a file of their own, ``DIR/fleets/NAME/METHOD-DIGEST.json``, the
    digest that of ``method_key``: a rerun with other ``fim`` options measures ``fim`` alone, and one that
    stopped resumes from what it wrote.  Every fleet's seeds run on one pool of ``executor`` (``bench.jobs``
    local processes, or a Dask cluster), opened before the first fleet where something is left to measure
    (a run that finds every fleet measured opens none); ``ce``'s trainings run in this process.

    Raises:
        BadInput: the Dask scheduler cannot be reached (before any fleet is measured).
        Interrupted: Ctrl-C; ``partial`` is the number of fleets measured (in ``out``) before it.
        RunFailed: the pool could not run a fleet's seeds (a Dask cluster gone); the message names the fleet
            and how many fleets before it are measured.
    """
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    fleets = [lookup_fleet(bench, index, out) for index in range(bench.count)]
    cells: list[dict[str, Any]] = []
    try:
        with contextlib.ExitStack() as stack:
            todo = any(fleet.missing for fleet in fleets)
            pool = stack.enter_context(open_pool(executor, bench.jobs, bench.seeds)) if todo else None
            with tqdm(total=bench.count, desc="generalise", unit="fleet", disable=not progress) as bar:
                for fleet in fleets:
                    cells.append(fleet_cell(bench, fleet, out, pool, len(cells)))
                    bar.update(1)
    except KeyboardInterrupt:  # Ctrl-C (in a fleet's seeds, its training or between fleets)
        raise Interrupted(len(cells)) from None
    return cells


@dataclass(frozen=True)
class FleetLookup:
    """One fleet of a benchmark and what ``out`` already holds of it.

    Attributes:
        index: The fleet's index under the generator seed.
        scenario: The fleet, with the benchmark's overrides.
        keys: Per method, its ``method_key``.
        paths: Per method, its results' file.
        cached: Per method found in ``out`` under its key, the file's content.
        missing: The methods not found, in the benchmark's order.
    """

    index: int
    scenario: Scenario
    keys: dict[str, dict[str, Any]]
    paths: dict[str, Path]
    cached: dict[str, dict[str, Any]]
    missing: list[str]


def lookup_fleet(bench: Benchmark, index: int, out: Path) -> FleetLookup:
    """Fleet ``index`` of ``bench`` and the methods ``out`` holds results of (under their current key)."""
    scenario = fleet_scenario(bench, index)
    keys = {m: method_key(scenario, m, bench.seeds) for m in bench.methods}
    paths = {m: out / "fleets" / scenario.name / f"{m}-{_digest(k)}.json" for m, k in keys.items()}
    found = {m: _read(p) for m, p in paths.items()}
    cached = {m: e for m, e in found.items() if e is not None and e.get("key") == keys[m]}
    return FleetLookup(index, scenario, keys, paths, cached, [m for m in bench.methods if m not in cached])


def fleet_cell(
    bench: Benchmark, fleet: FleetLookup, out: Path, pool: TaskPool | None, done: int
) -> dict[str, Any]:
    """The fleet's cell (its name, ``describe``, ``ce``'s training and every method's results): the cached
    methods read back, the missing ones measured on ``pool`` and written at once.

    Raises:
        RunFailed: the pool could not run the seeds; the message names the fleet and the ``done`` fleets
            measured before it.
    """
    scenario, cached = fleet.scenario, dict(fleet.cached)
    if fleet.missing:
        assert pool is not None, "a fleet to measure needs a pool"
        toml = fleet_toml(bench.generator_seed, fleet.index)
        (out / "scenarios" / f"{scenario.name}.toml").write_text(toml, encoding="utf-8")
        try:
            measured, training = measure_methods(scenario, fleet.missing, bench, out, pool)
        except RunFailed as exc:
            raise RunFailed(f"{scenario.name}: {exc}; {kept_message(done, out)}") from None
        for m in fleet.missing:
            cached[m] = {"key": fleet.keys[m], "result": measured[m], "training": training if m == WITH_TRAINING else None}
            fleet.paths[m].parent.mkdir(parents=True, exist_ok=True)
            _write(fleet.paths[m], cached[m])
    training = cached[WITH_TRAINING]["training"] if WITH_TRAINING in cached else None
    methods = {m: cached[m]["result"] for m in bench.methods}
    return {"name": scenario.name, "fleet": describe(scenario), "training": training, "methods": methods}


def kept_message(fleets: int, out: Path) -> str:
    """What a run that stopped keeps: ``"2 fleets measured, kept in runs/x (the same command resumes)"``."""
    return f"{fleets} fleet{'' if fleets == 1 else 's'} measured, kept in {out} (the same command resumes)"


def _read(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _write(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1), encoding="utf-8")
    tmp.replace(path)


def verdict(low: float, high: float) -> str:
    """``"win"`` (the interval below 0), ``"loss"`` (above 0) or ``"tie"``."""
    if high < 0.0:
        return "win"
    if low > 0.0:
        return "loss"
    return "tie"


def compare(cell: Mapping[str, Any], method: str, baselines: Sequence[str], field: str) -> dict[str, Any]:
    """``method`` against the best baseline of ``cell`` on ``field`` (``fleet_mean_m`` or ``worst_slave_m``)."""
    runs = cell["methods"]
    best = min(baselines, key=lambda b: float(np.mean(runs[b][field])))
    mean, low, high = paired_difference_ci(runs[method][field], runs[best][field])
    return {
        "best": best,
        "method_m": float(np.mean(runs[method][field])),
        "best_m": float(np.mean(runs[best][field])),
        "difference_m": [mean, low, high],
        "verdict": verdict(low, high) if math.isfinite(low) and math.isfinite(high) else "tie",
    }


WINDOW_REFERENCES = ("straight", "zigzag")  # the planners a leader must keep the window where they do


def breaks_window(cell: Mapping[str, Any], method: str) -> bool:
    """Whether ``method``'s plan leaves the window on a fleet where ``straight`` or ``zigzag`` keeps it
    (only the references measured on that fleet count; a method measured without its window never breaks)."""
    runs = cell["methods"]
    window = runs[method].get("window")
    if not window or window["outside"] == 0:
        return False
    kept = [(runs.get(r) or {}).get("window") for r in WINDOW_REFERENCES]
    return any(w is not None and w["outside"] == 0 for w in kept)


def fleet_kind(fleet: Mapping[str, Any]) -> str:
    """A fleet's kind in the tables: its channel and one or several masters (``ideal, 2-4 masters``)."""
    return f"{fleet['channel']}, {'1 master' if fleet['masters'] == 1 else '2-4 masters'}"


def by_kind(per_fleet: Sequence[Mapping[str, Any]], method: str) -> dict[str, dict[str, Any]]:
    """Per kind of fleet (``fleet_kind``): ``method``'s win / tie / loss counts on the fleet mean and the
    worst slave, and the median of its fleet-mean difference to the best baseline, metres."""
    kinds: dict[str, dict[str, Any]] = {}
    for entry in sorted(per_fleet, key=lambda e: fleet_kind(e["fleet"])):
        row = kinds.setdefault(
            fleet_kind(entry["fleet"]),
            {"fleet_mean": {"win": 0, "tie": 0, "loss": 0}, "worst_slave": {"win": 0, "tie": 0, "loss": 0}, "d": []},
        )
        for field in ("fleet_mean", "worst_slave"):
            row[field][entry[method][field]["verdict"]] += 1
        row["d"].append(entry[method]["fleet_mean"]["difference_m"][0])
    for row in kinds.values():
        row["median_difference_m"] = float(np.median(row.pop("d")))
    return kinds


def summarise(cells: Sequence[Mapping[str, Any]], bench: Benchmark) -> dict[str, Any]:
    """Per method (every method that is not a baseline): win, tie and loss counts on the fleet mean and the
    worst slave, lost tracks against the best baseline's, and infeasible trainings."""
    studied = [m for m in bench.methods if m not in bench.baselines]
    summary: dict[str, Any] = {
        "generator_seed": bench.generator_seed,
        "fleets": len(cells),
        "seeds": bench.seeds,
        "methods": list(bench.methods),
        "baselines": list(bench.baselines),
        "per_method": {},
        "per_fleet": [],
    }
    for method in studied:
        row: dict[str, Any] = {"fleet_mean": {"win": 0, "tie": 0, "loss": 0}, "worst_slave": {"win": 0, "tie": 0, "loss": 0}}
        lost, lost_best = 0, 0
        for cell in cells:
            fleet = compare(cell, method, bench.baselines, "fleet_mean_m")
            worst = compare(cell, method, bench.baselines, "worst_slave_m")
            row["fleet_mean"][fleet["verdict"]] += 1
            row["worst_slave"][worst["verdict"]] += 1
            lost += int(cell["methods"][method]["lost_tracks"])
            lost_best += int(cell["methods"][fleet["best"]]["lost_tracks"])
        row["lost_tracks"], row["best_baseline_lost_tracks"] = lost, lost_best
        breaks = [c["name"] for c in cells if breaks_window(c, method)]
        row["window_breaks"] = {"ideal": sum(1 for c in cells if c["name"] in breaks and c["fleet"]["channel"] == "ideal"),
                                "all": len(breaks), "fleets": breaks}
        n = max(1, len(cells))
        row["fleet_mean_win_rate"] = row["fleet_mean"]["win"] / n
        row["worst_slave_win_rate"] = row["worst_slave"]["win"] / n
        if method == WITH_TRAINING:
            row["infeasible_trainings"] = sum(1 for c in cells if c.get("training") and not c["training"]["feasible"])
        summary["per_method"][method] = row
    for cell in cells:
        entry = {"name": cell["name"], "fleet": cell["fleet"], "lost_tracks": {m: cell["methods"][m]["lost_tracks"] for m in bench.methods}}
        for method in studied:
            entry[method] = {
                "fleet_mean": compare(cell, method, bench.baselines, "fleet_mean_m"),
                "worst_slave": compare(cell, method, bench.baselines, "worst_slave_m"),
            }
        summary["per_fleet"].append(entry)
    for method in studied:
        summary["per_method"][method]["by_kind"] = by_kind(summary["per_fleet"], method)
    return summary


def markdown(summary: Mapping[str, Any]) -> str:
    """``generalisation.md``: the win rates, then every fleet."""
    lines = [
        f"Generalisation: {summary['fleets']} fleets of generator seed {summary['generator_seed']} "
        f"(`cenav scenario generate --seed {summary['generator_seed']}`), {summary['seeds']} noise seeds each; "
        f"baselines {', '.join(summary['baselines'])}. A win: the paired 95 % interval of the method minus the "
        "fleet's best baseline (average error, metres) lies below 0; a loss: above 0.",
        "",
        "| method | fleet mean: win / tie / loss | win rate | worst slave: win / tie / loss | win rate | "
        "lost tracks (best baseline's) | window broken (ideal / all fleets) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for method, row in summary["per_method"].items():
        f, w = row["fleet_mean"], row["worst_slave"]
        lines.append(
            f"| {method} | {f['win']} / {f['tie']} / {f['loss']} | {100 * row['fleet_mean_win_rate']:.0f} % | "
            f"{w['win']} / {w['tie']} / {w['loss']} | {100 * row['worst_slave_win_rate']:.0f} % | "
            f"{row['lost_tracks']} ({row['best_baseline_lost_tracks']}) | "
            f"{row['window_breaks']['ideal']} / {row['window_breaks']['all']} |"
        )
    studied = list(summary["per_method"])
    for method in studied:
        lines += ["", f"| {method} by kind of fleet | fleet mean: win / tie / loss | worst slave: win / tie / loss | "
                  "median difference, fleet mean (m) |", "| --- | --- | --- | --- |"]  # fmt: skip
        for kind, row in summary["per_method"][method].get("by_kind", {}).items():
            f, w = row["fleet_mean"], row["worst_slave"]
            lines.append(f"| {kind} | {f['win']} / {f['tie']} / {f['loss']} | {w['win']} / {w['tie']} / {w['loss']} | "
                         f"{row['median_difference_m']:+.2f} |")  # fmt: skip
    lines += ["", "| fleet | masters | slaves | channel | spread (m) | paths | " + " | ".join(
        f"{m} − best (fleet mean, m) | {m} − best (worst slave, m)" for m in studied) + " | lost tracks |"]
    lines.append("| --- " * (6 + 2 * len(studied) + 1) + "|")
    for entry in summary["per_fleet"]:
        fleet = entry["fleet"]
        paths = ", ".join(sorted(set(fleet["paths"])))
        cells = []
        for m in studied:
            for field in ("fleet_mean", "worst_slave"):
                c = entry[m][field]
                d = c["difference_m"]
                cells.append(f"{d[0]:+.2f} [{d[1]:+.2f}, {d[2]:+.2f}] vs {c['best']} {c['best_m']:.1f} ({c['verdict']})")
        lost = ", ".join(f"{k} {v}" for k, v in entry["lost_tracks"].items() if v)
        lines.append(
            f"| {entry['name']} | {fleet['masters']} | {fleet['slaves']} | {fleet['channel']} | {fleet['spread_m']:.0f} | "
            f"{paths} | " + " | ".join(cells) + f" | {lost or '0'} |"
        )
    return "\n".join(lines) + "\n"


def figure(summary: Mapping[str, Any], path: Path) -> None:
    """``generalisation.png``: every studied method's difference to the best baseline per fleet (fleet mean,
    with its interval), fleets sorted by it; wins green, ties grey, losses red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    studied = list(summary["per_method"])
    fig, axes = plt.subplots(len(studied), 1, figsize=(8, 2.8 * len(studied)), squeeze=False)
    colours = {"win": "tab:green", "tie": "tab:gray", "loss": "tab:red"}
    for ax, method in zip(axes[:, 0], studied, strict=True):
        rows = sorted((e[method]["fleet_mean"] for e in summary["per_fleet"]), key=lambda c: c["difference_m"][0])
        for i, c in enumerate(rows):
            mean, low, high = c["difference_m"]
            ax.errorbar([i], [mean], yerr=[[mean - low], [high - mean]], fmt="o", color=colours[c["verdict"]], ms=3)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel(f"{method} − best (m)")
        ax.set_title(f"{method}: fleet mean against each fleet's best baseline ({len(rows)} fleets)", fontsize=9)
    axes[-1, 0].set_xlabel("fleet (sorted)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_outputs(summary: Mapping[str, Any], out: Path) -> list[Path]:
    """``generalisation.json``, ``generalisation.md`` and ``generalisation.png`` in ``out``."""
    paths = [out / "generalisation.json", out / "generalisation.md", out / "generalisation.png"]
    _write(paths[0], summary)
    paths[1].write_text(markdown(summary), encoding="utf-8")
    figure(summary, paths[2])
    return paths
