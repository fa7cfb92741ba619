"""The batched information recursion: closed forms against numpy's linear algebra, and the PCRLB."""

from __future__ import annotations

import numpy as np
import pytest

from agents.estimation import information as info
from agents.models.kinematics import odometry_covariance_m2, range_jacobian
from eval.bound import pcrlb_position_std_m


def _spd(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Random symmetric positive definite matrices (..., 2, 2) with eigenvalues in [0.01, 100]."""
    angle = rng.uniform(0.0, np.pi, shape)
    eig = 10.0 ** rng.uniform(-2.0, 2.0, (*shape, 2))
    c, s = np.cos(angle), np.sin(angle)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    return rot @ (eig[..., :, None] * np.swapaxes(rot, -1, -2))


def test_closed_forms_equal_linear_algebra() -> None:
    rng = np.random.default_rng(1)
    j, q = _spd(rng, (4, 3)), _spd(rng, (4, 3))
    sj, sq = info.sym2(j), info.sym2(q)
    assert np.allclose(info.matrix(sj), j)
    assert np.allclose(info.determinant(sj), np.linalg.det(j))
    assert np.allclose(info.matrix(info.inverse(sj)), np.linalg.inv(j))
    expected = np.linalg.inv(q + np.linalg.inv(j))
    assert np.allclose(info.matrix(info.predict(sj, sq)), expected, rtol=1e-10)
    assert np.allclose(info.trace_of_inverse_m2(sj), np.trace(np.linalg.inv(j), axis1=-2, axis2=-1))
    assert np.allclose(info.negative_log_determinant(sj), -np.log(np.linalg.det(j)))
    assert np.allclose(
        info.largest_eigenvalue_of_inverse_m2(sj), np.linalg.eigvalsh(np.linalg.inv(j))[..., -1], rtol=1e-12
    )


def test_the_largest_eigenvalue_of_the_inverse_survives_a_nearly_singular_information() -> None:
    """One strong direction (a single range, 1/σ_r² = 1/64 m⁻²) and a weak one (1e-9 m⁻²) at 30°: λ_max(J⁻¹)
    is 1/1e-9 to twelve digits, where (a + c)/2 − √(…) loses every digit of the weak eigenvalue."""
    angle = np.radians(30.0)
    u, v = np.array([np.cos(angle), np.sin(angle)]), np.array([-np.sin(angle), np.cos(angle)])
    j = np.outer(u, u) / 64.0 + 1e-9 * np.outer(v, v)
    assert info.largest_eigenvalue_of_inverse_m2(info.sym2(j)) == pytest.approx(1e9, rel=1e-6)
    assert info.largest_eigenvalue_of_inverse_m2(info.sym2(np.diag([4.0, 0.25]))) == pytest.approx(4.0, rel=1e-15)


def test_range_information_is_p_h_ht_over_variance() -> None:
    slave = np.array([[30.0, 40.0], [0.0, 0.0], [5.0, 5.0]])
    master = np.array([[0.0, 0.0], [0.0, -200.0], [5.0, 5.0]])  # the last pair coincides
    terms = info.range_information(slave, master, 8.0, np.array([1.0, 0.5, 1.0]))
    assert np.allclose(info.matrix(terms)[0], np.outer([0.6, 0.8], [0.6, 0.8]) / 64.0)
    assert np.allclose(info.matrix(terms)[1], np.array([[0.0, 0.0], [0.0, 0.5 / 64.0]]))
    assert np.all(info.matrix(terms)[2] == 0.0)
    for k in range(2):  # the same unit vector as the filters' range Jacobian
        h = range_jacobian(slave[k], master[k])
        assert np.allclose(info.matrix(terms)[k], [1.0, 0.5][k] * (h.T @ h) / 64.0)


def test_two_orthogonal_ranges_after_a_cycle_without_odometry_noise() -> None:
    # J = 1 m⁻² at launch, no odometry noise, ranges along x and y with σ = 8 m: J₁ = (1 + 1/64)·I
    ranges = info.range_information(np.zeros(2), np.array([[-500.0, 0.0], [0.0, 300.0]]), 8.0)
    summed = info.Sym2(*(np.sum(p) for p in ranges))
    j = info.information_step(info.sym2(np.eye(2)), info.sym2(np.zeros((2, 2))), summed)
    assert np.allclose(info.matrix(j), np.eye(2) * (1.0 + 1.0 / 64.0))
    assert float(info.trace_of_inverse_m2(j)) == pytest.approx(2.0 / (1.0 + 1.0 / 64.0))


def _textbook_bound_m(
    slave_m: np.ndarray, masters_m: np.ndarray, heard: np.ndarray, sigmas: tuple[float, float, float, float]
) -> np.ndarray:
    """sqrt(trace J_k⁻¹) at nodes 1..N with np.linalg, one slave; masters (K, N+1, 2); heard (N, K) bool."""
    initial, dist, head, rng_std = sigmas
    j = np.eye(2) / initial**2
    out = []
    for k in range(1, len(slave_m)):
        step = slave_m[k] - slave_m[k - 1]
        q = odometry_covariance_m2(float(np.hypot(*step)), float(np.arctan2(step[1], step[0])), dist, head)
        j = np.linalg.inv(q + np.linalg.inv(j))
        for i in np.flatnonzero(heard[k - 1]):
            h = range_jacobian(slave_m[k], masters_m[i, k])
            j = j + h.T @ h / rng_std**2
        out.append(np.sqrt(np.trace(np.linalg.inv(j))))
    return np.array(out)


def test_the_recursion_is_the_pcrlb_of_eval_bound() -> None:
    """The batched recursion, a batch of (candidate, slave) geometries at once, equals eval.bound's PCRLB."""
    rng = np.random.default_rng(7)
    steps, candidates, slaves, masters = 12, 3, 2, 2
    sigmas = (1.0, 15.0, 0.5, 8.0)
    slave_m = np.cumsum(rng.normal(20.0, 5.0, (slaves, steps + 1, 2)), axis=1)
    master_m = rng.uniform(-600.0, 600.0, (candidates, masters, steps + 1, 2))
    heard = rng.random((candidates, slaves, steps, masters)) < 0.7  # which ranges were received
    # batched: components of shape (candidates, slaves)
    j = info.sym2(np.broadcast_to(np.eye(2) / sigmas[0] ** 2, (candidates, slaves, 2, 2)))
    batched = np.empty((candidates, slaves, steps))
    for k in range(1, steps + 1):
        step = slave_m[:, k] - slave_m[:, k - 1]
        q = np.stack(
            [
                odometry_covariance_m2(float(np.hypot(*d)), float(np.arctan2(d[1], d[0])), 15.0, 0.5)
                for d in step
            ]
        )
        terms = info.range_information(
            slave_m[None, :, None, k], master_m[:, None, :, k], sigmas[3], heard[:, :, k - 1].astype(float)
        )  # (candidates, slaves, masters)
        j = info.information_step(j, info.sym2(q), info.Sym2(*(t.sum(-1) for t in terms)))
        batched[:, :, k - 1] = np.sqrt(info.trace_of_inverse_m2(j))
    for c in range(candidates):
        for s in range(slaves):
            beacons = [
                [master_m[c, i, k] for i in range(masters) if heard[c, s, k - 1, i]]
                for k in range(1, steps + 1)
            ]
            bound = pcrlb_position_std_m(
                slave_m[s],
                beacons,
                initial_std_m=1.0,
                distance_std_m=15.0,
                heading_std_rad=0.5,
                range_std_m=8.0,
            )
            assert np.allclose(batched[c, s], bound, rtol=1e-12)
            assert np.allclose(
                bound, _textbook_bound_m(slave_m[s], master_m[c], heard[c, s], sigmas), rtol=1e-9
            )


def test_a_delivery_probability_weights_the_range_term() -> None:
    slave, master = np.array([100.0, 0.0]), np.array([0.0, 0.0])
    full = info.range_information(slave, master, 8.0, 1.0)
    half = info.range_information(slave, master, 8.0, 0.5)
    assert float(half.a) == pytest.approx(0.5 * float(full.a)) == pytest.approx(0.5 / 64.0)
    assert float(info.range_information(slave, master, 8.0, 0.0).a) == 0.0


def test_the_curvature_factor_counts_the_second_order_range_error_as_noise() -> None:
    """σ⊥⁴/(2r²) is the variance of ‖x + δ − m‖ − r − hᵀδ for δ ~ N(0, P) (10⁵ draws, within 5 %), and the
    factor is σ_r²/(σ_r² + that): 1 with no uncertainty across the line of sight, tending to 1 with range."""
    rng = np.random.default_rng(3)
    covariance = np.array([[900.0, 300.0], [300.0, 1600.0]])  # m²: 30 m by 40 m, correlated
    slave = np.array([10.0, -20.0])
    for master in (np.array([410.0, 280.0]), np.array([-350.0, -20.0])):
        d = slave - master
        r = float(np.linalg.norm(d))
        h = d / r
        across = float(np.array([-h[1], h[0]]) @ covariance @ np.array([-h[1], h[0]]))
        delta = rng.multivariate_normal(np.zeros(2), covariance, size=100_000)
        residual = np.linalg.norm(slave + delta - master, axis=1) - r - delta @ h
        assert residual.var() == pytest.approx(across**2 / (2.0 * r * r), rel=0.05)
        factor = info.curvature_factor(-d[0], -d[1], info.sym2(covariance), 8.0)
        assert float(factor) == pytest.approx(64.0 / (64.0 + across**2 / (2.0 * r * r)), rel=1e-12)
    along = np.outer([0.6, 0.8], [0.6, 0.8]) * 2500.0  # uncertain only along the line of sight
    assert float(info.curvature_factor(np.array(-60.0), np.array(-80.0), info.sym2(along), 8.0)) == 1.0
    p = info.sym2(covariance)
    near, far = (info.curvature_factor(np.array(x), np.array(0.0), p, 8.0) for x in (100.0, 1e4))
    assert float(near) == pytest.approx(1.0 / 3.0) and 0.99 < float(far) <= 1.0  # 64 / (64 + 1600² / 2e4)
