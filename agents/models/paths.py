"""Pre-planned true paths of the slaves, integrated at 1 s.

Every kind integrates ``speed·1 s`` along a heading each second, so the vehicle always moves at its
configured speed: ``straight`` and ``sinusoid`` give the heading as a function of time, ``waypoints`` and
``lawnmower`` steer at the next waypoint (pure pursuit) and switch when it is within one step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.config import LawnmowerPath, SinusoidPath, SlaveConfig, StraightPath, WaypointsPath

INTEGRATION_STEP_S = 1.0


@dataclass(frozen=True)
class Trajectory:
    """A sampled true path.

    Attributes:
        times_s: Sample times 0, 1, 2, ... s, shape (T+1,).
        positions_m: Positions at the sample times, shape (T+1, 2), metres.
        headings_rad: Heading held over each 1 s step, shape (T,), radians.
        speed_mps: Constant speed, m/s.
    """

    times_s: np.ndarray
    positions_m: np.ndarray
    headings_rad: np.ndarray
    speed_mps: float

    def position_at(self, time_s: float) -> np.ndarray:
        """True position at ``time_s`` (linear between samples), metres."""
        return self.positions_at(np.array([time_s]))[0]

    def positions_at(self, times_s: np.ndarray) -> np.ndarray:
        """True positions at every time of ``times_s`` (linear between samples), shape (T, 2), metres."""
        x = np.interp(times_s, self.times_s, self.positions_m[:, 0])
        y = np.interp(times_s, self.times_s, self.positions_m[:, 1])
        return np.column_stack([x, y])

    def heading_at(self, time_s: float) -> float:
        """Heading held at ``time_s``, radians (the step's, as ``sample_nodes`` picks it)."""
        i = int(np.clip(np.floor(time_s / INTEGRATION_STEP_S), 0, len(self.headings_rad) - 1))
        return float(self.headings_rad[i])

    def velocity_at(self, time_s: float) -> np.ndarray:
        """True velocity at ``time_s``, m/s."""
        h = self.heading_at(time_s)
        return self.speed_mps * np.array([math.cos(h), math.sin(h)])

    def nodes_m(self, steps: int, dt_s: float) -> np.ndarray:
        """Positions at the nodes k·Δt, k = 0..steps, shape (steps+1, 2), metres."""
        return self.positions_at(np.array(node_times_s(steps, dt_s)))

    def sample_nodes(self, steps: int, dt_s: float) -> NodeSamples:
        """The path sampled once at the nodes k·Δt, k = 0..steps (what a mission asks of it); kept on the
        path, so a shared path is sampled once (its node rows are read-only)."""
        memo: dict[tuple[int, float], NodeSamples] = self.__dict__.setdefault("_node_samples", {})
        samples = memo.get((steps, dt_s))
        if samples is None:
            samples = memo[(steps, dt_s)] = self._sample_nodes(steps, dt_s)
        return samples

    def _sample_nodes(self, steps: int, dt_s: float) -> NodeSamples:
        times = node_times_s(steps, dt_s)
        at = np.array(times)
        held = np.clip(np.floor(at / INTEGRATION_STEP_S), 0, len(self.headings_rad) - 1).astype(np.int64)
        v = self.speed_mps
        velocities = tuple((v * math.cos(h), v * math.sin(h)) for h in self.headings_rad[held].tolist())
        positions = self.positions_at(at)
        positions.setflags(write=False)
        return NodeSamples(self, times, positions, velocities)


def node_times_s(steps: int, dt_s: float) -> tuple[float, ...]:
    """Node times k·Δt, k = 0..steps, computed as the coordinator computes them, seconds."""
    return tuple(k * dt_s for k in range(steps + 1))


@dataclass(frozen=True)
class NodeSamples:
    """A trajectory sampled at the mission's nodes; other times fall back to the trajectory.

    Attributes:
        trajectory: The sampled path.
        times_s: Node times, shape (N+1,), seconds.
        positions_m: Positions at the nodes, shape (N+1, 2), metres.
        velocities_mps: Velocities at the nodes, m/s.
    """

    trajectory: Trajectory
    times_s: tuple[float, ...]
    positions_m: np.ndarray
    velocities_mps: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "_rows", list(self.positions_m))  # the node rows (views), for a fast lookup
        object.__setattr__(self, "_pairs", [(x, y) for x, y in self.positions_m.tolist()])  # as floats

    def _node(self, time_s: float, cycle: int) -> bool:
        return 0 <= cycle < len(self.times_s) and self.times_s[cycle] == time_s

    def position_m(self, time_s: float, cycle: int) -> np.ndarray:
        """True position at ``time_s``, the time of node ``cycle`` (any other time is interpolated), metres."""
        times = self.times_s
        if 0 <= cycle < len(times) and times[cycle] == time_s:
            return self._rows[cycle]  # type: ignore[attr-defined,no-any-return]
        return self.trajectory.position_at(time_s)

    def position_floats(self, time_s: float, cycle: int) -> tuple[float, float]:
        """``position_m`` as two floats (the same float64 values, no array), metres."""
        times = self.times_s
        if 0 <= cycle < len(times) and times[cycle] == time_s:
            return self._pairs[cycle]  # type: ignore[attr-defined,no-any-return]
        p = self.trajectory.position_at(time_s)
        return float(p[0]), float(p[1])

    def velocity_mps(self, time_s: float, cycle: int) -> tuple[float, float]:
        """True velocity at ``time_s``, the time of node ``cycle`` (else computed), m/s."""
        if self._node(time_s, cycle):
            return self.velocities_mps[cycle]
        v = self.trajectory.velocity_at(time_s)
        return float(v[0]), float(v[1])


