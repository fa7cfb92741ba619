"""Master planners: open-loop joint action plans over the mission.

The paper computes the MDP state from the *planned* (noise-free) positions, so a planner's output is a
deterministic function of the planning problem and its own generator: every master, in whatever
process, computes the same joint plan and executes its own column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from agents.config import FilterConfig, MasterConfig, MdpConfig, MissionConfig, NoiseConfig, SlaveConfig
from agents.models.depth import depth_track
from agents.models.kinematics import advance_pose, wrap_angle_rad, zero_turn_action
from agents.models.paths import build_trajectory
from channel.acoustic.config import ChannelConfig


@dataclass(frozen=True)
class SensingModel:
    """What an information planner predicts the slaves' localisation with.

    Attributes:
        distance_std_m: Slave odometry distance noise per cycle, metres.
        heading_std_rad: Slave heading noise, radians.
        range_std_m: Range noise, metres.
        initial_std_m: Standard deviation of the known launch position, metres.
        range_window_m: ``(r_min, r_fit)``: the master–slave ranges the cost keeps, metres.
        channel: The acoustic channel (which pings reach a slave, and with what probability).
        depth_offsets_m: Slave depth minus master depth of every (master, slave) pair at every node
            0..N, metres, nested master, slave, node (empty: every vehicle at one depth, the flat world;
            ``docs/ocean.md``).
        master_position_var_m2: Per master, the variance per axis of the position it broadcasts, m²
            (``noise.master_gps_std_m``² for a master at the surface; empty: every master knows where it
            is).  Along the line of sight it adds to each range's variance as it does to the bound's.
    """

    distance_std_m: float
    heading_std_rad: float
    range_std_m: float
    initial_std_m: float
    range_window_m: tuple[float, float]
    channel: ChannelConfig
    depth_offsets_m: tuple[tuple[tuple[float, ...], ...], ...] = ()
    master_position_var_m2: tuple[float, ...] = ()


def sensing_model(
    noise: NoiseConfig,
    filter_config: FilterConfig,
    channel: ChannelConfig,
    range_window_m: tuple[float, float],
    depth_offsets_m: tuple[tuple[tuple[float, ...], ...], ...] = (),
    masters: list[MasterConfig] | None = None,
) -> SensingModel:
    """The sensing model of a scenario's ``[noise]``, ``[filter]`` and ``[channel]`` and its range window
    (and the vehicles' ``depth_offsets_m``, ``vehicle_depth_offsets_m``; with ``masters``, the GPS noise
    of those at the surface)."""
    return SensingModel(
        distance_std_m=noise.slave_distance_std_m,
        heading_std_rad=noise.slave_heading_std_rad,
        range_std_m=noise.range_std_m,
        initial_std_m=filter_config.initial_std_m,
        range_window_m=(float(range_window_m[0]), float(range_window_m[1])),
        channel=channel,
        depth_offsets_m=depth_offsets_m,
        master_position_var_m2=master_gps_var_m2(noise, masters or []),
    )


def window_excess_m(ranges_m: Any, window_m: tuple[float, float], xp: Any = np) -> Any:
    """Metres of each range outside the window [r_min, r_fit] (0 inside), elementwise: (r_min − r)⁺ +
    (r − r_fit)⁺, at most one of them positive; NaN stays NaN.  ``xp``: numpy, or torch for tensors."""
    low_m, high_m = window_m
    return xp.clip(low_m - ranges_m, 0.0, None) + xp.clip(ranges_m - high_m, 0.0, None)


def master_gps_var_m2(noise: NoiseConfig, masters: list[MasterConfig]) -> tuple[float, ...]:
    """Each master's broadcast-position variance per axis, m²: σ_gps² at the surface with GPS, else 0
    (empty where no master has GPS noise).  A dead-reckoning master's growing error is left out."""
    stds_m = [noise.gps_std_m(m.depth_m) for m in masters]
    return tuple(s**2 for s in stds_m) if any(stds_m) else ()


def vehicle_depth_offsets_m(
    masters: list[MasterConfig], slaves: list[SlaveConfig], steps: int, dt_s: float
) -> tuple[tuple[tuple[float, ...], ...], ...]:
    """Slave depth − master depth of every (master, slave) pair at nodes 0..N (master, slave, node),
    metres; empty where they are all 0 (the flat world)."""
    tracks = [depth_track(s.depth_m, s.depth_profile) for s in slaves]
    offsets = tuple(
        tuple(tuple(t.at_m(k * dt_s) - m.depth_m for k in range(steps + 1)) for t in tracks) for m in masters
    )
    flat = all(t.at_surface for t in tracks) and all(m.depth_m == 0.0 for m in masters)
    return () if flat else offsets


@dataclass(frozen=True)
class PlanningProblem:
    """Everything a planner may use.

    Attributes:
        steps: Number of cycles N.
        dt_s: Cycle length Δt, seconds.
        master_names: Master names, in scenario order (the plan's column order).
        master_starts_m: Master launch positions, shape (M, 2), metres.
        master_headings_rad: Initial master headings, shape (M,), radians.
        master_speeds_mps: Master speeds, shape (M,), m/s.
        slave_names: Slave names, in scenario order.
        slave_nodes_m: Planned slave positions at nodes 0..N, shape (S, N+1, 2), metres.
        actions_rps: Turn rates of the action set, shape (A,), rad/s.
        sensing: The slaves' sensors, the channel and the range window (``None``: not given; planners
            that predict localisation, such as ``fim``, need it).
    """

    steps: int
    dt_s: float
    master_names: tuple[str, ...]
    master_starts_m: np.ndarray
    master_headings_rad: np.ndarray
    master_speeds_mps: np.ndarray
    slave_names: tuple[str, ...]
    slave_nodes_m: np.ndarray
    actions_rps: np.ndarray
    sensing: SensingModel | None = None


