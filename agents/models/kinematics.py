"""Vehicle and sensor equations as pure functions (units in every name).

``xp`` is the array module (``numpy`` by default, ``torch`` in the batched trainer), so the single-agent
step and the batched rollout share these equations instead of re-deriving them.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
from collections.abc import Callable
from fractions import Fraction
from typing import Any

import numpy as np

from channel.acoustic.physics import distance_m


def zero_turn_action(actions_rps: Any) -> int:
    """Index of the turn rate nearest zero in an action set (the first such; "hold the heading")."""
    return int(np.argmin(np.abs(np.asarray(actions_rps, dtype=float))))


def wrap_angle_rad(angle_rad: Any, xp: Any = np) -> Any:
    """Wrap an angle (or array of angles) to [-π, π)."""
    return xp.remainder(angle_rad + math.pi, 2.0 * math.pi) - math.pi


def advance_pose(
    x_m: Any, y_m: Any, heading_rad: Any, speed_mps: Any, turn_rate_rps: Any, dt_s: float, xp: Any = np
) -> tuple[Any, Any, Any]:
    """Move a vehicle holding ``turn_rate_rps`` for ``dt_s`` seconds along the mid-point heading.

    Heading ψ' = ψ + ω·Δt; position p' = p + v·Δt·(cos ψ_mid, sin ψ_mid) with ψ_mid = ψ + ω·Δt/2.
    Also valid for a fraction of a cycle (``dt_s`` < Δt), e.g. the position at a transmit slot.

    Returns:
        ``(x_m, y_m, heading_rad)`` after the move; the heading is not wrapped.
    """
    mid_rad = heading_rad + 0.5 * turn_rate_rps * dt_s
    step_m = speed_mps * dt_s
    return x_m + step_m * xp.cos(mid_rad), y_m + step_m * xp.sin(mid_rad), heading_rad + turn_rate_rps * dt_s


def dead_reckoning_increment_m(distance_m: Any, heading_rad: Any, xp: Any = np) -> tuple[Any, Any]:
    """Displacement ``d·(cos ψ, sin ψ)`` dead reckoning adds for a measured distance and heading, metres."""
    return distance_m * xp.cos(heading_rad), distance_m * xp.sin(heading_rad)


def _numpy_hypot(x: float, y: float) -> float:
    """numpy's ``hypot`` of two floats as a Python float."""
    return float(np.hypot(x, y))


_HYPOT_PROBES = (
    (3.0, 4.0), (1.0, 1.0), (0.1, 0.2), (-123.456, 78.9), (1e-300, 3e-301), (1e300, -7e299), (5e-324, 0.0),
    (0.0, -0.0), (1.0, 1e-17), (299.99999999999994, 0.30000000000000004), (2.5e153, 1.5e-153), (-0.0, 7.25),
)  # exact, ties, tiny, huge, subnormal, signed zero and lopsided operands


def _libm_hypot() -> Callable[[float, float], float]:
    """The C library's ``hypot`` called directly (what ``numpy.hypot`` computes on float64), or numpy's.

    numpy's ufunc costs about 1 µs on two Python floats, a direct call through ``ctypes`` about half of
    that.  The direct call is taken only where the library loads and gives numpy's bits on every probe;
    ``tests/test_kinematics.py`` compares the two on many random and edge operands.
    """
    name = ctypes.util.find_library("m")
    if name is None:
        return _numpy_hypot
    try:
        c_hypot = ctypes.CDLL(name).hypot
    except (OSError, AttributeError):
        return _numpy_hypot
    c_hypot.argtypes = (ctypes.c_double, ctypes.c_double)
    c_hypot.restype = ctypes.c_double
    for x, y in _HYPOT_PROBES:
        if c_hypot(x, y) != _numpy_hypot(x, y):  # hypot is never negative: no signed zero to compare
            return _numpy_hypot
    return c_hypot  # type: ignore[no-any-return]


hypot_m: Callable[[float, float], float] = _libm_hypot()
"""``numpy.hypot`` of two Python floats, bit for bit, as a float (the library's ``hypot``, see above)."""
hypot_is_libm = hypot_m is not _numpy_hypot
"""Whether the C library's ``hypot`` gives numpy's bits here (compiled code may then call it)."""


