"""Build agent cores from a scenario's component configs and the root seed.

Every noise source draws from its own child generator (``common.seeding``), fixed before the run, so
all methods of one comparison see the same noise and a distributed agent builds the very core an
in-process run builds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import msgspec
import numpy as np

from agents.config import (
    EnvironmentConfig,
    FilterConfig,
    NoiseConfig,
    RangeOutlierConfig,
    SlaveConfig,
    report_offsets_s,
)
from agents.cores.agent_mission import AgentMission
from agents.cores.master import MasterCore, MasterMotion, MasterNavigation, Replanner
from agents.cores.slave import ReportSchedule, SlaveCore, SlaveNoise, SlaveSensors
from agents.estimation.clock import ClockRangeEkf
from agents.estimation.filters import SlaveFilter
from agents.models.depth import depth_track
from agents.models.guidance import GuidedMotion, LineOfSight
from agents.models.noise import gaussian
from agents.models.paths import Trajectory, build_trajectory
from agents.planning.planners import Planner, PlanningProblem
from agents.registry import resolve_filter
from channel.acoustic.config import transmit_offset_s
from channel.acoustic.link_noise import filter_budget
from channel.acoustic.sound_speed import SoundSpeedProfile, sound_speed_profile
from common.memo import BoundedMemo
from common.seeding import child_rng


def range_outliers_m(
    config: RangeOutlierConfig, count: int, rng: np.random.Generator, draw: bool = True
) -> np.ndarray:
    """Excess path of ``count`` ranges, metres: with probability p uniform on [lo, hi], else 0.

    Both draws are made for every range (one uniform for the event, one for the excess), so a higher p
    makes a superset of the outliers with the same excesses.
    """
    if not draw or config.probability == 0.0:
        return np.zeros(count)
    event = rng.random(count) < config.probability
    return np.where(event, rng.uniform(config.excess_min_m, config.excess_max_m, count), 0.0)


def slave_noise(
    seed: int,
    slave: str,
    master_names: Sequence[str],
    steps: int,
    noise: NoiseConfig,
    draw: bool = True,
    submerged: bool = False,
    link_noise: bool = False,
) -> SlaveNoise:
    """Draw every noise sample of ``slave`` from its child generators (zeros with ``draw=False``); a
    ``submerged`` slave's depth readings too (one at each ping, from their own generators).  With
    ``link_noise`` the channel times each range with its own noise (``channel.range_noise.kind = "snr"``):
    the ranges' Gaussian draws are zeros (the outliers stay)."""
    odo_rng = child_rng(seed, "slave", slave, "odometry")
    odometry = np.column_stack(
        [
            gaussian(draw, noise.slave_distance_std_m, (steps,), odo_rng),
            gaussian(draw, noise.slave_heading_std_rad, (steps,), odo_rng),
        ]
    )
    ranges = {
        m: gaussian(
            draw and not link_noise,
            noise.range_std_m,
            (steps + 1,),
            child_rng(seed, "slave", slave, "range", m),
        )
        + range_outliers_m(
            noise.range_outliers, steps + 1, child_rng(seed, "slave", slave, "outlier", m), draw
        )
        for m in master_names
    }
    if not submerged:
        return SlaveNoise(odometry=odometry, ranges_m=ranges)
    depths = {
        m: gaussian(draw, noise.depth_std_m, (steps + 1,), child_rng(seed, "slave", slave, "depth", m))
        for m in master_names
    }
    return SlaveNoise(odometry=odometry, ranges_m=ranges, depths_m=depths)


def assumed_sound_speed(
    config: FilterConfig, environment: EnvironmentConfig, channel_speed_mps: float
) -> tuple[float, SoundSpeedProfile | None]:
    """The sound speed a slave assumes: ``(speed, None)`` for a constant one, ``(0, profile)`` for a
    profile (``filter.assumed_sound_speed_mps``, else ``filter.assumed_sound_speed``, else the true water)."""
    if config.assumed_sound_speed_mps > 0.0:
        return config.assumed_sound_speed_mps, None
    for table in (config.assumed_sound_speed, environment.sound_speed):
        if table.kind != "constant":
            return 0.0, sound_speed_profile(table, channel_speed_mps)
    return channel_speed_mps, None


