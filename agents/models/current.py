"""The ocean current every vehicle drifts with (``[environment.current]``), as pure functions of time.

The current is uniform in space (the position argument is kept so that a field varying in space fits the
same calls).  With c(t) the current velocity, a vehicle's true velocity over the ground is its velocity
through the water plus c(t), and its drift between t₀ and t₁ is the integral

    d(t₀, t₁) = ∫ c(t) dt

* ``constant``: c = (east, north), d = c·(t₁ − t₀);
* ``tidal``: c(t) = A·sin(2πt/T)·(cos θ, sin θ), d = A·T/(2π)·(cos(2πt₀/T) − cos(2πt₁/T))·(cos θ, sin θ).

The integral is exact, so a drift does not depend on how finely a mission integrates its motion.
Odometry measures motion through the water (a DVL locked on the water, or a speed log), so dead
reckoning does not see the drift.
"""

from __future__ import annotations

import math

from agents.config import CurrentConfig

Vec2 = tuple[float, float]


def is_still(config: CurrentConfig) -> bool:
    """Whether the water does not move (``kind = "none"``): the vehicles' motion is exactly the plan's."""
    return config.kind == "none"


def _direction(config: CurrentConfig) -> Vec2:
    theta = math.radians(config.direction_deg)
    return math.cos(theta), math.sin(theta)


def current_velocity_mps(config: CurrentConfig, time_s: float, position_m: Vec2) -> Vec2:
    """Current velocity c(t) at ``time_s`` and ``position_m`` (east, north), m/s."""
    del position_m  # uniform in space
    if config.kind == "constant":
        return float(config.east_mps), float(config.north_mps)
    if config.kind == "tidal":
        speed = config.amplitude_mps * math.sin(2.0 * math.pi * time_s / config.period_s)
        ex, ey = _direction(config)
        return speed * ex, speed * ey
    return 0.0, 0.0


def drift_m(config: CurrentConfig, t0_s: float, t1_s: float, position_m: Vec2) -> Vec2:
    """Drift d(t₀, t₁) = ∫ c(t) dt of a vehicle from ``t0_s`` to ``t1_s`` (exact), metres."""
    del position_m  # uniform in space
    span_s = t1_s - t0_s
    if config.kind == "constant":
        return config.east_mps * span_s, config.north_mps * span_s
    if config.kind == "tidal":
        w = 2.0 * math.pi / config.period_s
        along = config.amplitude_mps / w * (math.cos(w * t0_s) - math.cos(w * t1_s))
        ex, ey = _direction(config)
        return along * ex, along * ey
    return 0.0, 0.0