_SPLIT = 134217729.0  # 2**27 + 1: Veltkamp's split of a double into two halves of at most 26 bits
_TINY, _HUGE = 1e-280, 1e300  # |a·b| between them: the halves' products are exact (no underflow, no overflow)
_SAFE_LO, _SAFE_HI = 1e-140, 1e150  # operands between them: any product of two lies between _TINY and _HUGE


def fused_multiply_add(a: float, b: float, c: float) -> float:
    """a·b + c rounded once, as a fused multiply-add (FMA) instruction computes it.

    Veltkamp's split a = a_hi + a_lo (and b's) makes the four partial products exact (Dekker), and
    ``math.fsum`` rounds their sum with c correctly.  A zero, tiny (< 1e-280) or huge (> 1e300) product
    falls back to exact rationals.  Python 3.11 has no ``math.fma``; this is what lets the filter's 2×2
    algebra reproduce the rounding of the fused BLAS kernels on scalars (see ``dot2_fused``).
    """
    p = a * b
    if not (_TINY < p < _HUGE or -_HUGE < p < -_TINY):
        return _fma_exact(a, b, c, p)
    t = _SPLIT * a
    a_hi = t - (t - a)
    a_lo = a - a_hi
    t = _SPLIT * b
    b_hi = t - (t - b)
    b_lo = b - b_hi
    return math.fsum((a_hi * b_hi, a_hi * b_lo, a_lo * b_hi, a_lo * b_lo, c))


def _fma_exact(a: float, b: float, c: float, product: float) -> float:
    """``fused_multiply_add`` where the split is not exact: a zero, tiny, huge or non-finite product."""
    if product == 0.0 or not (math.isfinite(product) and math.isfinite(c)):
        return product + c  # a zero product is exact (signed zero rules of a + b); inf and NaN propagate
    return float(Fraction(a) * Fraction(b) + Fraction(c))


def dot2_fused(a0: float, b0: float, a1: float, b1: float) -> float:
    """a0·b0 + a1·b1 as the fused double BLAS kernels round it: fma(a1, b1, a0·b0).

    This is what numpy's ``dot`` and ``@`` of 2×2 and 2×1 float64 arrays give with OpenBLAS on an x86-64
    CPU with FMA (``gemm``, ``ddot``); pass the pairs in the other order for ``gemv``, which rounds the
    second product first.  ``fused_multiply_add`` written out (the filter calls it 11 times a range).
    """
    c = a0 * b0
    p = a1 * b1
    if not (_TINY < p < _HUGE or -_HUGE < p < -_TINY):
        return _fma_exact(a1, b1, c, p)
    t = _SPLIT * a1
    a_hi = t - (t - a1)
    a_lo = a1 - a_hi
    t = _SPLIT * b1
    b_hi = t - (t - b1)
    b_lo = b1 - b_hi
    return math.fsum((a_hi * b_hi, a_hi * b_lo, a_lo * b_hi, a_lo * b_lo, c))


def odometry_covariance_terms_m2(
    distance_m: float, heading_rad: float, distance_std_m: float, heading_std_rad: float
) -> tuple[float, float, float, float]:
    """Q = J·diag(σ_d², σ_ψ²)·Jᵀ (see ``odometry_covariance_m2``) as (Q₀₀, Q₀₁, Q₁₀, Q₁₁), m².

    Computed on scalars as ``(J @ D) @ J.T`` rounds: the products by D's zeros keep its signed zeros,
    and each entry of the second product is one ``dot2_fused``.
    """
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    j00, j01, j10, j11 = c, -distance_m * s, s, distance_m * c
    var_d, var_psi = distance_std_m**2, heading_std_rad**2
    jd00, jd01 = j00 * var_d + j01 * 0.0, j01 * var_psi + j00 * 0.0
    jd10, jd11 = j10 * var_d + j11 * 0.0, j11 * var_psi + j10 * 0.0
    lo, hi = _SAFE_LO, _SAFE_HI
    if (
        (lo < jd01 < hi or -hi < jd01 < -lo)
        and (lo < jd11 < hi or -hi < jd11 < -lo)
        and (lo < j01 < hi or -hi < j01 < -lo)
        and (lo < j11 < hi or -hi < j11 < -lo)
    ):  # lo < |v| < hi for each, without abs (a call each)
        # the four fused operands split once each (dot2_fused written out; the same bits)
        t = _SPLIT * jd01
        a_hi = t - (t - jd01)
        a_lo = jd01 - a_hi
        t = _SPLIT * jd11
        b_hi = t - (t - jd11)
        b_lo = jd11 - b_hi
        t = _SPLIT * j01
        c_hi = t - (t - j01)
        c_lo = j01 - c_hi
        t = _SPLIT * j11
        d_hi = t - (t - j11)
        d_lo = j11 - d_hi
        fsum = math.fsum
        return (
            fsum((a_hi * c_hi, a_hi * c_lo, a_lo * c_hi, a_lo * c_lo, jd00 * j00)),
            fsum((a_hi * d_hi, a_hi * d_lo, a_lo * d_hi, a_lo * d_lo, jd00 * j10)),
            fsum((b_hi * c_hi, b_hi * c_lo, b_lo * c_hi, b_lo * c_lo, jd10 * j00)),
            fsum((b_hi * d_hi, b_hi * d_lo, b_lo * d_hi, b_lo * d_lo, jd10 * j10)),
        )
    return (
        dot2_fused(jd00, j00, jd01, j01),
        dot2_fused(jd00, j10, jd01, j11),
        dot2_fused(jd10, j00, jd11, j01),
        dot2_fused(jd10, j10, jd11, j11),
    )