def make_filter(
    config: FilterConfig, start_m: np.ndarray, initial_covariance_m2: np.ndarray, rng: np.random.Generator
) -> SlaveFilter:
    """The slave filter ``config.kind`` names: ``cls.from_config(start, P0, config, rng)`` where the class
    has it (the built-ins: gate, particle count, the slave's own filter generator), else ``cls(start, P0)``.
    ``clock`` ≠ ``"none"`` augments the EKF with the modem clock's states (``ClockRangeEkf``)."""
    if config.clock != "none" and config.kind == "ekf":
        return ClockRangeEkf.from_config(start_m, initial_covariance_m2, config, rng)
    cls = resolve_filter(config.kind)
    from_config = getattr(cls, "from_config", None)
    if from_config is not None:
        return from_config(start_m, initial_covariance_m2, config, rng)  # type: ignore[no-any-return]
    return cls(start_m, initial_covariance_m2)  # type: ignore[no-any-return]


_TRAJECTORIES: BoundedMemo[tuple[bytes, float], Trajectory] = BoundedMemo(64, "planned paths")
"""Planned paths by (slave config, duration): a path draws nothing, so every seed shares it (read-only)."""


def planned_trajectory(slave: SlaveConfig, duration_s: float) -> Trajectory:
    """``build_trajectory(slave, duration_s)``, integrated once per process for each slave config; its
    arrays are read-only (the path is shared by every mission that asks for it)."""
    key = (msgspec.msgpack.encode(slave), duration_s)
    trajectory = _TRAJECTORIES.get(key)
    if trajectory is None:
        trajectory = build_trajectory(slave, duration_s)
        for array in (trajectory.times_s, trajectory.positions_m, trajectory.headings_rad):
            array.setflags(write=False)
        _TRAJECTORIES.put(key, trajectory)
    return trajectory


def build_slave(
    mission: AgentMission,
    index: int,
    *,
    seed: int,
    filter_config: FilterConfig | None = None,
    draw_noise: bool = True,
) -> SlaveCore:
    """Build slave ``index`` of ``mission`` with its path, filter, sensors, noise, motion and report schedule.

    ``filter_config`` replaces the mission's ``[filter]`` (a method's own filter kind); ``guidance.mode =
    "estimate"`` steers the true track by LOS guidance on the slave's estimate; ``reports`` (when enabled)
    schedules its reports in the slave's slot.
    """
    slave, config = mission.slaves[index], filter_config or mission.filter
    channel, dt_s = mission.channel, mission.mission.dt
    masters = [m.name for m in mission.masters]
    trajectory = planned_trajectory(slave, mission.mission.steps * dt_s)
    p0 = np.eye(2) * config.initial_std_m**2
    speed_mps, profile = assumed_sound_speed(config, mission.environment, channel.sound_speed_mps)
    filt = make_filter(config, trajectory.position_at(0.0), p0, child_rng(seed, "slave", slave.name, "filter"))
    sensors = SlaveSensors(
        distance_std_m=mission.noise.slave_distance_std_m,
        heading_std_rad=mission.noise.slave_heading_std_rad,
        range_std_m=mission.noise.range_std_m,
        sound_speed_mps=speed_mps,
        delay_aware=config.delay_aware,
        max_lag_cycles=config.max_lag_cycles,
        late_ranges=channel.kind != "ideal",  # the ideal channel hands every ping over at its transmit time
        debias_odometry=config.debias_odometry,
        depth_std_m=mission.noise.depth_std_m,
        slant=config.slant,
        assumed_profile=profile,
        range_budget=filter_budget(channel, config.range_noise),
        master_uncertainty=config.master_uncertainty,
    )
    depth = depth_track(slave.depth_m, slave.depth_profile)
    steps, submerged = mission.mission.steps, not depth.at_surface
    link = channel.kind == "acoustic" and channel.range_noise.kind == "snr"
    draws = slave_noise(seed, slave.name, masters, steps, mission.noise, draw_noise, submerged, link)
    water = mission.environment.current
    motion = None
    if mission.guidance.mode == "estimate":
        guidance = mission.guidance
        los = LineOfSight(trajectory.positions_m, guidance.lookahead_m, guidance.max_turn_rate_rps)
        start = (float(slave.start[0]), float(slave.start[1]))
        heading = float(trajectory.headings_rad[0])
        motion = GuidedMotion(los, start, heading, trajectory.speed_mps, dt_s, water)
    schedule = None
    if mission.reports.enabled:
        offset_s = report_offsets_s(channel, len(masters), len(mission.slaves), dt_s)[index]
        schedule = ReportSchedule(mission.reports.period_cycles, offset_s)
    return SlaveCore(
        name=slave.name,
        trajectory=trajectory,
        dt_s=dt_s,
        filt=filt,
        sensors=sensors,
        noise=draws,
        motion=motion,
        reports=schedule,
        current=water,
        depth=depth,
    )


