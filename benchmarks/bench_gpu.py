"""Batched CE training on a CUDA GPU at paper scale, beside the CPU of the same machine.

    python benchmarks/bench_gpu.py [--batches 64,256,1024] [--iterations 5] [--cpu-iterations 2]

For B ∈ {64, 256, 1024} runs of the paper scenario with the default training variant (``phase-window``:
L = 300 trajectories of N = 100 nodes per run, M = 2 masters), the wall time of one CE iteration
(sample, cost, elite, update; after two warm-up iterations) and the trajectory-steps per second,
counting B·L·N·M per iteration, for

* ``torch on cuda``: the torch engine on the GPU;
* ``kernel on cpu``: the compiled CPU engine (the default), on every core of this machine.

Also prints the GPU's peak allocated memory per B.  Without a CUDA device it says so and exits 0 having
measured nothing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from fleet import fleet_scenario

from training.ce import CETrainer
from training.job import training_job

WARMUP = 2


def iteration_seconds(trainer: CETrainer, iterations: int) -> float:
    """Median wall seconds of ``iterations`` CE iterations after ``WARMUP`` ones (every run kept sampling)."""
    times = []
    for i in range(WARMUP + iterations):
        for st in trainer.status:
            st.stopped = False
        t0 = time.perf_counter()
        trainer.step()  # synchronises the device before it returns
        if i >= WARMUP:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def trainer_on(runs: int, device: str, engine: str) -> CETrainer:
    """A fresh trainer of ``runs`` seeds of the paper scenario (phase-window) with ``engine`` on ``device``."""
    job = training_job(fleet_scenario(2, 3, variant="phase-window"), list(range(runs)), device=device, engine=engine)
    return CETrainer(job.problem, job.spec, job.cost, job.training, job.seeds, job.engine)


def main() -> int:
    """Print the table, or why there is none."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", default="64,256,1024", help="numbers of runs B")
    ap.add_argument("--iterations", type=int, default=5, help="timed GPU iterations per B")
    ap.add_argument("--cpu-iterations", type=int, default=2, help="timed CPU iterations per B")
    args = ap.parse_args()
    if not torch.cuda.is_available():
        print(f"no CUDA device: torch {torch.__version__} (CUDA build {torch.version.cuda}) sees none; nothing measured")
        return 0
    gpu = torch.cuda.get_device_name(0)
    print(f"paper scale, phase-window, L = 300, N = 100, M = 2; GPU {gpu}; CPU {os.cpu_count()} cores, "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| B | GPU ms / iteration | GPU M traj-steps/s | GPU peak MiB | CPU ms / iteration | CPU M traj-steps/s "
          "| GPU / CPU |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for b in (int(v) for v in args.batches.split(",")):
        torch.cuda.reset_peak_memory_stats()
        trainer = trainer_on(b, "cuda", "torch")
        steps = b * trainer.cfg.samples * trainer.problem.steps * trainer.problem.masters
        gpu_s = iteration_seconds(trainer, args.iterations)
        peak_mib = torch.cuda.max_memory_allocated() / 2**20
        del trainer
        cpu_s = iteration_seconds(trainer_on(b, "cpu", "kernel"), args.cpu_iterations)
        print(f"| {b} | {1e3 * gpu_s:.1f} | {steps / gpu_s / 1e6:.1f} | {peak_mib:.0f} | {1e3 * cpu_s:.1f} "
              f"| {steps / cpu_s / 1e6:.1f} | {cpu_s / gpu_s:.1f}x |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
