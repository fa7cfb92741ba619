"""Benchmark: what each slave estimator costs per mission, and ``cenav eval`` with the particle filter.

Run: ``python benchmarks/bench_estimators.py [--missions 10] [--seeds 30] [--policy FILE]``.

1. One paper mission (``straight`` masters, three slaves, 100 cycles) in this process, for every filter
   kind on the same seeds: milliseconds per mission, and the part the filter adds over dead reckoning.
2. ``cenav eval paper --filters pf`` over ``--seeds`` seeds: ``dr`` and ``straight``, ``zigzag``,
   ``random`` with the particle filter, plus ``ce`` with ``--policy`` (five methods; target < 60 s).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

KINDS = ("dr", "ekf", "ukf", "pf", "gsf")


def mission_ms(kind: str, missions: int) -> float:
    """Milliseconds per in-process paper mission with the slaves running filter ``kind``."""
    from eval.mission import run_inproc
    from eval.montecarlo import make_filtered_method
    from eval.scenario import load_scenario

    scenario = load_scenario("paper")
    method = make_filtered_method(f"straight[{kind}]", scenario)
    run_inproc(scenario, method, 0)  # warm-up: imports, first-call costs
    t0 = time.perf_counter()
    for seed in range(missions):
        run_inproc(scenario, method, seed)
    return (time.perf_counter() - t0) / missions * 1e3


def eval_wall_s(seeds: int, policy: Path | None) -> tuple[float, int]:
    """Wall seconds of one ``cenav eval paper --filters pf`` command and its method count."""
    methods = "dr,straight,zigzag,random" + (",ce" if policy else "")
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "eval.cli", "eval", "paper", "--methods", methods, "--filters", "pf"]
        cmd += ["--seeds", str(seeds), "--no-progress", "--out", out]
        cmd += ["--policy", str(policy)] if policy else []
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0, methods.count(",") + 1


def main() -> None:
    """Print the per-mission cost of every filter and the wall time of the eval command."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--missions", type=int, default=10, help="missions timed per filter")
    ap.add_argument("--seeds", type=int, default=30, help="seeds of the cenav eval run")
    ap.add_argument("--policy", type=Path, help="trained policy: adds ce as the fifth method")
    args = ap.parse_args()
    cost = {kind: mission_ms(kind, args.missions) for kind in KINDS}
    print(f"one paper mission (straight masters, 3 slaves, 100 cycles), mean of {args.missions}:")
    for kind, ms in cost.items():
        print(f"  {kind:4s} {ms:8.1f} ms per mission   filter's share over dr: {ms - cost['dr']:8.1f} ms")
    wall, count = eval_wall_s(args.seeds, args.policy)
    print(
        f"cenav eval paper --filters pf: {args.seeds} seeds x {count} methods, {os.cpu_count()} cores: "
        f"{wall:.1f} s wall (target < 60 s)"
    )


if __name__ == "__main__":
    main()
