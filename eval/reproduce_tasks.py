"""How ``cenav reproduce`` keeps two cores busy: which task runs where, and in which order.

The reproduction is a handful of tasks.  On a machine whose numba cache is cold, compiling the training
kernels takes a minute of one core, so:

* the training process first loads the kernels numba's disk cache holds (``training.warmup.cached_kernels``,
  which compiles nothing); on a warm cache that is all, and no other process starts;
* two processes compile the missing kernels at once (``training.warmup``: the rollout, and the rest), and end;
* then the training process trains the default variant, then the ``table2`` reference (the kernels loaded
  from numba's cache), shipping each chosen run's policy as it finishes, while the evaluation pool runs the
  methods without a policy (``dr``, ``straight``, ``zigzag``, ``random``) and each shipped policy as soon
  as it is there.

The parent imports neither torch nor numba: the training process alone holds them.  Its OpenMP threads
(numba's parallel loops, torch's) wait for work passively (``OMP_WAIT_POLICY=PASSIVE`` unless the user set
it): the evaluation workers share the cores with them, and a thread that spins between two parallel loops
holds a core a worker needs.  Every mission is the same as in a serial run (a task is one method group on
one seed, and every noise draw is keyed by the seed), and so is every training, so the results do not
depend on this order.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from eval.executor import POLL_S, Interruption, TaskPool
from eval.montecarlo import RunMetrics, evaluate_seed
from eval.scenario import Scenario
from training.warmup import passive_waits


def ship_policy(training_dir: Path, summary: Mapping[str, Any], run: int, dest: Path, stem: str) -> Path:
    """Copy run ``run``'s export to ``dest/<stem>.npz`` and write its own single-run ``dest/<stem>.pt``."""
    import shutil

    from training.checkpoint import load_checkpoint, save_checkpoint, single_run_state

    src = Path(summary["runs"][run]["directory"]) / "policy.npz"
    shutil.copyfile(src, dest / f"{stem}.npz")
    payload = load_checkpoint(training_dir / "policy.pt")
    config = dict(payload["config"])
    config["seeds"] = [config["seeds"][run]]
    save_checkpoint(dest / f"{stem}.pt", single_run_state(payload["trainer"], run), config)
    return dest / f"{stem}.pt"


@dataclass(frozen=True)
class TrainingTask:
    """One training of the reproduction and where its evaluated policy goes.

    Attributes:
        scenario: The scenario trained (a variant applied).
        seeds: Training seeds, batched.
        out_dir: The training's directory.
        dest: Where ``<stem>.pt`` and ``<stem>.npz`` of the chosen run go.
        stem: ``policy`` or ``policy_table2``.
        desc: The progress bar's label.
    """

    scenario: Scenario
    seeds: tuple[int, ...]
    out_dir: Path
    dest: Path
    stem: str
    desc: str


def train_and_ship(task: TrainingTask, device: str, progress: bool, threads: int | None) -> dict[str, Any]:
    """Train ``task`` and ship its chosen run (in the training process); return ``train_variant``'s summary
    with ``chosen_run`` and ``policy`` (the shipped ``.pt``) added."""
    import threading

    passive_waits()
    import torch

    from eval.training_runs import choose_run, train_variant

    # the bars of this process need no lock across processes: tqdm's default one is a multiprocessing
    # semaphore, which a process ended by Ctrl-C (``TaskPool.stop``) would leave for the resource tracker
    tqdm.set_lock(threading.RLock())
    if threads:
        torch.set_num_threads(threads)
    summary = train_variant(task.scenario, task.seeds, task.out_dir, device, progress, task.desc)
    run = choose_run(summary["runs"])
    summary["chosen_run"] = run
    summary["policy"] = ship_policy(task.out_dir, summary, run, task.dest, task.stem)
    return summary


def load_cached_kernels(names: Sequence[str]) -> list[str]:
    """A training-process task: load the kernels of ``names`` that numba's disk cache holds; return the others."""
    from training.warmup import cached_kernels

    passive_waits()
    held = set(cached_kernels(names))
    return [name for name in names if name not in held]


def warm_kernels(group: Sequence[str]) -> dict[str, float]:
    """A pool task: compile one group of training kernels into numba's disk cache (``training.warmup``)."""
    from training.warmup import compile_kernels

    return compile_kernels(group)


