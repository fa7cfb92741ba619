"""``fim`` with overrides against ``fim`` at its defaults, on the generated fleets with a given number of masters.

Measures ``fim`` (defaults, and with every ``--set``) on the fleets of one generator seed that have
``--masters`` masters, into the same result files ``cenav generalise --out DIR`` reads and writes (so what
either has measured is not measured again; the baselines must already be in DIR for the verdicts).  Prints,
over those fleets, the variant's error over the default's (the geometric mean of each fleet's seed-mean ratio,
with a 95 % t-interval over the fleets) for the fleet mean and the worst slave, and the lost tracks.

    cenav generalise --generator-seed 1 --count 100 --seeds 10 --out runs/gen1      # the defaults, once
    python benchmarks/fleet_kind.py runs/gen1 --generator-seed 1 --masters 1 --set planner.fim.horizon=4
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from eval.commands.generalise import parse_set_value
from eval.executor import LOCAL_EXECUTOR, open_pool
from eval.generalisation import Benchmark, FleetLookup, fleet_cell, lookup_fleet

BASELINES = ("straight", "zigzag", "random")


def measured(bench: Benchmark, out: Path, masters: int) -> list[dict[str, Any]]:
    """``fim``'s results on every fleet of ``bench`` with ``masters`` masters, measuring what ``out`` lacks."""
    fleets: list[FleetLookup] = [lookup_fleet(bench, i, out) for i in range(bench.count)]
    fleets = [f for f in fleets if len(f.scenario.masters) == masters]
    todo = [f for f in fleets if f.missing]
    print(f"{len(fleets)} fleets with {masters} master(s), {len(todo)} to measure", flush=True)
    if not todo:
        return [f.cached["fim"]["result"] for f in fleets]
    with open_pool(LOCAL_EXECUTOR, bench.jobs, bench.seeds) as pool:
        return [fleet_cell(bench, f, out, pool, n)["methods"]["fim"] for n, f in enumerate(fleets)]


def ratio_ci(default: list[dict[str, Any]], variant: list[dict[str, Any]], field: str) -> tuple[float, float, float]:
    """Geometric mean over fleets of variant / default (each a seed mean of ``field``), and its 95 % t-interval."""
    logs = np.array([math.log(np.mean(v[field]) / np.mean(d[field])) for d, v in zip(default, variant, strict=True)])
    half = stats.t.ppf(0.975, len(logs) - 1) * logs.std(ddof=1) / math.sqrt(len(logs)) if len(logs) > 1 else math.nan
    return math.exp(logs.mean()), math.exp(logs.mean() - half), math.exp(logs.mean() + half)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path, help="a cenav generalise --out directory")
    p.add_argument("--generator-seed", type=int, required=True)
    p.add_argument("--count", type=int, default=100, help="fleets 0 .. count - 1 (default 100)")
    p.add_argument("--seeds", type=int, default=10, help="noise seeds per fleet (default 10)")
    p.add_argument("--masters", type=int, required=True, help="only the fleets with this many masters")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a planner.fim override")
    args = p.parse_args()
    overrides = tuple(parse_set_value(text) for text in args.set)
    if not overrides or any(not key.startswith("planner.fim.") for key, _ in overrides):
        p.error("--set: give at least one planner.fim.KEY=VALUE (the baselines are not measured again)")
    methods = ("fim",)
    default = measured(Benchmark(args.generator_seed, args.count, args.seeds, methods, BASELINES), args.out, args.masters)
    variant = measured(
        Benchmark(args.generator_seed, args.count, args.seeds, methods, BASELINES, None, overrides), args.out, args.masters
    )
    print(f"{len(default)} fleets; variant {' '.join(args.set)} over the defaults, 95 % t-interval over fleets:")
    for field, label in (("fleet_mean_m", "fleet mean"), ("worst_slave_m", "worst slave")):
        mean, lo, hi = ratio_ci(default, variant, field)
        print(f"  {label}: {mean:.3f} [{lo:.3f}, {hi:.3f}]")
    print(f"  lost tracks: defaults {sum(d['lost_tracks'] for d in default)}, variant {sum(v['lost_tracks'] for v in variant)}")


if __name__ == "__main__":
    main()
