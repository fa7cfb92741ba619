"""Benchmark: distributed missions over Zenoh (one OS process per agent plus the coordinator).

Run: ``python benchmarks/bench_distributed.py [--repeat 3] [--agents 5,20,50,100] [--steps 20]``.

1. The paper mission (6 processes) in distributed mode, wall time of ``run_distributed`` with start-up
   (interpreters, Zenoh sessions, joining) and shut-down included (target: ≤ 10 s), next to the same
   mission in process.
2. The coordinator's cost per simulated step with 5, 20, 50 and 100 agents (2 masters, the rest slaves,
   every ping delivered to every other agent): wall and CPU time of the coordinator per step, and the same
   divided by the number of agents.  Growth no worse than linear means the per-agent figures do not grow.

Prints the machine load too: on a shared 2-core machine, compare figures taken at similar load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from eval.distributed import run_distributed
from eval.methods import make_method
from eval.mission import run_inproc
from eval.scenario import Scenario, from_dict, load_scenario, to_dict


def scenario_with(agents: int, steps: int) -> Scenario:
    """The paper scenario with 2 masters and ``agents - 2`` slaves on a grid, ``steps`` cycles."""
    data = to_dict(load_scenario("paper"))
    template = data["slaves"][0]
    data["slaves"] = [
        template | {"name": f"slave{i + 1}", "start": [-300.0 + 60.0 * (i % 10), 60.0 * (i // 10)]}
        for i in range(agents - 2)
    ]
    data["mission"]["steps"] = steps
    data["name"] = f"bench{agents}"
    return from_dict(data, f"bench{agents}")


def load() -> str:
    """The 1-minute load average."""
    return f"{os.getloadavg()[0]:.2f}"


def paper_wall(repeat: int) -> None:
    """Time the paper mission, distributed and in process."""
    paper = load_scenario("paper")
    walls, phases = [], []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            run_distributed(paper, "zigzag", 0, Path(out))
            walls.append(time.perf_counter() - t0)
            summary = json.loads((Path(out) / "distributed.json").read_text())
            phases.append((summary["startup_s"], summary["mission_s"], summary["coordinator_cpu_s"]))
    t0 = time.perf_counter()
    run_inproc(paper, make_method("zigzag", paper), 0)
    inproc = time.perf_counter() - t0
    print(f"paper mission, distributed (6 processes), load {load()}:")
    print(f"  wall incl. start-up and shut-down: min {min(walls):.2f} s, median {statistics.median(walls):.2f} s "
          f"over {repeat} (target <= 10 s)")
    best = min(range(repeat), key=lambda i: walls[i])
    print(f"  of which (best run): agents joining after the coordinator listened {phases[best][0]:.2f} s, "
          f"mission {phases[best][1]:.2f} s, coordinator CPU {phases[best][2]:.2f} s")
    print(f"  in process: {inproc:.2f} s")


def step_cost(agent_counts: list[int], steps: int) -> None:
    """Coordinator cost per simulated step for each agent count."""
    print(f"coordinator cost per simulated step ({steps} steps, 2 masters pinging every step):")
    print("  agents  processes  round trips/step  wall ms/step  CPU ms/step  wall ms/agent/step  CPU ms/agent/step"
          "  wall us/round trip  start-up s  load")
    for n in agent_counts:
        scenario = scenario_with(n, steps)
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            result = run_distributed(scenario, "zigzag", 0, Path(out), startup_timeout_s=600.0, reply_timeout_s=60.0)
            total = time.perf_counter() - t0
            summary = json.loads((Path(out) / "distributed.json").read_text())
        trips = (len(result.deliveries) + n * (steps + 2)) / (steps + 1)  # deliveries, ticks and finish
        wall_ms = 1000.0 * summary["mission_s"] / (steps + 1)
        cpu_ms = 1000.0 * summary["coordinator_cpu_s"] / (steps + 1)
        print(f"  {n:6d}  {n + 1:9d}  {trips:16.0f}  {wall_ms:12.2f}  {cpu_ms:11.2f}  {wall_ms / n:18.3f}"
              f"  {cpu_ms / n:17.3f}  {1000.0 * wall_ms / trips:18.0f}  {summary['startup_s']:10.1f}  {load()}"
              f"   (whole run {total:.1f} s)")


def main() -> None:
    """Run both benchmarks."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3, help="paper-mission repetitions")
    ap.add_argument("--agents", default="5,20,50,100", help="agent counts for the per-step cost")
    ap.add_argument("--steps", type=int, default=20, help="simulated steps for the per-step cost")
    args = ap.parse_args()
    paper_wall(args.repeat)
    step_cost([int(n) for n in args.agents.split(",")], args.steps)


if __name__ == "__main__":
    main()
