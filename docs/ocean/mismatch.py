"""Sound-speed mismatch: slaves that assume one constant speed in water with a profile (docs/ocean.md).

Usage: python docs/ocean/mismatch.py OUT [--scenario thermocline] [--seeds 30] [--methods fim]
       [--speeds 1480,1485,...,1520] [--steps N] [--jobs J]

Every point is ``filter.assumed_sound_speed_mps`` set to one speed; the matched filter (0: the slaves assume
the true profile) runs on the same seeds, so every point is compared with it through the per-seed paired
differences of each slave's average error (``eval.stats.paired_difference_ci``, bootstrap 95 %).  The
masters plan from the planned positions, so the mismatch changes only the slaves' ranges: the difference is
the mismatch's cost.  Beside each speed, the range bias it gives on a 1 km slant range to each slave,
(c_assumed / c̄ − 1)·1000 m, with c̄ the true ray-mean speed from the first master.

Writes OUT/mismatch.md (the tables printed), OUT/mismatch.json (every number) and OUT/mismatch.png.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from eval.ocean_summary import true_profile
from eval.scenario import Scenario, load_scenario, with_override
from eval.stats import mean_ci, paired_difference_ci
from eval.sweep import SweepPlan, run_sweep

MATCHED = 0.0
"""``filter.assumed_sound_speed_mps = 0``: the slaves assume the true profile (the matched filter)."""
DEFAULT_SPEEDS = (1480.0, 1485.0, 1490.0, 1495.0, 1500.0, 1505.0, 1510.0, 1515.0, 1520.0)
BIAS_RANGE_M = 1000.0


def slave_errors_m(metrics: Mapping[str, Any], method: str) -> dict[str, np.ndarray]:
    """Slave → every seed's average error (m), and ``mean`` → the mean over the slaves per seed."""
    per_seed = metrics["methods"][method]["per_seed"]
    errors = {slave: np.asarray(v["avg_error_m"], dtype=float) for slave, v in per_seed.items()}
    return {**errors, "mean": np.mean(list(errors.values()), axis=0)}


def range_bias_m(scenario: Scenario, speed_mps: float) -> dict[str, float]:
    """Slave → the bias of a ``BIAS_RANGE_M`` slant range from the first master at ``speed_mps``, m."""
    water, master = true_profile(scenario), scenario.masters[0]
    return {
        s.name: (speed_mps / water.harmonic_mean_mps(master.depth_m, s.depth_m) - 1.0) * BIAS_RANGE_M
        for s in scenario.slaves
    }


def compare(results: Sequence[Mapping[str, Any]], method: str, scenario: Scenario) -> list[dict[str, Any]]:
    """Per assumed speed: each slave's (and the slave mean's) mean error with its interval, and the paired
    difference to the matched filter with its interval, m."""
    matched = next(r for r in results if r["value"] == MATCHED)
    reference = slave_errors_m(matched["metrics"], method)
    rows = []
    for r in results:
        errors = slave_errors_m(r["metrics"], method)
        cells = {}
        for slave, values in errors.items():
            difference, low, high = paired_difference_ci(values, reference[slave])
            cells[slave] = {"mean_m": float(values.mean()), "ci95_m": list(mean_ci(values)),
                            "minus_matched_m": difference, "minus_matched_ci95_m": [low, high]}  # fmt: skip
        bias = range_bias_m(scenario, r["value"]) if r["value"] != MATCHED else {}
        rows.append({"assumed_mps": r["value"], "slaves": cells, "range_bias_m": bias})
    return rows


def markdown(rows: Sequence[Mapping[str, Any]], method: str, seeds: int, slaves: Sequence[str]) -> str:
    """The study's two tables: error minus the matched filter's (paired, with intervals), and the bias."""
    name = lambda v: "true profile (matched)" if v == MATCHED else f"{v:g}"  # noqa: E731
    head = "| assumed c (m/s) | " + " | ".join([*slaves, "mean over slaves"]) + " |"
    lines = [f"{method}: average error minus the matched filter's, m (mean over {seeds} paired seeds, "
             "bootstrap 95 % interval); the matched filter's own error in its row", "", head,
             "| --- |" + " --- |" * (len(slaves) + 1)]  # fmt: skip
    for row in rows:
        cells = []
        for slave in [*slaves, "mean"]:
            c = row["slaves"][slave]
            if row["assumed_mps"] == MATCHED:
                cells.append(f"{c['mean_m']:.2f} [{c['ci95_m'][0]:.2f}, {c['ci95_m'][1]:.2f}]")
            else:
                low, high = c["minus_matched_ci95_m"]
                cells.append(f"{c['minus_matched_m']:+.2f} [{low:+.2f}, {high:+.2f}]")
        lines.append(f"| {name(row['assumed_mps'])} | " + " | ".join(cells) + " |")
    lines += ["", f"Range bias on a {BIAS_RANGE_M:g} m slant range from the first master, m", "",
              "| assumed c (m/s) | " + " | ".join(slaves) + " |", "| --- |" + " --- |" * len(slaves)]  # fmt: skip
    for row in rows:
        if row["assumed_mps"] != MATCHED:
            bias = " | ".join(f"{row['range_bias_m'][s]:+.1f}" for s in slaves)
            lines.append(f"| {name(row['assumed_mps'])} | {bias} |")
    return "\n".join(lines) + "\n"


