"""Benchmark: what each slave estimator costs per mission, and ``cenav eval`` with the particle filter.

Run: ``python benchmarks/bench_estimators.py [--missions 10] [--seeds 30] [--policy FILE]``.

1. One paper mission (``straight`` masters, three slaves, 100 cycles) in this process, for every filter
   kind on the same seeds: wall and CPU milliseconds per mission, and the CPU the filter adds over dead
   reckoning (CPU time stays meaningful on a shared, loaded machine).
2. The gated EKF's rejected ranges per slave and mission, with 5 % outliers of +50..+200 m and without.
3. ``cenav eval paper --filters pf`` over ``--seeds`` seeds, five methods: ``dr`` and ``straight``,
   ``zigzag``, ``random`` and ``fim`` (``ce`` instead of ``fim`` with ``--policy``) with the particle
   filter; wall (target < 60 s) and CPU seconds over all its processes, beside the load average.

Medians over the missions (``fleet.mission_ms``), so one mission slowed by another job does not move it.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from fleet import load
from fleet import mission_ms as median_mission_ms

KINDS = ("dr", "ekf", "ukf", "pf", "gsf")


def mission_ms(kind: str, missions: int) -> tuple[float, float]:
    """Median (wall, CPU) milliseconds of one in-process paper mission with the slaves running ``kind``."""
    from eval.montecarlo import make_filtered_method
    from eval.scenario import load_scenario

    scenario = load_scenario("paper")
    return median_mission_ms(scenario, make_filtered_method(f"straight[{kind}]", scenario), missions)


def rejected_per_mission(missions: int, gate_probability: float) -> dict[str, float]:
    """Ranges the gated EKF rejects per slave and mission on ``paper`` (straight masters) with 5 %
    outliers of +50..+200 m, and without outliers: ``{"outliers": n, "nominal": n}``."""
    from agents.cores.inproc import InProcessLink
    from agents.cores.slave import SlaveCore
    from channel.acoustic.factory import make_channel
    from channel.coordinator import Coordinator
    from eval.mission import agent_mission, build_mission_cores, plan_for
    from eval.montecarlo import make_filtered_method
    from eval.scenario import load_scenario, with_override

    out = {}
    for label, probability in (("outliers", 0.05), ("nominal", 0.0)):
        scenario = with_override(load_scenario("paper"), "filter.gate_probability", gate_probability)
        scenario = with_override(scenario, "noise.range_outliers.probability", probability)
        method, mission = make_filtered_method("straight[ekf]", scenario), agent_mission(scenario)
        total, slaves = 0, 0
        for seed in range(missions):
            cores = build_mission_cores(mission, method, seed, plan_for(mission, method, seed))
            channel = make_channel(scenario.channel, seed)
            Coordinator(InProcessLink(cores), channel, scenario.mission.steps, scenario.mission.dt).run()
            for core in cores.values():
                if isinstance(core, SlaveCore):
                    total += int(getattr(core.filter, "rejected_ranges", 0))
                    slaves += 1
        out[label] = total / slaves
    return out


def eval_wall_s(seeds: int, policy: Path | None) -> tuple[float, float, int]:
    """Wall and CPU seconds (all its processes) of one ``cenav eval paper --filters pf`` command, and its
    method count."""
    methods = "dr,straight,zigzag,random," + ("ce" if policy else "fim")
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "eval.cli", "eval", "paper", "--methods", methods, "--filters", "pf"]
        cmd += ["--seeds", str(seeds), "--no-progress", "--out", out]
        cmd += ["--policy", str(policy)] if policy else []
        t0, before = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
        return time.perf_counter() - t0, cpu, methods.count(",") + 1


def main() -> None:
    """Print the per-mission cost of every filter and the wall time of the eval command."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--missions", type=int, default=10, help="missions timed per filter")
    ap.add_argument("--seeds", type=int, default=30, help="seeds of the cenav eval run")
    ap.add_argument("--policy", type=Path, help="trained policy: ce instead of fim as the fifth method")
    ap.add_argument("--gate", type=float, default=0.999, help="gate probability of the rejection count")
    args = ap.parse_args()
    cost = {kind: mission_ms(kind, args.missions) for kind in KINDS}
    print(
        f"one paper mission (straight masters, 3 slaves, 100 cycles), median of {args.missions}, load {load()}:"
    )
    base_cpu = cost["dr"][1]
    for kind, (wall_ms, cpu_ms) in cost.items():
        print(
            f"  {kind:4s} {wall_ms:8.1f} ms wall, {cpu_ms:8.1f} ms CPU per mission; "
            f"the filter's CPU over dr: {cpu_ms - base_cpu:8.1f} ms"
        )
    rejected = rejected_per_mission(args.missions, args.gate)
    print(
        f"gated EKF (gate_probability {args.gate:g}), straight masters: {rejected['outliers']:.1f} ranges "
        f"rejected per slave and mission with 5 % outliers, {rejected['nominal']:.1f} without (200 ranges each)"
    )
    wall, cpu, count = eval_wall_s(args.seeds, args.policy)
    print(
        f"cenav eval paper --filters pf: {args.seeds} seeds x {count} methods, {os.cpu_count()} cores, "
        f"load average {load()}: {wall:.1f} s wall (target < 60 s), {cpu:.1f} s CPU"
    )


if __name__ == "__main__":
    main()
