"""Line-of-sight (LOS) path following along a planned track, turn-rate limited.

The planned track is a polyline p_0, p_1, ... (the slave's planned path sampled every second).  Each
control step the controller, given a position estimate x̂ and the vehicle's heading ψ:

1. projects x̂ onto the track, searching forward from the segment it last projected onto (progress never
   runs backwards) over the next ``search_m`` metres of track: the along-track arc s* of the nearest point;
2. aims at the track point at arc s* + L (L the lookahead; past the end, the last segment is extended):
   ψ_d = atan2(y_L − ŷ, x_L − x̂);
3. turns towards it at most at the turn-rate limit: ψ' = ψ + clip(wrap(ψ_d − ψ), −ω_max·Δt, ω_max·Δt).

The vehicle then holds ψ' for the step.  A cross-track offset e decays like exp(−v·t/L) once the limit is
not binding (small-angle LOS), so the controller converges onto a straight track from any offset.
"""

from __future__ import annotations

import math

import numpy as np

from agents.config import CurrentConfig
from agents.models.current import current_velocity_mps, drift_m, is_still
from agents.models.paths import NodeSamples

Vec2 = tuple[float, float]


def wrap_rad(angle_rad: float) -> float:
    """An angle wrapped to [−π, π), radians."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def turn_limited_heading_rad(
    heading_rad: float, desired_rad: float, max_turn_rate_rps: float, dt_s: float
) -> float:
    """ψ + clip(wrap(ψ_d − ψ), −ω_max·Δt, ω_max·Δt): the heading after one rate-limited turn, radians."""
    limit = max_turn_rate_rps * dt_s
    return heading_rad + min(limit, max(-limit, wrap_rad(desired_rad - heading_rad)))


class LineOfSight:
    """LOS guidance along one planned track (see the module docstring).

    Args:
        track_m: The planned track, shape (T+1, 2), metres (at least two distinct points).
        lookahead_m: Lookahead L along the track, metres.
        max_turn_rate_rps: Turn-rate limit ω_max, rad/s.
        search_m: How far ahead of the last projection the next one is searched, metres (default 4·L).

    Attributes:
        segment: Index of the segment the estimate last projected onto.
    """

    def __init__(
        self, track_m: np.ndarray, lookahead_m: float, max_turn_rate_rps: float, search_m: float | None = None
    ) -> None:
        track = np.asarray(track_m, dtype=float)
        keep = np.concatenate([[True], np.hypot(*np.diff(track, axis=0).T) > 0.0])
        self.track_m = track[keep]
        if len(self.track_m) < 2:
            raise ValueError("a guidance track needs two distinct points")
        self.lookahead_m, self.max_turn_rate_rps = float(lookahead_m), float(max_turn_rate_rps)
        self.search_m = 4.0 * self.lookahead_m if search_m is None else float(search_m)
        self.arc_m = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.track_m, axis=0).T))])
        self.segment = 0

    def nearest_arc_m(self, estimate_m: Vec2) -> float:
        """Arc s* of the track point nearest ``estimate_m`` (forward search window); advances ``segment``."""
        last = len(self.track_m) - 2
        end = int(np.searchsorted(self.arc_m, self.arc_m[self.segment] + self.search_m, side="right"))
        segs = np.arange(self.segment, min(last, max(end, self.segment + 1)) + 1)
        a, b = self.track_m[segs], self.track_m[segs + 1]
        ab = b - a
        length2 = np.einsum("ij,ij->i", ab, ab)
        t = np.clip(np.einsum("ij,ij->i", np.asarray(estimate_m) - a, ab) / length2, 0.0, 1.0)
        foot = a + t[:, None] * ab
        d2 = np.einsum("ij,ij->i", foot - estimate_m, foot - estimate_m)
        best = int(np.argmin(d2))
        self.segment = int(segs[best])
        return float(self.arc_m[self.segment] + t[best] * math.sqrt(length2[best]))

    def point_at_arc_m(self, arc_m: float) -> Vec2:
        """The track point at arc ``arc_m`` (the last segment extended past the end), metres."""
        if arc_m >= self.arc_m[-1]:
            a, b = self.track_m[-2], self.track_m[-1]
            u = (b - a) / np.hypot(*(b - a))
            p = b + (arc_m - self.arc_m[-1]) * u
            return float(p[0]), float(p[1])
        return float(np.interp(arc_m, self.arc_m, self.track_m[:, 0])), float(
            np.interp(arc_m, self.arc_m, self.track_m[:, 1])
        )

    def desired_heading_rad(self, estimate_m: Vec2) -> float:
        """ψ_d: the bearing from ``estimate_m`` to the lookahead point, radians."""
        x, y = self.point_at_arc_m(self.nearest_arc_m(estimate_m) + self.lookahead_m)
        return math.atan2(y - estimate_m[1], x - estimate_m[0])

    def heading_rad(self, estimate_m: Vec2, heading_rad: float, dt_s: float) -> float:
        """The heading held over the next ``dt_s`` seconds, turned towards ψ_d within the rate limit."""
        return turn_limited_heading_rad(
            heading_rad, self.desired_heading_rad(estimate_m), self.max_turn_rate_rps, dt_s
        )


class PlannedMotion:
    """A slave whose path through the water is its planned one (``guidance.mode = "plan"``).

    Over the ground it is the planned path plus the current's drift since the start; in still water it is
    exactly the planned path (the same samples, so traces are unchanged).
    """

    steers = False
    """Whether ``start_cycle`` uses the estimate (a vehicle may skip computing it when not)."""

    def __init__(self, track: NodeSamples, current: CurrentConfig) -> None:
        self.track, self.current = track, current
        self.still = is_still(current)

    def start_cycle(self, time_s: float, cycle: int, estimate_m: Vec2) -> None:
        """Nothing to decide: the path through the water is fixed."""

    def position_m(self, time_s: float, cycle: int) -> np.ndarray:
        """True position at ``time_s`` (node ``cycle`` where it is one), metres."""
        p = self.track.position_m(time_s, cycle)
        if self.still:
            return p
        dx, dy = drift_m(self.current, 0.0, time_s, (float(p[0]), float(p[1])))
        return p + np.array([dx, dy])

    def position_floats(self, time_s: float, cycle: int) -> Vec2:
        """``position_m`` as two floats (the same float64 values), metres."""
        if self.still:
            return self.track.position_floats(time_s, cycle)
        p = self.position_m(time_s, cycle)
        return float(p[0]), float(p[1])

    def velocity_mps(self, time_s: float, cycle: int) -> Vec2:
        """True velocity over the ground at ``time_s``, m/s."""
        v = self.track.velocity_mps(time_s, cycle)
        if self.still:
            return v
        cx, cy = current_velocity_mps(self.current, time_s, (0.0, 0.0))
        return v[0] + cx, v[1] + cy

    def water_chord_m(self, t0_s: float, t1_s: float, node0: int, cycle: int) -> Vec2:
        """Displacement through the water from node ``node0`` to node ``cycle`` (what odometry measures)."""
        a0, a1 = self.track.position_floats(t1_s, cycle)
        b0, b1 = self.track.position_floats(t0_s, node0)
        return a0 - b0, a1 - b1  # the float64 difference, without an array


class GuidedMotion:
    """A slave that follows its planned track by LOS guidance on its own estimate (``mode = "estimate"``).

    At each node the vehicle decides its motion through the next cycle: it integrates every
    ``step_s`` seconds, steering by the estimate it holds then, x̂ = (its estimate at the node) + (its
    motion through the water since the node), the estimate a dead-reckoning vehicle carries between
    fixes; over the ground it also drifts with the current.  The true path between two nodes is linear
    between the integration samples.

    Args:
        guidance: The LOS controller along the planned track.
        start_m: True launch position, metres.
        heading_rad: Launch heading, radians.
        speed_mps: Speed through the water, m/s.
        dt_s: Cycle length, seconds.
        current: The ocean current.
        step_s: Integration (control) step, seconds.
    """

    steers = True
    """``start_cycle`` steers by the estimate."""

    def __init__(
        self,
        guidance: LineOfSight,
        start_m: Vec2,
        heading_rad: float,
        speed_mps: float,
        dt_s: float,
        current: CurrentConfig,
        step_s: float = 1.0,
    ) -> None:
        self.guidance, self.speed_mps, self.dt_s, self.current, self.step_s = (
            guidance, speed_mps, dt_s, current, step_s,
        )  # fmt: skip
        self.heading_rad = heading_rad
        self.times_s = [0.0]
        self.positions_m = [np.asarray(start_m, dtype=float)]
        self.headings_rad: list[float] = []
        self.water_m = [np.zeros(2)]  # cumulative motion through the water at each sample

    def start_cycle(self, time_s: float, cycle: int, estimate_m: Vec2) -> None:
        """Integrate the cycle that starts at node ``cycle`` (time ``time_s``) from the estimate there."""
        end_s = time_s + self.dt_s
        t, water0 = time_s, self.water_m[-1]
        self._trim(time_s)
        while t < end_s - 1e-9:
            span_s = min(self.step_s, end_s - t)
            since = self.water_m[-1] - water0
            nav = (estimate_m[0] + float(since[0]), estimate_m[1] + float(since[1]))
            self.heading_rad = self.guidance.heading_rad(nav, self.heading_rad, span_s)
            move = (
                self.speed_mps * span_s * np.array([math.cos(self.heading_rad), math.sin(self.heading_rad)])
            )
            p = self.positions_m[-1]
            dx, dy = drift_m(self.current, t, t + span_s, (float(p[0]), float(p[1])))
            t = end_s if span_s < self.step_s else t + span_s
            self.times_s.append(t)
            self.positions_m.append(p + move + np.array([dx, dy]))
            self.headings_rad.append(self.heading_rad)
            self.water_m.append(self.water_m[-1] + move)

    def _trim(self, time_s: float) -> None:
        """Forget samples before the last one at or before ``time_s`` (only the current cycle is asked)."""
        keep = max(0, int(np.searchsorted(self.times_s, time_s + 1e-9, side="right")) - 1)
        if keep:
            del self.times_s[:keep], self.positions_m[:keep], self.water_m[:keep]
            del self.headings_rad[:keep]

    def _index(self, time_s: float) -> int:
        return max(0, int(np.searchsorted(self.times_s, time_s + 1e-9, side="right")) - 1)

    def position_m(self, time_s: float, cycle: int) -> np.ndarray:
        """True position at ``time_s`` (linear between the integration samples), metres."""
        i = self._index(time_s)
        if i + 1 >= len(self.times_s) or self.times_s[i] == time_s:
            return self.positions_m[i].copy()
        t0, t1 = self.times_s[i], self.times_s[i + 1]
        f = (time_s - t0) / (t1 - t0)
        return self.positions_m[i] + f * (self.positions_m[i + 1] - self.positions_m[i])

    def position_floats(self, time_s: float, cycle: int) -> Vec2:
        """``position_m`` as two floats (the same float64 values), metres."""
        p = self.position_m(time_s, cycle)
        return float(p[0]), float(p[1])

    def velocity_mps(self, time_s: float, cycle: int) -> Vec2:
        """True velocity over the ground at ``time_s`` (through the water along the held heading, plus the
        current), m/s."""
        i = self._index(time_s)
        h = self.headings_rad[min(i, len(self.headings_rad) - 1)] if self.headings_rad else self.heading_rad
        cx, cy = current_velocity_mps(self.current, time_s, (0.0, 0.0))
        return self.speed_mps * math.cos(h) + cx, self.speed_mps * math.sin(h) + cy

    def water_chord_m(self, t0_s: float, t1_s: float, node0: int, cycle: int) -> Vec2:
        """Motion through the water between ``t0_s`` and ``t1_s`` (what odometry measures), metres."""
        chord = self._water_at(t1_s) - self._water_at(t0_s)
        return float(chord[0]), float(chord[1])

    def _water_at(self, time_s: float) -> np.ndarray:
        i = self._index(time_s)
        if i + 1 >= len(self.times_s) or self.times_s[i] == time_s:
            return self.water_m[i]
        f = (time_s - self.times_s[i]) / (self.times_s[i + 1] - self.times_s[i])
        return self.water_m[i] + f * (self.water_m[i + 1] - self.water_m[i])