def build_master(
    mission: AgentMission, index: int, *, plan: np.ndarray, seed: int, replanner: Replanner | None = None
) -> MasterCore:
    """Build master ``index`` of ``mission`` executing column ``index`` of the joint ``plan`` (drifting with
    the current), or replanning every cycle with ``replanner``."""
    master, noise, steps = mission.masters[index], mission.noise, mission.mission.steps
    column = np.asarray(plan[:, index], dtype=np.int64)
    motion = MasterMotion(
        start_m=(float(master.start[0]), float(master.start[1])),
        heading_rad=math.radians(master.heading_deg),
        speed_mps=master.speed,
        actions=column,
        turn_rates_rps=np.asarray(mission.mdp.actions_rps, dtype=float)[column],
        depth_m=master.depth_m,
    )
    rng = child_rng(seed, "master", master.name, "odometry")
    odo = np.column_stack(
        [
            gaussian(True, noise.master_distance_std_m, (steps,), rng),
            gaussian(True, noise.master_heading_std_rad, (steps,), rng),
        ]
    )
    gps_std_m = noise.gps_std_m(master.depth_m)
    gps = gps_std_m > 0.0
    gps_noise = (
        gaussian(True, gps_std_m, (steps + 1, 2), child_rng(seed, "master", master.name, "gps"))
        if gps
        else None
    )
    navigation = MasterNavigation(
        dead_reckon=noise.masters_dead_reckon and not gps,
        odometry_noise=odo,
        distance_std_m=noise.master_distance_std_m,
        heading_std_rad=noise.master_heading_std_rad,
        gps_noise_m=gps_noise,
        gps_std_m=gps_std_m,
    )
    offset_s = transmit_offset_s(mission.channel, index, plan.shape[1], mission.mission.dt)
    return MasterCore(
        name=master.name,
        motion=motion,
        dt_s=mission.mission.dt,
        transmit_offset_s=offset_s,
        navigation=navigation,
        current=mission.environment.current,
        replanner=replanner,
    )


def compute_plan(planner: Planner, problem: PlanningProblem, seed: int) -> np.ndarray:
    """Run ``planner`` on ``problem`` with the run's planner generator; check the plan's shape."""
    plan = np.asarray(planner.plan(problem, child_rng(seed, "planner")), dtype=np.int64)
    expected = (problem.steps, len(problem.master_names))
    if plan.shape != expected or plan.min(initial=0) < 0 or plan.max(initial=0) >= len(problem.actions_rps):
        raise ValueError(
            f"planner returned a plan of shape {plan.shape} (expected {expected}) or bad indices"
        )
    return plan