def figure(rows: Sequence[Mapping[str, Any]], scenario: Scenario, method: str, path: Path) -> None:
    """Left: each slave's mean error against the assumed speed, the matched filter's as a band; right: the
    paired difference to the matched filter with its interval; the slaves' ray-mean speeds marked."""
    mismatched = [r for r in rows if r["assumed_mps"] != MATCHED]
    matched = next(r for r in rows if r["assumed_mps"] == MATCHED)
    speeds = np.array([r["assumed_mps"] for r in mismatched])
    water, master = true_profile(scenario), scenario.masters[0]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for i, s in enumerate(scenario.slaves):
        color = f"C{i % 10}"
        means = [r["slaves"][s.name]["mean_m"] for r in mismatched]
        left.plot(speeds, means, "o-", color=color, ms=4, label=f"{s.name} ({s.depth_m:g} m)")
        low, high = matched["slaves"][s.name]["ci95_m"]
        left.axhspan(low, high, color=color, alpha=0.15)
        diff = np.array([r["slaves"][s.name]["minus_matched_m"] for r in mismatched])
        ci = np.array([r["slaves"][s.name]["minus_matched_ci95_m"] for r in mismatched])
        right.errorbar(speeds + (i - 1) * 0.6, diff, yerr=np.abs(ci.T - diff), fmt="o", ms=4, capsize=2,
                       color=color, label=s.name)  # fmt: skip
        for ax in (left, right):
            ax.axvline(water.harmonic_mean_mps(master.depth_m, s.depth_m), color=color, ls=":", lw=1.0)
    right.axhline(0.0, color="black", lw=0.8)
    left.set_ylabel(f"{method} average error (m)")
    right.set_ylabel("minus the matched filter's (m)")
    left.set_title("bands: the matched filter (true profile), 95 %", fontsize=9)
    right.set_title("paired difference, 95 % interval; dotted: each slave's ray-mean c̄", fontsize=9)
    for ax in (left, right):
        ax.set_xlabel("assumed constant sound speed (m/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{scenario.name}: a constant assumed speed against the true profile", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args: argparse.Namespace) -> None:
    """Run the study, print its tables and write its files."""
    scenario = load_scenario(args.scenario)
    if args.steps:
        scenario = with_override(scenario, "mission.steps", args.steps)
    speeds = tuple(float(v) for v in args.speeds.split(",")) if args.speeds else DEFAULT_SPEEDS
    plan = SweepPlan((), "filter.assumed_sound_speed_mps", (MATCHED, *speeds))
    _, results = run_sweep(scenario, plan, [args.method], args.seeds, jobs=args.jobs, progress=False)
    rows = compare(results, args.method, scenario)
    slaves = [s.name for s in scenario.slaves]
    text = markdown(rows, args.method, args.seeds, slaves)
    print(text, end="")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "mismatch.md").write_text(text, encoding="utf-8")
    study = {"scenario": scenario.name, "method": args.method, "seeds": results[0]["metrics"]["seeds"],
             "steps": scenario.mission.steps, "rows": rows}  # fmt: skip
    (args.out / "mismatch.json").write_text(json.dumps(study, indent=1), encoding="utf-8")
    figure(rows, scenario, args.method, args.out / "mismatch.png")


def parse(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("out", type=Path, help="output directory")
    p.add_argument("--scenario", default="thermocline", help="embedded scenario or TOML file")
    p.add_argument("--seeds", type=int, default=30, help="noise seeds (paired across the speeds)")
    p.add_argument("--method", default="fim", help="the masters' planner")
    p.add_argument("--speeds", help="comma-separated assumed speeds, m/s (default 1480..1520 by 5)")
    p.add_argument("--steps", type=int, help="mission.steps (default: the scenario's)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    return p.parse_args(argv)


if __name__ == "__main__":
    main(parse())
