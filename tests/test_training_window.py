"""The hard window of CE training (``cost.window = "hard"``): the elite ranked violation first.

The lexicographic order is checked against an order computed by hand (Python's sort on (R², R¹, index)
tuples) in the reference, torch and the kernel, ties and NaN included; ``window = "auto"`` is decided by
whether a baseline plan keeps the window.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
import torch

from eval.scenario import Scenario
from training import kernel
from training.ce import elite_indices_hard, lexicographic_order
from training.config import CostConfig
from training.feasibility import baseline_feasibility
from training.job import training_job, training_problem
from training.reference import lexicographic_order as reference_order


def _by_hand(first: np.ndarray, second: np.ndarray) -> list[int]:
    def key(v: float) -> float:
        return math.inf if math.isnan(v) else (np.finfo(float).max if v == math.inf else v)

    return sorted(range(len(first)), key=lambda i: (key(first[i]), key(second[i]), i))


def _values(seed: int, n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    first = rng.integers(0, 4, n).astype(float) * 50.0  # many ties in R² (a violation of 0, 1, 2, 3 m)
    second = rng.integers(0, 6, n).astype(float)  # ties in R¹ too
    first[3], second[5], first[7], second[7] = math.nan, math.inf, math.inf, math.nan
    return first, second


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lexicographic_order_by_hand(seed: int) -> None:
    first, second = _values(seed)
    want = _by_hand(first, second)
    assert reference_order(first, second).tolist() == want
    assert lexicographic_order(torch.tensor(first), torch.tensor(second)).tolist() == want


def test_hard_elite_prefers_less_violation_whatever_the_information() -> None:
    r2 = torch.tensor([[0.0, 50.0, 0.0, 100.0, 0.0]])
    r1 = torch.tensor([[1e6, 1.0, 2e6, 0.5, 3e6]])
    order, eta = elite_indices_hard(r1, r2, 3)
    assert order.tolist() == [[0, 2, 4]]  # every feasible one first, the cheapest information first among them
    assert float(eta[0]) == 3e6  # η: the total cost of the last elite


def test_kernel_windowed_hard_elite_by_hand() -> None:
    rng = np.random.default_rng(3)
    n, b, samples, elite, window = 6, 2, 25, 7, 3
    r2 = rng.integers(0, 3, (n, b, samples)).astype(float)
    r1 = rng.integers(0, 4, (n, b, samples)).astype(float)
    r1[2, 1, 4] = math.nan
    out = np.empty((n, b, elite), dtype=np.int64)
    kernel.run_window_elite_hard(r2, r1, window, out)
    for k in range(n):
        for run in range(b):
            w2 = r2[k : k + window, run].sum(axis=0)
            w1 = r1[k : k + window, run].sum(axis=0)
            assert out[k, run].tolist() == _by_hand(w2, w1)[:elite], (k, run)


def test_window_auto_is_hard_for_the_information_cost_only() -> None:
    assert CostConfig(kind="information").hard_window
    assert not CostConfig(kind="paper").hard_window
    assert CostConfig(kind="paper", window="hard").hard_window
    assert not CostConfig(kind="information", window="soft").hard_window


def test_a_job_decides_auto_by_the_baselines(paper: Scenario) -> None:
    """``window = "auto"`` of the information cost: hard where a baseline keeps the window, else soft."""
    info = msgspec.structs.replace(paper, cost=msgspec.structs.replace(paper.cost, kind="information"))
    wide = msgspec.structs.replace(info, cost=msgspec.structs.replace(info.cost, r_min_m=0.0, r_fit_m=5000.0))
    problem, _ = training_problem(wide)
    assert any(b["feasible"] for b in baseline_feasibility(problem, wide.cost).values())  # straight keeps 5 km
    assert training_job(wide, [0]).cost.window == "hard"
    tight = msgspec.structs.replace(info, cost=msgspec.structs.replace(info.cost, r_fit_m=150.0))
    problem, _ = training_problem(tight)
    assert not any(b["feasible"] for b in baseline_feasibility(problem, tight.cost).values())
    assert training_job(tight, [0]).cost.window == "soft"
    assert training_job(paper, [0]).cost == paper.cost  # the paper's cost: untouched
    chosen = msgspec.structs.replace(tight, cost=msgspec.structs.replace(tight.cost, window="hard"))
    assert training_job(chosen, [0]).cost.window == "hard"  # an explicit window is kept
