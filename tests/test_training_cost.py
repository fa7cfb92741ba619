"""The cost of eqs. (16)–(18) against hand-computed values, in numpy and torch."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from agents.planning.policy import StateSpec, pair_geometry
from training.config import CostConfig
from training.cost import angle_cost, angle_quality, distance_cost, distance_penalty, node_costs

COST = CostConfig(kind="paper")
PAIR = ((0, 1),)


def _geometry(masters: list[tuple[float, float]], slaves: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    spec = StateSpec(masters=len(masters), slaves=len(slaves))
    m, s = np.array(masters, dtype=float), np.array(slaves, dtype=float)
    return pair_geometry(m[:, 0], m[:, 1], s[:, 0], s[:, 1], spec)


def test_equal_ranges_at_right_angles_give_full_quality_and_no_angle_cost() -> None:
    ranges, cos_abs = _geometry([(300.0, 0.0), (0.0, 300.0)], [(0.0, 0.0)])
    assert ranges[:, 0] == pytest.approx([300.0, 300.0])
    assert cos_abs[0, 0] == pytest.approx(0.0, abs=1e-15)
    assert angle_quality(np.array(1.0), np.array(0.0)) == pytest.approx(1.0)  # ζ = 1, Δθ = 90° → D = 1
    assert angle_cost(ranges, cos_abs, PAIR, COST.k) == pytest.approx(0.0, abs=1e-12)


def test_collinear_slave_costs_k() -> None:
    ranges, cos_abs = _geometry([(-200.0, 0.0), (300.0, 0.0)], [(0.0, 0.0)])
    assert cos_abs[0, 0] == pytest.approx(1.0)
    assert angle_cost(ranges, cos_abs, PAIR, COST.k) == pytest.approx(COST.k)


def test_quality_by_hand() -> None:
    # ζ = 2, Δθ = 60°: D = 2·2·sin60 / (4 + 1 + sqrt(16 + 2·4·cos120 + 1)) = 3.4641 / (5 + sqrt(13))
    expected = 4.0 * math.sin(math.radians(60.0)) / (5.0 + math.sqrt(13.0))
    assert angle_quality(np.array(2.0), np.array(math.cos(math.radians(60.0)))) == pytest.approx(expected)
    # ζ = 1: D = tan(Δθ/2) for Δθ in [0, 90°]
    assert angle_quality(np.array(1.0), np.array(math.cos(math.radians(40.0)))) == pytest.approx(
        math.tan(math.radians(20.0))
    )


@given(st.floats(0.01, 100.0), st.floats(0.0, 1.0))
def test_quality_is_in_unit_interval_and_symmetric_in_the_ratio(ratio: float, cos_abs: float) -> None:
    d = float(angle_quality(np.array(ratio), np.array(cos_abs)))
    assert -1e-12 <= d <= 1.0 + 1e-12
    assert d == pytest.approx(float(angle_quality(np.array(1.0 / ratio), np.array(cos_abs))), abs=1e-9)


@given(st.floats(0.01, 100.0))
def test_quality_at_right_angles_is_the_smaller_ratio(ratio: float) -> None:
    assert float(angle_quality(np.array(ratio), np.array(0.0))) == pytest.approx(min(ratio, 1.0 / ratio))


@pytest.mark.parametrize("r", [100.0, 100.0001, 400.0, 699.999])
def test_range_in_the_fit_band_costs_nothing(r: float) -> None:
    assert distance_penalty(np.array([r]), COST)[0] == 0.0


def test_distance_branches_by_hand() -> None:
    r = np.array([99.0, 50.0, 701.0, 702.0, 0.0, 5000.0])
    expected = [
        50.0 * (math.e - 1.0),
        50.0 * (math.exp(50.0) - 1.0),  # exponent r_min − r = 50 sits at the clip
        50.0 * (math.e - 1.0),
        50.0 * (math.exp(2.0) - 1.0),
        50.0 * (math.exp(50.0) - 1.0),  # clipped (e^100 unclipped)
        50.0 * (math.exp(50.0) - 1.0),  # clipped (e^4300 would overflow)
    ]
    np.testing.assert_allclose(distance_penalty(r, COST), expected, rtol=1e-12)


def test_beyond_a_finite_r_max_costs_the_clipped_maximum() -> None:
    cost = CostConfig(kind="paper", r_max_m=800.0)
    assert distance_penalty(np.array([800.0]), cost)[0] == pytest.approx(50.0 * (math.exp(50.0) - 1.0))
    assert distance_penalty(np.array([750.0]), cost)[0] == pytest.approx(50.0 * (math.exp(50.0) - 1.0))
    assert distance_penalty(np.array([801.0]), cost)[0] == pytest.approx(50.0 * (math.exp(50.0) - 1.0))
    assert distance_penalty(np.array([710.0]), cost)[0] == pytest.approx(50.0 * (math.exp(10.0) - 1.0))


def test_distance_cost_sums_every_pair() -> None:
    ranges = np.array([[99.0, 400.0], [701.0, 300.0]])  # (M=2, S=2)
    assert distance_cost(ranges, COST) == pytest.approx(2 * 50.0 * (math.e - 1.0))


def test_nan_geometry_costs_infinity() -> None:
    r1, r2 = node_costs(np.array([[np.nan], [300.0]]), np.array([[0.0]]), PAIR, COST)
    assert r1 == math.inf or r2 == math.inf


def test_one_master_has_no_angle_cost() -> None:
    assert angle_cost(np.array([[300.0, 20.0]]), np.zeros((0, 2)), (), COST.k) == 0.0


def test_torch_cost_equals_numpy() -> None:
    rng = np.random.default_rng(5)
    ranges = rng.uniform(0.0, 1500.0, size=(50, 2, 3))
    cos_abs = rng.uniform(0.0, 1.0, size=(50, 1, 3))
    n1, n2 = node_costs(ranges, cos_abs, PAIR, COST)
    t1, t2 = node_costs(torch.as_tensor(ranges), torch.as_tensor(cos_abs), PAIR, COST, xp=torch)
    np.testing.assert_allclose(t1.numpy(), n1, rtol=1e-12)
    np.testing.assert_allclose(t2.numpy(), n2, rtol=1e-12)
