"""CE training speed at paper scale, and convergence over many training seeds.

Speed: for B ∈ {1, 8, 64} batched runs and 1 and 2 torch threads, the wall time of a whole CE iteration
(sample L = 300 trajectories of N = 100 nodes per run, cost them, select the elite, update), its CPU time
(every thread of the process: the figure to compare on a loaded machine) and the trajectory-steps per
second, counting B·L·N·M per iteration (M = 2 masters), on the paper scenario.

    python benchmarks/bench_training.py                       # speed table (CPU)
    python benchmarks/bench_training.py --device cuda          # the same on a GPU, if torch sees one
    python benchmarks/bench_training.py --engine torch         # the CPU with tensor operations, not the compiled loop
    python benchmarks/bench_training.py --convergence 10       # 10 training seeds of each variant
    python benchmarks/bench_training.py --convergence 10 --variant table2 --set mdp.time_bins=100
                                                               # ... of a variant with extra overrides (ablations)

Every speed table ends with the plain numpy reference CE (``training.reference.ce_iteration``, the
engines' oracle) timed on the same variant at B = 1, and the ratio of the engine's median B = 1 iteration
to it (``--reference-iterations 0`` skips it).

The speed target is ≥ 10 M trajectory-steps/s on the 2-core CPU, i.e. ≤ 6 ms per CE iteration.
The machine load (``os.getloadavg``) is printed beside every figure: re-run when it is high.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from agents.planning.planners import planning_problem
from agents.planning.policy import state_spec
from eval.scenario import Scenario, load_scenario, parse_override_values, with_override
from eval.training_runs import VARIANTS, apply_variant
from training import reference
from training.ce import CETrainer, torch_seed
from training.config import ENGINE_NAMES
from training.engine import Engine


def scenario_of(variant: str, overrides: list[str]) -> Scenario:
    """The paper scenario with the variant's and the extra ``KEY=VALUE`` overrides."""
    sc = apply_variant(load_scenario("paper"), VARIANTS[variant])
    for item in overrides:
        key, _, value = item.partition("=")
        sc = with_override(sc, key, parse_override_values(value)[0])
    return sc


def trainer_for(scenario: Scenario, runs: int, device: str, engine: str = "auto") -> CETrainer:
    """A fresh trainer of ``runs`` seeds on ``scenario``."""
    problem = planning_problem(scenario.mission, scenario.masters, scenario.slaves, scenario.mdp)
    spec = state_spec(scenario.mdp, len(scenario.masters), len(scenario.slaves), scenario.mission.steps)
    return CETrainer(problem, spec, scenario.cost, scenario.training, list(range(runs)), Engine.choose(engine, device))


def time_iterations(trainer: CETrainer, warmup: int, iterations: int) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of each of ``iterations`` CE iterations after ``warmup`` ones (stopped runs keep sampling)."""
    for _ in range(warmup):
        trainer.step()
    walls, cpus = [], []
    for _ in range(iterations):
        for st in trainer.status:  # keep every run sampling so the batch stays B wide
            st.stopped = False
        start, cpu = time.perf_counter(), time.process_time()
        trainer.step()
        if trainer.device.type == "cuda":
            torch.cuda.synchronize()
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - cpu)
    return walls, cpus


def reference_seconds(scenario: Scenario, iterations: int) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of each of ``iterations`` iterations of the plain numpy reference CE, one run, seed 0."""
    problem = planning_problem(scenario.mission, scenario.masters, scenario.slaves, scenario.mdp)
    spec = state_spec(scenario.mdp, len(scenario.masters), len(scenario.slaves), scenario.mission.steps)
    policy = reference.ReferencePolicy(spec.masters, int(problem.actions_rps.size))
    g = torch.Generator().manual_seed(torch_seed(0))
    shape = (problem.steps, scenario.training.samples, len(problem.master_names))
    walls, cpus = [], []
    for m in range(iterations):
        uniforms = torch.rand(shape, generator=g, dtype=torch.float64).numpy()
        start, cpu = time.perf_counter(), time.process_time()
        reference.ce_iteration(problem, spec, scenario.cost, scenario.training, policy, uniforms, m)
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - cpu)
    return walls, cpus


