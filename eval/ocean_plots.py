"""The 3-D ocean in the figures (matplotlib, Agg backend, PNG): every vehicle's depth over the mission, drawn
as a depth-versus-time panel under the track figures where the depths differ, and the sound-speed profile
(true and assumed, speed against depth) that the reports of ``cenav run``, ``eval`` and ``reproduce`` draw
where the water has one.

A flat world (every vehicle at one depth, sound at one speed) draws neither: its figures keep their panels.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from channel.acoustic.sound_speed import SoundSpeedProfile
from common.atomic import atomic_write_with
from eval.ocean_summary import DepthSeries, assumed_speed, depth_series, true_profile
from eval.scenario import Scenario


def draw_depths(ax: plt.Axes, series: DepthSeries, slave_colors: Sequence[Any] | None = None) -> None:
    """Depth against time on ``ax``: slaves in ``slave_colors`` (default: the colour cycle), masters in
    black dashes; depth grows downwards."""
    colors = slave_colors or plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, name in enumerate(series.slaves):
        ax.plot(series.times_s, series.depths_m[name], "-", color=colors[i % len(colors)], lw=1.5, label=name)
    for k, name in enumerate(series.masters):
        style = ("--", "-.", ":")[k % 3]
        ax.plot(series.times_s, series.depths_m[name], style, color="black", lw=1.2, alpha=0.7, label=name)
    deepest = max(float(np.max(v)) for v in series.depths_m.values())
    ax.set_ylim(1.35 * deepest + 1.0, -0.04 * deepest - 1.0)  # inverted; room for the legend below
    ax.set_xlabel("time (s)")
    ax.set_ylabel("depth (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=min(6, len(series.depths_m)), loc="lower center")


def track_axes(
    series: DepthSeries | None, figsize: tuple[float, float], dpi: float | None = None
) -> tuple[plt.Figure, Any, Any]:
    """A track figure's axes: ``(fig, plan_ax, None)`` where ``series`` is None or flat (the figure it always
    was), else the plan view over a depth-versus-time panel, ``(fig, plan_ax, depth_ax)``, the figure taller
    by the panel (``dpi``: the figure's, None for matplotlib's default)."""
    if series is None or not series.differ:
        fig, ax = plt.subplots(figsize=figsize, dpi=dpi)
        return fig, ax, None
    width, height = figsize
    fig, (plan, depth) = plt.subplots(
        2, 1, figsize=(width, height + 2.6), dpi=dpi, gridspec_kw={"height_ratios": [height, 2.2]}
    )
    return fig, plan, depth


def plot_depth_range_m(scenario: Scenario, profile: SoundSpeedProfile) -> float:
    """How deep the profile figure reaches: a quarter below the deepest vehicle, or the table's last depth
    where every vehicle is at the surface, metres."""
    deepest = max(float(np.max(v)) for v in depth_series(scenario).depths_m.values())
    return 1.25 * deepest if deepest > 0.0 else max(profile.depths_m[-1], 100.0)


def plot_sound_speed(scenario: Scenario, path: Path) -> Path:
    """The sound speed against depth: the water's profile (its table's depths marked), the ray-mean speed
    c̄ from the first master to each depth, what the slaves assume, each vehicle's depth (a yo-yo's band
    shaded) and c̄ from each master to each slave; written to ``path``."""
    true = true_profile(scenario)
    bottom_m = plot_depth_range_m(scenario, true)
    z = np.linspace(0.0, bottom_m, 400)
    fig, ax = plt.subplots(figsize=(6.5, 6.0))
    ax.plot([true.speed_at_mps(float(d)) for d in z], z, "-", color="black", lw=2.0, label="true profile")
    table = [(c, d) for c, d in zip(true.speeds_mps, true.depths_m, strict=True) if d <= bottom_m]
    if table and not true.is_constant:
        ax.plot(*zip(*table, strict=True), "o", color="black", ms=4, label="table depths")
    top_m = scenario.masters[0].depth_m
    ray = [true.harmonic_mean_mps(top_m, float(d)) for d in z]
    ax.plot(
        ray,
        z,
        "-",
        color="tab:olive",
        lw=1.0,
        alpha=0.8,
        label=f"c̄ along a ray from {scenario.masters[0].name}",
    )
    _draw_assumed(ax, scenario, z)
    _draw_vehicles(ax, scenario, true)
    ax.set_ylim(bottom_m, 0.0)
    ax.set_xlabel("sound speed (m/s)")
    ax.set_ylabel("depth (m)")
    ax.set_title(f"{scenario.name}: sound speed against depth", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, dpi=110))
    plt.close(fig)
    return path


def _draw_assumed(ax: plt.Axes, scenario: Scenario, depths_m: np.ndarray) -> None:
    """What the slaves assume: a vertical line (one speed), a dashed curve (a profile of their own), or a
    legend entry only (the true profile)."""
    label, assumed, speed_mps = assumed_speed(scenario)
    if assumed is None:
        ax.axvline(speed_mps, color="grey", ls="--", lw=1.5, label=f"assumed: {label}")
    elif scenario.filter.assumed_sound_speed.kind != "constant":
        speeds = [assumed.speed_at_mps(float(d)) for d in depths_m]
        ax.plot(speeds, depths_m, "--", color="grey", lw=1.5, label=f"assumed: {label}")
    else:
        ax.plot([], [], " ", label=f"assumed: {label}")


def _draw_vehicles(ax: plt.Axes, scenario: Scenario, true: SoundSpeedProfile) -> None:
    """Each slave's depth (its yo-yo band shaded) and c̄ from every master to it; the masters' depths."""
    series = depth_series(scenario)
    for i, name in enumerate(series.slaves):
        depths = series.depths_m[name]
        color = f"C{i % 10}"  # the slave's colour in the track figures
        if depths.min() != depths.max():
            ax.axhspan(depths.min(), depths.max(), color=color, alpha=0.12)
        mean_m = float(scenario.slaves[i].depth_m)
        ax.axhline(mean_m, color=color, ls=":", lw=1.0)
        ax.annotate(
            name, (1.0, mean_m), xycoords=("axes fraction", "data"), ha="right", va="bottom", fontsize=7
        )
        for m in scenario.masters:
            ax.plot(true.harmonic_mean_mps(m.depth_m, mean_m), mean_m, "x", color=color, ms=6)
    for m in scenario.masters:
        if m.depth_m > 0.0:
            ax.axhline(m.depth_m, color="black", ls="--", lw=0.8, alpha=0.6)
            ax.annotate(m.name, (0.0, m.depth_m), xycoords=("axes fraction", "data"), va="bottom", fontsize=7)
    ax.plot([], [], "x", color="grey", label="c̄ along each master's ray to a slave")
