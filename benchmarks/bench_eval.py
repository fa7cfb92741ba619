"""Benchmark: ``cenav eval`` on the paper scenario, 30 seeds, four methods (target: under 30 s here).

Run: ``python benchmarks/bench_eval.py [--seeds 30] [--repeat 3]``.  Prints wall times of the whole command
(interpreter start-up and worker spawn included) and the per-mission cost in this process.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time


def main() -> None:
    """Time the command ``--repeat`` times and one in-process mission per method."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    walls = []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as out:
            cmd = [
                sys.executable,
                "-m",
                "eval.cli",
                "eval",
                "paper",
                "--methods",
                "dr,straight,zigzag,random",
                "--seeds",
                str(args.seeds),
                "--no-progress",
                "--out",
                out,
            ]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t0)
    print(
        f"cenav eval paper, {args.seeds} seeds x 4 methods, {os.cpu_count()} cores: "
        f"wall min {min(walls):.2f} s, max {max(walls):.2f} s over {args.repeat} runs (target < 30 s)"
    )

    from eval.methods import make_method
    from eval.mission import run_inproc
    from eval.scenario import load_scenario

    scenario = load_scenario("paper")
    for name in ("dr", "straight", "zigzag", "random"):
        method = make_method(name, scenario)
        t0 = time.perf_counter()
        for seed in range(10):
            run_inproc(scenario, method, seed)
        print(f"  one paper mission, {name:8s}: {(time.perf_counter() - t0) / 10 * 1e3:.1f} ms (in process)")


if __name__ == "__main__":
    main()
