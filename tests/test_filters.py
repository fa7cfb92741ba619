"""Slave estimators: the EKF's covariance stays SPD; ranges pull the estimate; DR ignores them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.estimation.filters import DeadReckoningFilter, RangeEkf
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
    assert resolve_filter("ekf") is RangeEkf
    assert resolve_filter("agents.estimation.filters:DeadReckoningFilter") is DeadReckoningFilter
    with pytest.raises(BadInput, match="not known"):
        resolve_filter("kalman9000")
    with pytest.raises(BadInput, match="cannot import"):
        resolve_filter("nope.module:Thing")