def speed(
    variant: str, device: str, batches: list[int], threads: list[int], iterations: int, sets: list[str], engine: str,
    reference_iterations: int = 3,
) -> None:  # fmt: skip
    """Print the speed table of one variant, then the numpy reference's iteration and the speed-up over it."""
    sc = scenario_of(variant, sets)
    n, samples, m = sc.mission.steps, sc.training.samples, len(sc.masters)
    print(f"variant {variant}: L={samples}, N={n}, M={m}, device {device}, engine {engine}")
    print("| threads | B | ms / iteration (median) | ms / iteration per run | M trajectory-steps/s | CPU ms / iteration | load |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    single: tuple[float, float] | None = None  # the fastest B = 1 median (wall, CPU) over the thread counts
    for t in threads:
        torch.set_num_threads(t)
        for b in batches:
            trainer = trainer_for(sc, b, device, engine)
            its = max(3, iterations // b) if device == "cpu" else iterations
            times, cpus = time_iterations(trainer, warmup=20 if b <= 8 else 8, iterations=its)
            med, cpu = statistics.median(times), statistics.median(cpus)
            rate = b * samples * n * m / med / 1e6
            print(
                f"| {t} | {b} | {1e3 * med:.1f} | {1e3 * med / b:.2f} | {rate:.1f} | {1e3 * cpu:.1f} "
                f"| {os.getloadavg()[0]:.2f} |"
            )
            if b == 1 and (single is None or med < single[0]):
                single = (med, cpu)
    if reference_iterations > 0 and single is not None:
        walls, cpus = reference_seconds(sc, reference_iterations)
        ref, ref_cpu = statistics.median(walls), statistics.median(cpus)
        print(
            f"numpy reference CE (training.reference, B = 1): {1e3 * ref:.0f} ms / iteration ({1e3 * ref_cpu:.0f} ms CPU); "
            f"{engine} engine at B = 1: {1e3 * single[0]:.1f} ms ({1e3 * single[1]:.1f} ms CPU): "
            f"{ref / single[0]:.0f}x faster in wall time, {ref_cpu / single[1]:.0f}x in CPU time "
            f"(load {os.getloadavg()[0]:.2f})"
        )


def convergence(variant: str, seeds: int, device: str, sets: list[str]) -> None:
    """Train ``seeds`` seeds of a variant (batched) and print how many converged with distance cost 0."""
    sc = scenario_of(variant, sets)
    trainer = trainer_for(sc, seeds, device)
    start = time.perf_counter()
    trainer.train()
    seconds = time.perf_counter() - start
    _, r1, r2 = trainer.greedy()
    ok = 0
    print(f"variant {variant} {' '.join(sets)}: {seeds} seeds batched, {trainer.iteration} iterations, {seconds:.1f} s")
    print("| seed | iterations | stop rule | greedy angle cost | greedy distance cost |")
    print("| --- | --- | --- | --- | --- |")
    for b, st in enumerate(trainer.status):
        good = st.converged and float(r2[b, 0]) == 0.0
        ok += good
        print(f"| {st.seed} | {st.iterations} | {st.converged} | {float(r1[b, 0]):.1f} | {float(r2[b, 0]):.3g} |")
    print(f"converged with distance cost 0: {ok}/{seeds}")


def main() -> None:
    """Parse flags and run."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--engine", default="auto", choices=ENGINE_NAMES, help="rollout engine (auto: compiled on the CPU)")
    p.add_argument("--variant", action="append", choices=sorted(VARIANTS), help="default: every variant")
    p.add_argument("--batches", default="1,8,64")
    p.add_argument("--threads", default="1,2")
    p.add_argument("--iterations", type=int, default=40, help="timed iterations at B = 1 (fewer for larger B)")
    p.add_argument("--convergence", type=int, metavar="SEEDS", help="convergence study instead of speed")
    p.add_argument("--reference-iterations", type=int, default=3, help="numpy reference iterations (0: skip)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="extra scenario override")
    args = p.parse_args()
    variants = args.variant or sorted(VARIANTS)
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs, load {os.getloadavg()}")
    if args.device == "cpu" and args.engine != "torch":
        import numba

        from training.rollout import kernel_threads

        kernel_threads()  # start numba's thread pool (keeping torch's thread count) to learn its layer
        print(f"numba {numba.__version__}, threading layer {numba.threading_layer()}")
    if args.device == "cuda":
        print(f"GPU: {torch.cuda.get_device_name()}")
    for v in variants:
        if args.convergence:
            convergence(v, args.convergence, args.device, args.set)
        else:
            batches = [int(b) for b in args.batches.split(",")]
            threads = [int(t) for t in args.threads.split(",")]
            speed(v, args.device, batches, threads, args.iterations, args.set, args.engine, args.reference_iterations)


if __name__ == "__main__":
    main()
