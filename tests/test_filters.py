"""Slave estimators: the EKF's covariance stays SPD; ranges pull the estimate; DR ignores them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.config import FilterConfig
from agents.cores.factory import make_filter
from agents.estimation.filters import DeadReckoningFilter, RangeEkf
from agents.estimation.gating import GatedRangeEkf
from agents.models.kinematics import odometry_covariance_m2, range_m
from agents.registry import resolve_filter
from channel.common.errors import BadInput

coord = st.floats(-2000.0, 2000.0, allow_nan=False)
predict_op = st.tuples(st.just("p"), st.floats(0.0, 60.0), st.floats(-4.0, 4.0))
update_op = st.tuples(st.just("u"), st.tuples(coord, coord), st.floats(0.0, 3000.0))


@settings(max_examples=80, deadline=None)
@given(st.lists(st.one_of(predict_op, update_op), min_size=1, max_size=40))
def test_covariance_stays_symmetric_positive_definite(ops: list[tuple]) -> None:
    ekf = RangeEkf(np.zeros(2), np.eye(2))
    for op in ops:
        if op[0] == "p":
            d, h = op[1], op[2]
            ekf.predict(np.array([d * np.cos(h), d * np.sin(h)]), odometry_covariance_m2(d, h, 15.0, 0.5))
        else:
            ekf.update_range(op[2], np.array(op[1]), 64.0)
        p = ekf.covariance_m2
        assert np.allclose(p, p.T, atol=1e-6 * max(1.0, np.abs(p).max()))
        assert np.linalg.eigvalsh(p).min() > 0.0
        assert np.all(np.isfinite(ekf.position_m))


def test_noise_free_ranges_pull_the_estimate_to_the_truth() -> None:
    truth = np.array([100.0, 50.0])
    ekf = RangeEkf(truth + np.array([40.0, -30.0]), np.eye(2) * 50.0**2)
    beacons = [np.array([-300.0, 0.0]), np.array([300.0, -200.0]), np.array([0.0, 400.0])]
    for _ in range(5):
        for b in beacons:
            ekf.update_range(range_m(truth, b), b, 1.0)
    assert np.linalg.norm(ekf.position_m - truth) < 0.5
    assert np.trace(ekf.covariance_m2) < 2.0


def test_offset_moves_the_measurement_point() -> None:
    truth = np.array([0.0, 0.0])
    offset = np.array([10.0, 0.0])
    beacon = np.array([0.0, 100.0])
    ekf = RangeEkf(truth, np.eye(2))
    ekf.update_range(range_m(truth + offset, beacon), beacon, 1.0, offset_m=offset)
    assert np.allclose(ekf.position_m, truth, atol=1e-9)


def test_dead_reckoning_ignores_ranges() -> None:
    dr = DeadReckoningFilter(np.zeros(2), np.eye(2))
    dr.predict(np.array([3.0, 4.0]), np.eye(2))
    dr.update_range(1000.0, np.array([0.0, 0.0]), 1.0)
    assert np.allclose(dr.position_m, [3.0, 4.0]) and np.allclose(dr.covariance_m2, 2 * np.eye(2))


def test_registry_resolves_names_and_module_paths() -> None:
    assert resolve_filter("ekf") is GatedRangeEkf
    assert resolve_filter("agents.estimation.filters:DeadReckoningFilter") is DeadReckoningFilter
    with pytest.raises(BadInput, match="not known"):
        resolve_filter("kalman9000")
    with pytest.raises(BadInput, match="cannot import"):
        resolve_filter("nope.module:Thing")


def test_the_default_ekf_is_the_plain_ekf_bit_for_bit() -> None:
    """``filter.kind = "ekf"`` with the default (open) gate fuses every range exactly as ``RangeEkf``."""
    config = FilterConfig()
    assert (config.kind, config.gate_probability) == ("ekf", 1.0)
    start, p0 = np.array([5.0, -3.0]), np.eye(2) * 20.0**2
    built = make_filter(config, start, p0, np.random.default_rng(0))
    assert isinstance(built, GatedRangeEkf)
    plain = RangeEkf(start, p0)
    rng = np.random.default_rng(7)
    beacons = [np.array([-400.0, 100.0]), np.array([350.0, 250.0])]
    for k in range(60):
        increment = np.array([12.0 * np.cos(0.1 * k), 12.0 * np.sin(0.1 * k)])
        q = odometry_covariance_m2(12.0, 0.1 * k, 1.5, 0.05)
        ranges = [range_m(start + increment * (k + 1), b) + rng.normal(0.0, 40.0) for b in beacons]
        offset = rng.normal(0.0, 3.0, 2) if k % 3 == 0 else None
        for filt in (built, plain):
            filt.predict(increment, q)
            for r, b in zip(ranges, beacons, strict=True):
                filt.update_range(r, b, 64.0, offset_m=offset)
        assert np.array_equal(built.position_m, plain.position_m)
        assert np.array_equal(built.covariance_m2, plain.covariance_m2)
    assert built.rejected_ranges == 0 and built.gate.accepted == 120
