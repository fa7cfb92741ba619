"""``cenav reproduce`` on a warm numba cache: the training process loads the cached kernels, and only the
missing ones are compiled ahead, in processes of their own (none when the cache holds every kernel)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import pytest

from eval.executor import LOCAL_EXECUTOR, InlineExecutor, Interruption, TaskPool
from training.warmup import GROUPS

#: A pool that runs each task at once in this process (the training process, the compiling processes).
_INLINE = TaskPool(InlineExecutor(), 1, False, LOCAL_EXECUTOR)

#: Prints what ``cached_kernels`` found and what each kernel's dispatcher then holds.
_CACHED = (
    "import json, sys; from training import kernel; from training.warmup import cached_kernels; "
    "names = sys.argv[1:]; held = cached_kernels(names); "
    "print(json.dumps({'held': held, 'signatures': {n: len(getattr(kernel, n).signatures) for n in names}, "
    "'misses': {n: sum(getattr(kernel, n).stats.cache_misses.values()) for n in names}}))"
)


def _python(code: str, cache: Path, *args: str) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    done = subprocess.run(
        [sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, check=False, timeout=600
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_cached_kernels_loads_what_the_cache_holds_and_compiles_nothing(tmp_path: Path) -> None:
    names = ["window_elite", "build_hash"]
    cold = json.loads(_python(_CACHED, tmp_path, *names))
    assert cold == {
        "held": [],
        "signatures": {"window_elite": 0, "build_hash": 0},
        "misses": {"window_elite": 0, "build_hash": 0},
    }
    _python("from training.warmup import compile_kernels; compile_kernels(['window_elite'])", tmp_path)
    warm = json.loads(_python(_CACHED, tmp_path, *names))
    assert warm["held"] == ["window_elite"]
    assert warm["signatures"] == {"window_elite": 1, "build_hash": 0}  # loaded, and only that one
    assert warm["misses"] == {"window_elite": 0, "build_hash": 0}  # nothing compiled


class _Compilers:
    """Stands for ``eval.executor.open_processes`` in ``compile_ahead``: records the groups sent to compile."""

    def __init__(self) -> None:
        self.pools: list[int] = []
        self.groups: list[list[str]] = []

    @contextmanager
    def __call__(self, workers: int) -> Iterator[TaskPool]:
        self.pools.append(workers)
        yield _INLINE

    def warm(self, group: Sequence[str]) -> dict[str, float]:
        self.groups.append(list(group))
        return {}


@pytest.mark.parametrize(
    ("cached", "compiled"),
    [
        (sorted(n for g in GROUPS for n in g), []),  # a warm cache: no compiling process at all
        ([n for n in GROUPS[1] if n != "node_costs"], [["_rollout_tabular"], ["node_costs"]]),
        ([], [list(g) for g in GROUPS]),  # a cold cache: both groups, as before
        (list(GROUPS[0]), [list(GROUPS[1])]),  # the rollout cached: one process for the rest
    ],
)
def test_only_the_kernels_the_cache_lacks_are_compiled_ahead(
    cached: list[str], compiled: list[list[str]], monkeypatch: pytest.MonkeyPatch
) -> None:
    import eval.executor
    import eval.reproduce_tasks as tasks
    from training import warmup

    compilers = _Compilers()
    asked: list[list[str]] = []

    def cached_kernels(names: Sequence[str]) -> list[str]:
        asked.append(list(names))
        return [n for n in names if n in cached]

    monkeypatch.setattr(warmup, "cached_kernels", cached_kernels)
    monkeypatch.setattr(eval.executor, "open_processes", compilers)
    monkeypatch.setattr(tasks, "warm_kernels", compilers.warm)
    monkeypatch.setenv(
        "OMP_WAIT_POLICY", "ACTIVE"
    )  # load_cached_kernels runs here: leave this process as it was
    tasks.compile_ahead(GROUPS, Interruption(), _INLINE)
    assert asked == [[n for g in GROUPS for n in g]]  # the training process is asked about every kernel, once
    assert compilers.groups == compiled
    assert compilers.pools == ([len(compiled)] if compiled else [])


def test_the_training_process_threads_wait_passively_unless_the_user_says(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from training.warmup import passive_waits

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    passive_waits()
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    passive_waits()
    assert os.environ["OMP_WAIT_POLICY"] == "ACTIVE"


def test_only_the_windowed_elite_the_trainings_call_is_compiled_ahead() -> None:
    from eval.scenario import load_scenario
    from training.config import CostConfig
    from training.warmup import groups_for

    everything = sorted(n for g in GROUPS for n in g)
    kept = {
        "paper": groups_for([load_scenario("paper").cost]),
        "soft": groups_for([CostConfig(window="soft", kind="information")]),
        "hard": groups_for([CostConfig(window="hard")]),
        "auto": groups_for([CostConfig()]),  # the information cost decides per problem: both
        "mixed": groups_for([CostConfig(window="soft"), CostConfig(window="hard")]),
    }
    assert sorted(n for g in kept["paper"] for n in g) == [n for n in everything if n != "window_elite_hard"]
    assert kept["paper"] == kept["soft"]
    assert sorted(n for g in kept["hard"] for n in g) == [n for n in everything if n != "window_elite"]
    assert sorted(n for g in kept["auto"] for n in g) == everything
    assert kept["mixed"] == [tuple(g) for g in GROUPS]


#: Runs ``cenav train`` with OMP_WAIT_POLICY unset; prints the variable as torch is first imported.
_TORCH_SEES = """
import os, sys
os.environ.pop("OMP_WAIT_POLICY", None)
class _Watch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" and not getattr(self, "seen", False):
            self.seen = True
            print("at torch import:", os.environ.get("OMP_WAIT_POLICY"), flush=True)
        return None
sys.meta_path.insert(0, _Watch())
from eval.cli import main
sys.exit(main(["train", "paper", "--out", sys.argv[1], "--max-iterations", "1", "--no-progress"]))
"""


def test_cenav_train_lets_its_openmp_threads_sleep_before_torch_starts(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-c", _TORCH_SEES, str(tmp_path / "train")],
        capture_output=True, text=True, check=False, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[0] == "at torch import: PASSIVE"