def build_trajectory(slave: SlaveConfig, duration_s: float) -> Trajectory:
    """Integrate the planned path of ``slave`` over ``duration_s`` seconds (at least one step)."""
    n = max(1, math.ceil(duration_s / INTEGRATION_STEP_S))
    path, psi0 = slave.path, math.radians(slave.heading_deg)
    if isinstance(path, StraightPath):
        return _integrate_headings(slave, np.full(n, psi0))
    if isinstance(path, SinusoidPath):
        t_mid = (np.arange(n) + 0.5) * INTEGRATION_STEP_S
        swing = math.radians(path.amplitude_deg) * np.sin(2.0 * math.pi * t_mid / path.period_s)
        return _integrate_headings(slave, psi0 + swing)
    if isinstance(path, WaypointsPath):
        return _pursue(slave, np.asarray(path.points, dtype=float), n)
    if isinstance(path, LawnmowerPath):
        return _pursue(slave, lawnmower_waypoints_m(slave, path, n * slave.speed * INTEGRATION_STEP_S), n)
    raise TypeError(f"unknown path {path!r}")


def _integrate_headings(slave: SlaveConfig, headings_rad: np.ndarray) -> Trajectory:
    step_m = slave.speed * INTEGRATION_STEP_S
    steps = step_m * np.stack([np.cos(headings_rad), np.sin(headings_rad)], axis=1)
    positions = np.vstack(
        [np.asarray(slave.start, dtype=float), np.asarray(slave.start) + np.cumsum(steps, axis=0)]
    )
    times = np.arange(len(headings_rad) + 1) * INTEGRATION_STEP_S
    return Trajectory(times, positions, headings_rad, slave.speed)


def _pursue(slave: SlaveConfig, waypoints_m: np.ndarray, n: int) -> Trajectory:
    """Steer at each waypoint in turn; hold the last heading once all are reached."""
    step_m = slave.speed * INTEGRATION_STEP_S
    pos, heading, target = np.asarray(slave.start, dtype=float), math.radians(slave.heading_deg), 0
    headings = np.empty(n)
    for i in range(n):
        while target < len(waypoints_m) and np.hypot(*(waypoints_m[target] - pos)) <= step_m:
            target += 1
        if target < len(waypoints_m):
            dx, dy = waypoints_m[target] - pos
            heading = math.atan2(dy, dx)
        headings[i] = heading
        pos = pos + step_m * np.array([math.cos(heading), math.sin(heading)])
    return _integrate_headings(slave, headings)


def lawnmower_waypoints_m(slave: SlaveConfig, path: LawnmowerPath, length_m: float) -> np.ndarray:
    """Corner points of a lawnmower survey long enough to cover ``length_m`` of travel, metres."""
    psi = math.radians(slave.heading_deg)
    along = np.array([math.cos(psi), math.sin(psi)])
    side = 1.0 if path.turn == "left" else -1.0
    across = side * np.array([-math.sin(psi), math.cos(psi)])
    legs = math.ceil(length_m / (path.leg_m + path.spacing_m)) + 1
    points, pos = [], np.asarray(slave.start, dtype=float)
    for leg in range(legs):
        pos = pos + (1.0 if leg % 2 == 0 else -1.0) * path.leg_m * along
        points.append(pos)
        pos = pos + path.spacing_m * across
        points.append(pos)
    return np.asarray(points)
