"""The 3-D ocean of a scenario as its reports describe it: every vehicle's planned depth over the mission,
whether the water (or the slaves' assumption) has a sound-speed profile, and the report section on it.

No plotting here (``eval.ocean_plots`` draws): the report writers import this without matplotlib.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from agents.cores.factory import assumed_sound_speed
from agents.models.depth import depth_track
from channel.acoustic.sound_speed import SoundSpeedProfile, sound_speed_profile
from eval.scenario import Scenario

DEPTH_SAMPLES_PER_CYCLE = 10
"""Depth samples per acoustic cycle (a yo-yo's turns are drawn to a tenth of a cycle)."""
SOUND_SPEED_FIGURE = "sound_speed.png"
"""The profile figure's file name in an output directory."""


@dataclass(frozen=True)
class DepthSeries:
    """Every vehicle's depth over the mission.

    Attributes:
        times_s: Sample times, seconds, shape (T,).
        depths_m: Vehicle name → its depth at each sample, metres, positive down, shape (T,).
        masters: Master names, in scenario order.
        slaves: Slave names, in scenario order.
    """

    times_s: np.ndarray
    depths_m: Mapping[str, np.ndarray]
    masters: Sequence[str]
    slaves: Sequence[str]

    @property
    def differ(self) -> bool:
        """Whether any two depths differ (between vehicles or over time): a depth panel says something."""
        values = np.concatenate([np.asarray(v, dtype=float) for v in self.depths_m.values()])
        return bool(values.size) and bool(values.min() != values.max())


def depth_series(scenario: Scenario) -> DepthSeries:
    """The planned depth of every master (held) and slave (held or a yo-yo) over the mission, metres."""
    steps, dt_s = scenario.mission.steps, scenario.mission.dt
    times_s = np.linspace(0.0, steps * dt_s, steps * DEPTH_SAMPLES_PER_CYCLE + 1)
    depths = {m.name: np.full(times_s.shape, m.depth_m) for m in scenario.masters}
    for s in scenario.slaves:
        track = depth_track(s.depth_m, s.depth_profile)
        depths[s.name] = np.array([track.at_m(float(t)) for t in times_s])
    return DepthSeries(times_s, depths, [m.name for m in scenario.masters], [s.name for s in scenario.slaves])


def has_profile(scenario: Scenario) -> bool:
    """Whether the water or the slaves' assumption has a sound-speed profile (not one constant speed)."""
    kinds = (scenario.environment.sound_speed.kind, scenario.filter.assumed_sound_speed.kind)
    return any(kind != "constant" for kind in kinds)


def true_profile(scenario: Scenario) -> SoundSpeedProfile:
    """The water's sound-speed profile (one speed, ``channel.sound_speed_mps``, for ``kind = "constant"``)."""
    return sound_speed_profile(scenario.environment.sound_speed, scenario.channel.sound_speed_mps)


def assumed_speed(scenario: Scenario) -> tuple[str, SoundSpeedProfile | None, float]:
    """What the slaves assume: ``(description, profile, speed)``, the profile None for one constant speed
    (then ``speed``, m/s; else 0)."""
    speed_mps, profile = assumed_sound_speed(
        scenario.filter, scenario.environment, scenario.channel.sound_speed_mps
    )
    if profile is None:
        return f"one speed, {speed_mps:g} m/s, at every depth", None, speed_mps
    own = scenario.filter.assumed_sound_speed.kind != "constant"
    return ("a profile of their own" if own else "the true profile"), profile, 0.0


def sound_speed_markdown(scenario: Scenario, figure: str = SOUND_SPEED_FIGURE) -> str:
    """A report section on the water: the ray-mean speed from each master to each slave, what the slaves
    assume, and the profile figure (relative path ``figure``); "" where there is no profile."""
    if not has_profile(scenario):
        return ""
    true = true_profile(scenario)
    label, assumed, speed_mps = assumed_speed(scenario)
    lines = ["", "## Sound speed", "", f"The slaves turn travel time into range with {label}.", ""]
    lines += [
        "| slave | depth (m) | master | c̄ true (m/s) | c̄ assumed (m/s) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for s in scenario.slaves:
        for m in scenario.masters:
            c_true = true.harmonic_mean_mps(m.depth_m, s.depth_m)
            c_assumed = speed_mps if assumed is None else assumed.harmonic_mean_mps(m.depth_m, s.depth_m)
            lines.append(f"| {s.name} | {s.depth_m:g} | {m.name} | {c_true:.1f} | {c_assumed:.1f} |")
    return "\n".join([*lines, "", f"![sound speed against depth]({figure})", ""])
