"""``cenav reproduce``'s plain-Table-2 comparison is bounded in iterations (its seeds rarely converge)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

import eval.reproduce as reproduce_module
from eval.reproduce import COMPARE_MAX_ITERATIONS, reference_scenario, reproduce
from eval.scenario import load_scenario, with_override
from tests.conftest import SMALL_SCENARIO


def test_the_reference_of_the_paper_is_capped() -> None:
    paper = load_scenario("paper")
    assert paper.training.max_iterations == 2000
    assert reference_scenario(paper).training.max_iterations == COMPARE_MAX_ITERATIONS == 300
    assert reference_scenario(paper, capped=False).training.max_iterations == 2000
    short = with_override(paper, "training.max_iterations", 50)
    assert reference_scenario(short).training.max_iterations == 50  # a cap never raises the count
    assert reference_scenario(paper).mdp == paper.mdp and reference_scenario(paper).training.elite_window == 0


class _Stop(Exception):
    pass


def _caps(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, max_iterations: int | None) -> dict[str, int]:
    """The iteration counts ``reproduce`` hands its two trainings (stopped before they run)."""
    small = tmp_path / "small.toml"
    small.write_text(SMALL_SCENARIO + "\n[training]\nmax_iterations = 5\n", encoding="utf-8")
    caps: dict[str, int] = {}

    def run_tasks(base: Any, main_task: Any, ref_task: Any, *_: Any) -> Any:
        for task in (main_task, ref_task):
            caps[task.desc] = task.scenario.training.max_iterations
        raise _Stop

    monkeypatch.setattr(reproduce_module, "_run_tasks", run_tasks)
    monkeypatch.setattr(reproduce_module, "COMPARE_MAX_ITERATIONS", 4)
    with pytest.raises(_Stop):
        reproduce(tmp_path / "out", seeds=1, train_seeds=1, progress=False, scenario_name=str(small),
                  max_iterations=max_iterations)  # fmt: skip
    return caps


def test_reproduce_trains_the_reference_at_most_the_cap(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert _caps(tmp_path, monkeypatch, None) == {"train phase-window": 5, "train table2": 4}


def test_max_iterations_given_applies_to_both(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert _caps(tmp_path, monkeypatch, 6) == {"train phase-window": 6, "train table2": 6}
