"""The model-A odometry covariance a filter predicts with, completed by its heading-distance product term.

Model-A odometry (``agents.models.odometry``) measures a cycle's chord c as a distance d̂ = d + w_d and a
heading ψ̂ = ψ + w_ψ, and the slave hands its filter the increment u = d̂·(cos ψ̂, sin ψ̂) with Q linearised
at (d̂, ψ̂): σ_d² along u and d̂²σ_ψ² across it.  The heading error turns the *true* distance d, so the
truth sits about d·w_ψ off the measured heading line, and given d̂ the distance is only known to ±σ_d
(E[d² | d̂] = d̂² + σ_d² for a flat prior on d).  To first order in each noise the cross-track variance
is therefore (d̂² + σ_d²)·σ_ψ²: the linearisation drops the product term σ_d²σ_ψ².  With the paper's
odometry (σ_d = 15 m, σ_ψ = 0.5 rad, d ≈ 30 m) the term is 56 m² beside 225 m², and it dominates in a
cycle whose d̂ came out short: for d̂ = 5 m the linearised Q claims 6 m² across, the completed one
62.5 m², and chords with a flat prior on d spread about 58 m² (tested).  For long d̂ it over-states the
spread a little (the sine saturates: about 229 m² at d̂ = 30 m against 281 m²), a margin that also
covers the increment's shrinkage E[u] = e^{−σ_ψ²/2}·c, which these filters do not model.

Both factors are read off the Q the slave passes, so no noise parameter is needed here::

    σ_d² = eᵀ Q e,    σ_ψ² = nᵀ Q n / ‖u‖²,    Q⁺ = Q + (eᵀ Q e)(nᵀ Q n)/‖u‖² · n nᵀ,

e = u/‖u‖ and n its normal.  This is exact where one prediction spans a whole cycle (ranges fused at the
nodes, as on the ``ideal`` channel).  A slave that splits a cycle at mid-cycle ranges predicts with
(f·u, f·Q) per piece, and each piece then adds the whole cycle's σ_d²σ_ψ² instead of f times it: the
cross-track noise of such a cycle is over-stated by (pieces − 1)·σ_d²σ_ψ², on the cautious side.
"""

from __future__ import annotations

import numpy as np

MIN_INCREMENT_M = 1e-6
"""Below this increment length the direction is undefined and no product term is added."""


def heading_distance_product_m2(increment_m: np.ndarray, covariance_m2: np.ndarray) -> float:
    """σ_d²σ_ψ² of one cycle's increment u and its linearised Q: (eᵀQe)(nᵀQn)/‖u‖², m².

    Args:
        increment_m: Dead-reckoning increment u, shape (2,), metres.
        covariance_m2: Its covariance Q linearised at the measurement, shape (2, 2), m².

    Returns:
        0 where ‖u‖ < ``MIN_INCREMENT_M``.
    """
    ux, uy = float(increment_m[0]), float(increment_m[1])
    norm2 = ux * ux + uy * uy
    if norm2 < MIN_INCREMENT_M**2:
        return 0.0
    a, c = float(covariance_m2[0, 0]), float(covariance_m2[1, 1])
    b = 0.5 * float(covariance_m2[0, 1] + covariance_m2[1, 0])
    along = (a * ux * ux + 2.0 * b * ux * uy + c * uy * uy) / norm2
    cross = (a * uy * uy - 2.0 * b * ux * uy + c * ux * ux) / norm2
    return max(along, 0.0) * max(cross, 0.0) / norm2


def completed_covariance_m2(increment_m: np.ndarray, covariance_m2: np.ndarray) -> np.ndarray:
    """Q + σ_d²σ_ψ²·n nᵀ: the linearised Q with the heading-distance product term across the increment, m²."""
    q = np.asarray(covariance_m2, dtype=float)
    extra = heading_distance_product_m2(increment_m, q)
    if extra == 0.0:
        return q
    ux, uy = float(increment_m[0]), float(increment_m[1])
    scale = extra / (ux * ux + uy * uy)
    return q + scale * np.array([[uy * uy, -ux * uy], [-ux * uy, ux * ux]])
