"""Posterior Cramér–Rao lower bound (Tichavský et al. 1998) for the slave position.

With F = I (the increment is an input):  J_{k+1} = (Q_k + J_k⁻¹)⁻¹ + Σ_masters h hᵀ / σ_r², h the unit vector
from the master to the slave, evaluated on the true trajectories with the ranges the slave received.  The
recursion is ``agents.estimation.information`` (the one the ``fim`` planner predicts with).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.estimation import information as info
from agents.models.odometry import OdometryModel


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
    true_m = np.asarray(true_m, dtype=float)
    odometry = OdometryModel(distance_std_m, heading_std_rad)
    j = info.sym2(np.eye(2) / initial_std_m**2)
    out = np.empty(len(true_m) - 1)
    for k in range(1, len(true_m)):
        q = odometry.chord_covariance_m2(true_m[k] - true_m[k - 1])
        received = beacons_m[k - 1]
        ranges = (
            info.range_information(true_m[k], np.asarray(received, dtype=float).reshape(-1, 2), range_std_m)
            if len(received)
            else None
        )
        summed = info.Sym2(*(np.sum(part) for part in ranges)) if ranges is not None else None
        j = info.information_step(j, info.sym2(q), summed)
        out[k - 1] = float(np.sqrt(info.trace_of_inverse_m2(j)))
    return out