def compile_ahead(groups: Sequence[Sequence[str]], interrupted: Interruption, trainer: TaskPool) -> float:
    """Load in ``trainer`` the kernels numba's cache holds; compile the others, what is left of each of
    ``groups`` at once, one process each, and end those processes (what the compiler took stays with them,
    not with the evaluation workers or the trainer); return the wall time, seconds."""
    from eval.executor import open_processes

    start = time.perf_counter()
    names = [name for group in groups for name in group]
    missing = set(_waited(trainer.executor.submit(load_cached_kernels, names), interrupted))
    groups = [left for left in ([n for n in group if n in missing] for group in groups) if left]
    if not groups:
        return time.perf_counter() - start
    with open_processes(len(groups)) as pool:
        try:
            pending = {pool.executor.submit(warm_kernels, list(group)) for group in groups}
            while pending:
                _, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                interrupted.check()
        except BaseException:
            pool.stop()
            raise
    return time.perf_counter() - start


def _waited(future: Future[Any], interrupted: Interruption) -> Any:
    """``future``'s result, Ctrl-C checked every ``POLL_S`` while waiting."""
    pending = {future}
    while pending:
        _, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
        interrupted.check()
    return future.result()


@dataclass
class Overlap:
    """Runs the reproduction's tasks on an evaluation pool and a training process, and waits on them.

    Attributes:
        pool: The evaluation pool (and the kernels' compilers).
        trainer: One process for the trainings.
        interrupted: Ctrl-C, noted by ``eval.executor.deferred_interrupt``; raised between waits.
        progress: Show a bar for the evaluation.
        seconds: When each stage ended, seconds from ``start`` (stages overlap).
        start: When the reproduction started (``time.perf_counter``).
    """

    pool: TaskPool
    trainer: TaskPool
    interrupted: Interruption
    progress: bool
    seconds: dict[str, float] = field(default_factory=dict)
    start: float = field(default_factory=time.perf_counter)
    _evaluations: list[tuple[str, int, Future[dict[str, RunMetrics]]]] = field(default_factory=list)

    def evaluate(self, label: str, scenario: Scenario, methods: Sequence[str], seeds: Sequence[int], policy: Path | None) -> None:
        """Submit ``methods`` on every seed (one task per seed) under ``label``."""
        for seed in seeds:
            future = self.pool.executor.submit(evaluate_seed, scenario, list(methods), seed, policy)
            self._evaluations.append((label, seed, future))

    def train(self, task: TrainingTask, device: str, progress: bool, threads: int | None) -> Future[dict[str, Any]]:
        """Submit a training to the training process."""
        return self.trainer.executor.submit(train_and_ship, task, device, progress, threads)

    def result(self, future: Future[Any], stage: str) -> Any:
        """``future``'s result, waiting with Ctrl-C checked; its stage's wall time noted."""
        self.wait_for([future], stage)
        return future.result()

    def wait_for(self, futures: Sequence[Future[Any]], stage: str) -> None:
        """Wait until ``futures`` are done (Ctrl-C checked every ``POLL_S``); note ``stage``'s end time."""
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            self.interrupted.check()
        for future in futures:
            future.result()  # a task's error, raised here
        if futures and stage not in self.seconds:
            self.seconds[stage] = time.perf_counter() - self.start

    def evaluations(self) -> dict[str, dict[int, dict[str, RunMetrics]]]:
        """Wait for every submitted evaluation; return label → seed → method → slave → run metrics."""
        futures = [f for _, _, f in self._evaluations]
        done = sum(f.done() for f in futures)
        with tqdm(total=len(futures), initial=done, desc="evaluate", unit="run", disable=not self.progress) as bar:
            pending = {f for f in futures if not f.done()}
            while pending:
                finished, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                self.interrupted.check()
                bar.update(len(finished))
        self.seconds["evaluate"] = time.perf_counter() - self.start
        out: dict[str, dict[int, dict[str, RunMetrics]]] = {}
        for label, seed, future in self._evaluations:
            out.setdefault(label, {}).setdefault(seed, {}).update(future.result())
        return out

    def stop(self) -> None:
        """Ctrl-C: end every worker and the training process now."""
        self.pool.stop()
        self.trainer.stop()
