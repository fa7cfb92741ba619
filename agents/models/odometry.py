"""Model-A odometry: a DVL distance and a compass heading over each cycle's chord.

Over one cycle the vehicle moves by the chord Δp between two nodes.  It measures

    d̂ = ‖Δp‖ + w_d,   ψ̂ = atan2(Δp_y, Δp_x) + w_ψ,   w_d ~ N(0, σ_d²), w_ψ ~ N(0, σ_ψ²),

dead reckons by the increment u = d̂·(cos ψ̂, sin ψ̂) (``dead_reckoning_increment_m``) and, in a filter,
grows the covariance by Q = J·diag(σ_d², σ_ψ²)·Jᵀ linearised at (d̂, ψ̂) (``odometry_covariance_m2``).
The slaves, the masters that dead reckon, the bound and the information planners all use this object.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.models.kinematics import dead_reckoning_increment_m, hypot_m, odometry_covariance_m2


@dataclass(frozen=True)
class OdometryModel:
    """Model-A odometry with its noise.

    Attributes:
        distance_std_m: σ_d, travelled-distance noise per cycle, metres.
        heading_std_rad: σ_ψ, heading noise, radians.
    """

    distance_std_m: float
    heading_std_rad: float

    def measure(self, chord_m: Sequence[float], noise: Sequence[float] = (0.0, 0.0)) -> tuple[float, float]:
        """The measured distance d̂ (m) and heading ψ̂ (rad) of a chord Δp with noise (w_d, w_ψ)."""
        distance_m = hypot_m(float(chord_m[0]), float(chord_m[1])) + float(noise[0])
        heading_rad = math.atan2(chord_m[1], chord_m[0]) + float(noise[1])
        return distance_m, heading_rad

    def increment_m(self, distance_m: float, heading_rad: float) -> np.ndarray:
        """The dead-reckoning increment u = d̂·(cos ψ̂, sin ψ̂), shape (2,), metres."""
        return np.array(dead_reckoning_increment_m(distance_m, heading_rad, xp=math))

    def covariance_m2(self, distance_m: float, heading_rad: float) -> np.ndarray:
        """Q of the increment, linearised at (d̂, ψ̂), shape (2, 2), m²."""
        return odometry_covariance_m2(distance_m, heading_rad, self.distance_std_m, self.heading_std_rad)

    def chord_covariance_m2(self, chord_m: Sequence[float]) -> np.ndarray:
        """Q of a noise-free chord's increment (the bound's and the planners' prediction), m²."""
        return self.covariance_m2(*self.measure(chord_m))