def odometry_covariance_m2(
    distance_m: float, heading_rad: float, distance_std_m: float, heading_std_rad: float
) -> np.ndarray:
    """Covariance of the dead-reckoning increment, linearised about the measured distance and heading, m².

    Q = J·diag(σ_d², σ_ψ²)·Jᵀ with J = ∂(d cos ψ, d sin ψ)/∂(d, ψ), shape (2, 2)
    (``odometry_covariance_terms_m2``).
    """
    q00, q01, q10, q11 = odometry_covariance_terms_m2(distance_m, heading_rad, distance_std_m, heading_std_rad)
    return np.array([[q00, q01], [q10, q11]])


def range_m(position_m: np.ndarray, beacon_m: np.ndarray) -> float:
    """Euclidean range from ``position_m`` to ``beacon_m``, metres (the channel's ``distance_m``)."""
    return distance_m(position_m, beacon_m)  # type: ignore[arg-type]


def range_jacobian(position_m: np.ndarray, beacon_m: np.ndarray) -> np.ndarray:
    """Row Jacobian ∂r/∂(x, y) of the range to ``beacon_m`` (a 1x2 unit vector; zeros when coincident)."""
    delta = np.asarray(position_m, dtype=float) - np.asarray(beacon_m, dtype=float)
    norm = float(np.hypot(delta[0], delta[1]))
    return (delta / norm if norm > 0.0 else np.zeros(2)).reshape(1, 2)


def _offsets_m(points_m: Any, beacon_m: Any) -> np.ndarray:
    """p − b for points along the last axis, metres."""
    return np.asarray(points_m, dtype=float) - np.asarray(beacon_m, dtype=float)


def _norms_m(offsets_m: np.ndarray) -> np.ndarray:
    """‖d‖ of offsets along the last axis: ``hypot`` of the two components, metres."""
    return np.hypot(offsets_m[..., 0], offsets_m[..., 1])  # type: ignore[no-any-return]


def ranges_m(points_m: Any, beacon_m: Any) -> np.ndarray:
    """Ranges ‖p − b‖ from points to a beacon, metres: ``hypot`` of the coordinate differences.

    Args:
        points_m: Points along the last axis, shape (..., 2) (one point: shape (2,)), metres.
        beacon_m: The beacon, shape (2,), metres.

    Returns:
        The ranges, shape (...) (a numpy scalar for one point), metres.
    """
    return _norms_m(_offsets_m(points_m, beacon_m))


def ranges_and_unit_vectors(points_m: Any, beacon_m: Any) -> tuple[np.ndarray, np.ndarray]:
    """Ranges from points to a beacon and the unit vectors (p − b)/‖p − b‖ (each point's range gradient).

    Args:
        points_m: Points along the last axis, shape (..., 2) (one point: shape (2,)), metres.
        beacon_m: The beacon, shape (2,), metres.

    Returns:
        ``(ranges_m, units)``: ranges of shape (...), metres, and unit vectors of shape (..., 2), zeros
        where a point coincides with the beacon.
    """
    delta = _offsets_m(points_m, beacon_m)
    rng_m = _norms_m(delta)
    apart = rng_m > 0.0
    units = np.where(apart[..., None], delta / np.where(apart, rng_m, 1.0)[..., None], 0.0)
    return rng_m, units
