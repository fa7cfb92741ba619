"""Posterior Cramér–Rao lower bound (Tichavský et al. 1998) for the slave position.

With F = I (the increment is an input):  J_{k+1} = (Q_k + J_k⁻¹)⁻¹ + Σ_masters h hᵀ / σ_r²,
h the unit vector from the master to the slave, evaluated on the true trajectories.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.models.kinematics import odometry_covariance_m2, range_jacobian


def information_step(
    information: np.ndarray,
    process_covariance_m2: np.ndarray,
    jacobians: Sequence[np.ndarray],
    range_var_m2: float,
) -> np.ndarray:
    """One PCRLB recursion step: prediction through Q, then one term per range received."""
    predicted = np.linalg.inv(np.linalg.inv(information) + process_covariance_m2)
    for h in jacobians:
        predicted = predicted + (h.T @ h) / range_var_m2
    return predicted


def pcrlb_position_std_m(
    true_m: np.ndarray,
    beacons_m: Sequence[Sequence[np.ndarray]],
    *,
    initial_std_m: float,
    distance_std_m: float,
    heading_std_rad: float,
    range_std_m: float,
) -> np.ndarray:
    """sqrt(trace J_k⁻¹) at nodes 1..N, metres.

    Args:
        true_m: True slave positions at nodes 0..N, shape (N+1, 2).
        beacons_m: For each node 1..N, the true positions of the masters whose ranges were received.
        initial_std_m: Standard deviation of the known launch position.
        distance_std_m: Odometry distance noise per cycle.
        heading_std_rad: Odometry heading noise.
        range_std_m: Range noise.
    """
    info = np.eye(2) / initial_std_m**2
    out = np.empty(len(true_m) - 1)
    for k in range(1, len(true_m)):
        step = true_m[k] - true_m[k - 1]
        q = odometry_covariance_m2(
            float(np.hypot(*step)), float(np.arctan2(step[1], step[0])), distance_std_m, heading_std_rad
        )
        hs = [range_jacobian(true_m[k], b) for b in beacons_m[k - 1]]
        info = information_step(info, q, hs, range_std_m**2 if range_std_m > 0 else 1e-12)
        out[k - 1] = float(np.sqrt(np.trace(np.linalg.inv(info))))
    return out
