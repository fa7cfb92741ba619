"""The position information recursion of a slave (the posterior Cramér–Rao bound), batched.

One slave, position-only state, odometry covariance Q_k over cycle k, ranges of variance σ_r² at node k+1:

    J_{k+1} = (Q_k + J_k⁻¹)⁻¹ + Σ_i p_i · h_i h_iᵀ / σ_r²,    h_i = (x_slave − x_master,i) / ‖x_slave − x_master,i‖

J in m⁻², Q in m², σ_r in m; p_i ∈ [0, 1] is the probability that master i's range reaches the slave (1 on
the ideal channel, the delivery probability under a loss model, 0 where no range is received).  The same
function serves the bound of an evaluated run (true trajectories, p_i = 1 for the ranges received) and the
``fim`` planner (planned positions, predicted delivery).

A symmetric 2×2 matrix [[a, b], [b, c]] is held as its three components ``(a, b, c)``, each an array of
any (broadcastable) shape — a leading batch axis of candidates, one of slaves, ... — and every operation is
a closed form (no ``np.linalg`` in the hot path).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Sym2(NamedTuple):
    """A batch of symmetric 2×2 matrices [[a, b], [b, c]], each component an array (broadcastable)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray

    def __add__(self, other: object) -> Sym2:  # type: ignore[override]
        """Element-wise sum of two batches (broadcasting)."""
        if not isinstance(other, Sym2):
            return NotImplemented
        return Sym2(self.a + other.a, self.b + other.b, self.c + other.c)


def sym2(matrix: np.ndarray) -> Sym2:
    """The components of symmetric matrices of shape (..., 2, 2) (the mean of the two off-diagonals)."""
    m = np.asarray(matrix, dtype=float)
    return Sym2(m[..., 0, 0], 0.5 * (m[..., 0, 1] + m[..., 1, 0]), m[..., 1, 1])


def matrix(s: Sym2) -> np.ndarray:
    """The (..., 2, 2) matrices of a batch."""
    a, b, c = np.broadcast_arrays(s.a, s.b, s.c)
    return np.stack([np.stack([a, b], axis=-1), np.stack([b, c], axis=-1)], axis=-2)


def determinant(s: Sym2) -> np.ndarray:
    """det = ac − b²."""
    return s.a * s.c - s.b * s.b


def inverse(s: Sym2) -> Sym2:
    """The inverse [[c, −b], [−b, a]] / det (of positive definite matrices)."""
    det = determinant(s)
    return Sym2(s.c / det, -s.b / det, s.a / det)


def predict(information: Sym2, process_covariance_m2: Sym2) -> Sym2:
    """The prediction (Q + J⁻¹)⁻¹ of the information through one cycle of odometry noise, m⁻²."""
    return inverse(inverse(information) + process_covariance_m2)


def range_variance_m2(range_std_m: float) -> float:
    """σ_r², m², with σ_r = 0 read as 1e-6 m (a near-perfect range, so that 1/σ_r² stays finite)."""
    return range_std_m**2 if range_std_m > 0.0 else 1e-12


def range_information(
    slave_m: np.ndarray, master_m: np.ndarray, range_std_m: float, probability: np.ndarray | float = 1.0
) -> Sym2:
    """The information p · h hᵀ / σ_r² of one range per (slave, master) pair of the batch, m⁻².

    Args:
        slave_m: Slave positions, shape (..., 2), metres.
        master_m: Master positions, shape (..., 2) (broadcast against ``slave_m``), metres.
        range_std_m: Range noise σ_r, metres (0 is read as 1e-6 m: a near-perfect range).
        probability: Probability p that the range is received (broadcast against the pairs).

    Returns:
        h the unit vector from the master to the slave; zero information where the two coincide.
    """
    dx = slave_m[..., 0] - master_m[..., 0]
    dy = slave_m[..., 1] - master_m[..., 1]
    norm2 = dx * dx + dy * dy
    var_m2 = range_variance_m2(range_std_m)
    scale = np.divide(probability / var_m2, norm2, out=np.zeros(np.shape(norm2)), where=norm2 > 0.0)
    return Sym2(scale * dx * dx, scale * dx * dy, scale * dy * dy)


def curvature_factor(
    dx_m: np.ndarray, dy_m: np.ndarray, covariance_m2: Sym2, range_std_m: float
) -> np.ndarray:
    """The share σ_r² / (σ_r² + σ⊥⁴ / (2 r²)) of a range's information left when its curvature is noise.

    A range r(x + δ) = r + hᵀδ + δ⊥² / (2r) + O(‖δ‖³ / r²) of a slave whose position error δ has covariance
    P: the linear term is what the information h hᵀ / σ_r² counts, and the second-order term, with
    δ⊥ = h⊥ᵀδ ~ N(0, σ⊥²) across the line of sight (σ⊥² = h⊥ᵀ P h⊥), has variance σ⊥⁴ / (2 r²).  Counting
    it as extra range noise scales the information by this factor: 1 where the slave is well known or far,
    small where the master passes closer than the slave's uncertainty across the line of sight.

    Args:
        dx_m, dy_m: Master-minus-slave offsets (any broadcastable shape), metres.
        covariance_m2: The slave's position covariance P (components broadcast against the offsets), m².
        range_std_m: Range noise σ_r, metres (0 is read as 1e-6 m).

    Returns:
        The factor in (0, 1]; 1 where master and slave coincide (no direction, no information either).
    """
    r2 = dx_m * dx_m + dy_m * dy_m
    p = covariance_m2
    across = p.a * dy_m * dy_m - 2.0 * p.b * dx_m * dy_m + p.c * dx_m * dx_m  # σ⊥² · r²
    var_m2 = range_variance_m2(range_std_m)
    # σ⊥⁴ / (2 r²) with σ⊥² = across / r²: across² / (2 r⁶)
    curvature = np.divide(across * across, 2.0 * r2 * r2 * r2, out=np.zeros(np.shape(r2)), where=r2 > 0.0)
    return var_m2 / (var_m2 + curvature)


def information_step(information: Sym2, process_covariance_m2: Sym2, ranges: Sym2 | None) -> Sym2:
    """One recursion step: J⁺ = (Q + J⁻¹)⁻¹ + Σ_i p_i h_i h_iᵀ / σ_r² (``ranges`` the summed range terms)."""
    predicted = predict(information, process_covariance_m2)
    return predicted if ranges is None else predicted + ranges


def trace_of_inverse_m2(s: Sym2) -> np.ndarray:
    """trace J⁻¹ = (a + c) / det, m² (the A-optimal score; its square root is the position bound)."""
    return (s.a + s.c) / determinant(s)


def largest_eigenvalue_of_inverse_m2(s: Sym2) -> np.ndarray:
    """λ_max(J⁻¹) = λ_max(J) / det J, m² (the E-optimal score: the variance along the worst direction).

    λ_max(J) = (a + c)/2 + √(((a − c)/2)² + b²); dividing it by det J = λ_max λ_min avoids the cancellation
    of (a + c)/2 − √(…) when J is nearly singular (one strong range direction, the other unseen).
    """
    return (0.5 * (s.a + s.c) + np.hypot(0.5 * (s.a - s.c), s.b)) / determinant(s)


def negative_log_determinant(s: Sym2) -> np.ndarray:
    """−log det J (the D-optimal score; smaller is more information)."""
    return -np.log(determinant(s))
