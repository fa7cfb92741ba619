"""Pure acoustic propagation physics, units in every name."""

from __future__ import annotations

import math

from channel.messages import KinematicState, Vec2


def extrapolate_position_m(state: KinematicState, time_s: float) -> Vec2:
    """Position of a vehicle at ``time_s``, moving at constant velocity from ``state``, metres."""
    dt_s = time_s - state.time_s
    return (state.position_m[0] + state.velocity_mps[0] * dt_s, state.position_m[1] + state.velocity_mps[1] * dt_s)


def distance_m(a_m: Vec2, b_m: Vec2) -> float:
    """Euclidean distance between two points, metres."""
    return math.hypot(a_m[0] - b_m[0], a_m[1] - b_m[1])


def travel_time_s(range_m: float, sound_speed_mps: float) -> float:
    """One-way travel time of sound over a fixed ``range_m`` at ``sound_speed_mps``, seconds."""
    return range_m / sound_speed_mps