def planning_problem(
    mission: MissionConfig,
    masters: list[MasterConfig],
    slaves: list[SlaveConfig],
    mdp: MdpConfig,
    sensing: SensingModel | None = None,
) -> PlanningProblem:
    """Build the planning problem of a scenario's parts (``sensing`` for information planners)."""
    duration_s = mission.steps * mission.dt
    nodes = [build_trajectory(s, duration_s).nodes_m(mission.steps, mission.dt) for s in slaves]
    return PlanningProblem(
        steps=mission.steps,
        dt_s=mission.dt,
        master_names=tuple(m.name for m in masters),
        master_starts_m=np.array([m.start for m in masters], dtype=float),
        master_headings_rad=np.radians([m.heading_deg for m in masters]),
        master_speeds_mps=np.array([m.speed for m in masters], dtype=float),
        slave_names=tuple(s.name for s in slaves),
        slave_nodes_m=np.stack(nodes),
        actions_rps=np.asarray(mdp.actions_rps, dtype=float),
        sensing=sensing,
    )


def master_tracks_m(problem: PlanningProblem, plan: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planned master positions (M, N+1, 2) and headings (M, N+1) when executing ``plan`` (N, M)."""
    m, n = len(problem.master_names), problem.steps
    pos = np.zeros((m, n + 1, 2))
    head = np.zeros((m, n + 1))
    pos[:, 0], head[:, 0] = problem.master_starts_m, problem.master_headings_rad
    for k in range(n):
        omega = problem.actions_rps[plan[k]]
        x, y, h = advance_pose(
            pos[:, k, 0], pos[:, k, 1], head[:, k], problem.master_speeds_mps, omega, problem.dt_s
        )
        pos[:, k + 1, 0], pos[:, k + 1, 1], head[:, k + 1] = x, y, h
    return pos, head


class Planner(Protocol):
    """A master planner: the joint action plan, as indices into ``problem.actions_rps``."""

    def plan(self, problem: PlanningProblem, rng: np.random.Generator) -> np.ndarray:
        """Return the action indices of every master at nodes 0..N-1, shape (N, M), integer."""
        ...


class StraightPlanner:
    """Masters hold their initial heading (the action nearest zero turn rate)."""

    def plan(self, problem: PlanningProblem, rng: np.random.Generator) -> np.ndarray:
        """Hold course."""
        return np.full(
            (problem.steps, len(problem.master_names)), zero_turn_action(problem.actions_rps), dtype=np.int64
        )


class RandomPlanner:
    """Uniform random actions from the planner's generator."""

    def plan(self, problem: PlanningProblem, rng: np.random.Generator) -> np.ndarray:
        """Draw every action uniformly."""
        return rng.integers(0, len(problem.actions_rps), size=(problem.steps, len(problem.master_names)))


class ZigzagPlanner:
    """Legs of ``leg_steps`` cycles at ``course ± amplitude``, masters in anti-phase.

    The centre course is the slaves' mean course (the direction of the sum of every slave's planned
    displacement over the mission), so the masters sweep across the fleet's own track whatever way it
    goes; ``course_deg`` overrides it with a fixed course.  Each cycle a master takes the action that brings
    its heading nearest its leg's target.
    """

    def __init__(self, course_deg: float | None = None, amplitude_deg: float = 45.0, leg_steps: int = 10) -> None:
        self.course_rad: float | None = None if course_deg is None else math.radians(course_deg)
        self.amplitude_rad, self.leg_steps = math.radians(amplitude_deg), leg_steps

    def centre_course_rad(self, problem: PlanningProblem) -> float:
        """The fixed course, or the slaves' mean course (their initial master heading where they do not move)."""
        if self.course_rad is not None:
            return self.course_rad
        travel = np.sum(problem.slave_nodes_m[:, -1] - problem.slave_nodes_m[:, 0], axis=0)
        if not np.any(travel):
            return float(np.mean(problem.master_headings_rad))
        return math.atan2(float(travel[1]), float(travel[0]))

    def target_heading_rad(self, master_index: int, step: int, course_rad: float | None = None) -> float:
        """Target heading of master ``master_index`` during cycle ``step`` about ``course_rad`` (default:
        the fixed course; 45° where there is none)."""
        sign = 1.0 if (step // self.leg_steps + master_index) % 2 == 0 else -1.0
        centre = course_rad if course_rad is not None else self.course_rad
        return (math.radians(45.0) if centre is None else centre) + sign * self.amplitude_rad

    def plan(self, problem: PlanningProblem, rng: np.random.Generator) -> np.ndarray:
        """Steer each master toward its leg's target heading."""
        m = len(problem.master_names)
        course = self.centre_course_rad(problem)
        heading = problem.master_headings_rad.astype(float).copy()
        plan = np.zeros((problem.steps, m), dtype=np.int64)
        for k in range(problem.steps):
            for i in range(m):
                after = heading[i] + problem.actions_rps * problem.dt_s
                miss = np.abs(wrap_angle_rad(after - self.target_heading_rad(i, k, course)))
                plan[k, i] = int(np.argmin(miss))
            heading = heading + problem.actions_rps[plan[k]] * problem.dt_s
        return plan
