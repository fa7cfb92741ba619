"""Benchmark: ``cenav eval`` on the paper scenario, and the cost of one in-process mission.

Run: ``python benchmarks/bench_eval.py [--seeds 30] [--repeat 3] [--missions 30] [--policy P]``.

1. Wall time of the whole command (interpreter start-up and worker spawn included) for ``--seeds``
   seeds of ``dr,straight,zigzag,random`` (and ``ce`` with ``--policy``), ``--repeat`` times (target:
   30 seeds under 30 s; 1000 seeds of the five methods in 60 s).
2. One in-process paper mission per method (the scenario's EKF on the ideal channel, ``dr`` with dead
   reckoning): median wall and CPU time over ``--missions`` seeds (target: ≤ 10 ms for the EKF).

Prints the machine load beside the figures: on a shared machine, compare figures taken at similar load.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from fleet import load, mission_ms


def command_walls(methods: list[str], seeds: int, repeat: int, policy: str | None) -> list[float]:
    """Wall seconds of ``repeat`` runs of ``cenav eval paper``."""
    walls = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as out:
            cmd = [sys.executable, "-m", "eval.cli", "eval", "paper", "--methods", ",".join(methods),
                   "--seeds", str(seeds), "--no-progress", "--out", out]
            cmd += ["--policy", policy] if policy else []
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t0)
    return walls


def mission_times_ms(name: str, missions: int, policy: str | None) -> tuple[float, float]:
    """Median wall and CPU milliseconds of one in-process paper mission of method ``name``."""
    from eval.methods import make_method
    from eval.scenario import load_scenario

    scenario = load_scenario("paper")
    return mission_ms(scenario, make_method(name, scenario, Path(policy) if policy else None), missions)


def main() -> None:
    """Time the command and one in-process mission per method."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=3, help="runs of the command (0: skip it)")
    ap.add_argument("--missions", type=int, default=30, help="in-process missions per method")
    ap.add_argument("--policy", help="a trained policy: adds the method ce")
    args = ap.parse_args()
    methods = ["dr", "straight", "zigzag", "random"] + (["ce"] if args.policy else [])
    if args.repeat:
        walls = command_walls(methods, args.seeds, args.repeat, args.policy)
        print(f"cenav eval paper, {args.seeds} seeds x {len(methods)} methods, {os.cpu_count()} cores: "
              f"wall min {min(walls):.2f} s, max {max(walls):.2f} s over {args.repeat} runs, load {load()}")
    for name in methods:
        wall_ms, cpu_ms = mission_times_ms(name, args.missions, args.policy)
        print(f"  one paper mission, {name:8s}: median {wall_ms:6.1f} ms wall, {cpu_ms:6.1f} ms CPU "
              f"(in process, {args.missions} seeds, load {load()})")


if __name__ == "__main__":
    main()
