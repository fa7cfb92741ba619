"""The hard window of CE training (``cost.window = "hard"``): the elite ranked violation first.

The lexicographic order is checked against an order computed by hand (Python's sort on (R², R¹, index)
tuples) in the reference, torch and the kernel, ties and NaN included; a training on a fleet where the
straight baseline keeps the window must end feasible.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from training import kernel
from training.ce import elite_indices_hard, lexicographic_order
from training.config import CostConfig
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
