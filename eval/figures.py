"""The paper's Figures 6–14 from a reproduction, as PNG (matplotlib, Agg backend).

6–7: elite angle and distance cost per CE iteration; 8: the masters' planned tracks and the slaves' paths;
9: master–slave ranges; 10: the angle each slave subtends between the masters; 11: the probability of the
action the greedy policy takes; 12: dead-reckoned tracks; 13: cooperative (EKF) tracks; 14: position
errors over time, dead reckoning against cooperative navigation.  Where the vehicles' depths differ, the
track figures (8, 12, 13) carry a depth-versus-time panel under the plan view.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from agents.planning.planners import PlanningProblem, master_tracks_m
from agents.planning.policy import PolicyTrace, StateSpec, pair_geometry_signed
from channel.messages import NodeRecord
from common.atomic import atomic_write_with
from eval.metrics import by_agent
from eval.ocean_plots import draw_depths, track_axes
from eval.ocean_summary import DepthSeries
from eval.plots import draw_ellipses

DPI = 110


@dataclass(frozen=True)
class FigureData:
    """What the figures need.

    Attributes:
        histories: Per training seed, its ``training.csv`` rows (dicts of floats).
        chosen_seed: The training seed whose policy is evaluated.
        problem: The planning problem.
        spec: The state encoding.
        trace: The greedy policy's rollout (plan, features, probabilities).
        records: Node records of one cooperative mission with the trained policy.
        record_seed: That mission's noise seed.
        errors_m: Method → position errors, shape (seeds, S, N), metres (at least ``dr`` and ``ce``).
        slave_names: Slave names.
        master_names: Master names.
        depths: Every vehicle's depth over the mission; where they differ, the track figures (8, 12, 13)
            gain a depth-versus-time panel (None: no panel).
    """

    histories: Mapping[int, Sequence[Mapping[str, float]]]
    chosen_seed: int
    problem: PlanningProblem
    spec: StateSpec
    trace: PolicyTrace
    records: Sequence[NodeRecord]
    record_seed: int
    errors_m: Mapping[str, np.ndarray]
    slave_names: Sequence[str]
    master_names: Sequence[str]
    depths: DepthSeries | None = None


def _finish(
    fig: plt.Figure, ax: Any, path: Path, xlabel: str, ylabel: str, title: str, **legend: Any
) -> Path:
    """Label, grid and legend (font size 8 unless ``legend`` says otherwise) a one-axes figure, then save it."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(**{"fontsize": 8, **legend})
    return _save(fig, path)


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, dpi=DPI))
    plt.close(fig)
    return path


def _cost_curves(data: FigureData, key: str, title: str, ylabel: str, path: Path, log: bool) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for seed, rows in sorted(data.histories.items()):
        it = [r["iteration"] for r in rows]
        val = [r[key] for r in rows]
        chosen = seed == data.chosen_seed
        label = f"seed {seed}" + (" (evaluated)" if chosen else "")
        ax.plot(it, val, lw=2.0 if chosen else 1.0, alpha=1.0 if chosen else 0.6, label=label)
    if log:
        ax.set_yscale("symlog", linthresh=1.0)
    return _finish(fig, ax, path, "CE iteration", ylabel, title)


def fig_tracks_planned(data: FigureData, path: Path) -> Path:
    """Fig. 8: the masters' tracks under the greedy policy and the slaves' planned paths."""
    pos, _ = master_tracks_m(data.problem, data.trace.plan)
    fig, ax, depth_ax = track_axes(data.depths, (7, 6.5))
    for j, name in enumerate(data.slave_names):
        p = data.problem.slave_nodes_m[j]
        ax.plot(p[:, 0], p[:, 1], "-", lw=1.5, label=f"{name} (planned)")
        ax.plot(*p[0], "o", color=ax.lines[-1].get_color())
    for i, name in enumerate(data.master_names):
        ax.plot(pos[i, :, 0], pos[i, :, 1], "--", lw=1.8, label=f"{name} (CE)")
        ax.plot(*pos[i, 0], "^", color=ax.lines[-1].get_color())
    ax.set_aspect("equal", adjustable="datalim")
    if depth_ax is not None and data.depths is not None:
        draw_depths(depth_ax, data.depths)
    return _finish(
        fig, ax, path, "x east (m)", "y north (m)", "Fig. 8: master tracks from the trained policy"
    )


def _geometry(data: FigureData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, ranges (N+1, M, S) and the signed cos of every pair's angle (N+1, P, S) along the greedy plan."""
    pos, _ = master_tracks_m(data.problem, data.trace.plan)
    s = data.problem.slave_nodes_m
    ranges, cos = pair_geometry_signed(pos[:, :, 0].T, pos[:, :, 1].T, s[:, :, 0].T, s[:, :, 1].T, data.spec)
    t = np.arange(data.problem.steps + 1) * data.problem.dt_s
    return t, ranges, cos


def fig_ranges(data: FigureData, path: Path) -> Path:
    """Fig. 9: every master–slave range, with the band [r_min, r_fit]."""
    t, ranges, _ = _geometry(data)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, m in enumerate(data.master_names):
        for j, s in enumerate(data.slave_names):
            ax.plot(t, ranges[:, i, j], lw=1.2, label=f"{m}–{s}")
    edges = data.spec.range_edges_m
    ax.axhspan(edges[0], edges[-1], color="green", alpha=0.07, label="navigation band")
    for e in edges:
        ax.axhline(e, color="grey", ls=":", lw=1)
    return _finish(
        fig, ax, path, "time (s)", "range (m)", "Fig. 9: relative distance between masters and slaves", fontsize=7, ncol=2
    )


def fig_angles(data: FigureData, path: Path) -> Path:
    """Fig. 10: the angle each slave subtends between the two masters (degrees)."""
    t, _, cos = _geometry(data)
    fig, ax = plt.subplots(figsize=(7, 4))
    for q, (i, k) in enumerate(data.spec.pairs):
        for j, name in enumerate(data.slave_names):
            label = name if len(data.spec.pairs) == 1 else f"{name} ({data.master_names[i]}, {data.master_names[k]})"
            ax.plot(t, np.degrees(np.arccos(np.clip(cos[:, q, j], -1.0, 1.0))), lw=1.2, label=label)
    ax.axhline(90.0, color="grey", ls=":", lw=1)
    ax.set_ylim(0, 180)
    return _finish(
        fig, ax, path, "time (s)", "angle subtended (deg)", "Fig. 10: measured angle between the masters at each slave"
    )


def fig_action_probabilities(data: FigureData, path: Path) -> Path:
    """Fig. 11: probability the policy gives the action each master takes, per node: one panel per master,
    each on its own scale (a greedy policy's probabilities sit near 1, where two masters would overlap)."""
    probs = data.trace.probabilities  # (N, M, A)
    taken = np.take_along_axis(probs, data.trace.plan[..., None], axis=-1)[..., 0]
    t = np.arange(data.problem.steps) * data.problem.dt_s
    count = len(data.master_names)
    fig, axes = plt.subplots(count, 1, figsize=(7, 1.4 + 1.8 * count), sharex=True, squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (ax, name) in enumerate(zip(axes[:, 0], data.master_names, strict=True)):
        p = taken[:, i]
        ax.plot(t, p, "o-", ms=2.5, lw=0.8, color=colors[i % len(colors)], label=f"{name} (mean {p.mean():.4f}, min {p.min():.4f})")
        low = float(p.min())
        ax.set_ylim(max(0.0, low - 0.1 * (1.0 - low) - 1e-3), 1.0 + 0.05 * (1.0 - low) + 1e-3)
        ax.set_ylabel("P(chosen)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[0, 0].set_title("Fig. 11: probability of each master AUV selecting its action", fontsize=10)
    axes[-1, 0].set_xlabel("time (s)")
    return _save(fig, path)


def _tracks(data: FigureData, field: str, title: str, path: Path) -> Path:
    groups = by_agent(data.records)
    fig, ax, depth_ax = track_axes(data.depths, (7, 6.5))
    colors = []
    for name in data.slave_names:
        rows = groups.get(name, [])
        true = np.array([r.true_m for r in rows])
        est = np.array([getattr(r, field) for r in rows])
        (line,) = ax.plot(true[:, 0], true[:, 1], "-", lw=1.8, label=f"{name} true")
        colors.append(line.get_color())
        ax.plot(est[:, 0], est[:, 1], "--", lw=1.2, color=line.get_color(), label=f"{name} {'DR' if field == 'dr_m' else 'EKF'}")
        if field == "nav_m":
            draw_ellipses(ax, rows, line.get_color())
    ax.set_aspect("equal", adjustable="datalim")
    if depth_ax is not None and data.depths is not None:
        draw_depths(depth_ax, data.depths, colors)
    note = "\n2σ ellipses of the EKF covariance every few nodes" if field == "nav_m" else ""
    return _finish(
        fig, ax, path, "x east (m)", "y north (m)", f"{title} (noise seed {data.record_seed}){note}", ncol=2
    )


def fig_errors(data: FigureData, path: Path) -> Path:
    """Fig. 14: position error over time per slave: DR and cooperative (mean over seeds, 5–95 % band)."""
    n = data.problem.steps
    t = np.arange(1, n + 1) * data.problem.dt_s
    fig, axes = plt.subplots(len(data.slave_names), 1, figsize=(7, 2.4 * len(data.slave_names)), sharex=True)
    axes = np.atleast_1d(axes)
    for j, (ax, name) in enumerate(zip(axes, data.slave_names, strict=True)):
        for method, style in (("dr", "-"), ("ce", "-")):
            if method not in data.errors_m:
                continue
            e = data.errors_m[method][:, j, :]
            label = "DR" if method == "dr" else "cooperative (CE + EKF)"
            (line,) = ax.plot(t, e.mean(axis=0), style, lw=1.5, label=label)
            lo, hi = np.percentile(e, [5, 95], axis=0)
            ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.15)
        ax.set_ylabel(f"{name} error (m)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"Fig. 14: localisation error (mean and 5–95 % over {len(next(iter(data.errors_m.values())))} seeds)")
    axes[-1].set_xlabel("time (s)")
    return _save(fig, path)


def fig_methods(metrics: Mapping[str, Any], path: Path) -> Path:
    """Extra: average and maximum error per method and slave: the mean over seeds with its 95 % bootstrap
    interval (log axis only where every interval's lower end is positive)."""
    methods = metrics["methods"]
    names = list(methods)
    slaves = list(methods[names[0]]["slaves"])
    seeds = len(metrics.get("seeds", [])) or methods[names[0]]["slaves"][slaves[0]]["runs"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    width = 0.8 / len(names)
    for ax, key in zip(axes, ("avg_error_m", "max_error_m"), strict=True):
        lows = []
        for i, m in enumerate(names):
            entries = [methods[m]["slaves"][s] for s in slaves]
            vals = np.array([e[key] for e in entries], dtype=float)
            ci = np.array([e.get(f"{key}_ci95", (v, v)) for e, v in zip(entries, vals, strict=True)], dtype=float)
            ci = np.where(np.isfinite(ci), ci, vals[:, None])
            lows += list(ci[:, 0])
            yerr = np.abs(np.stack([vals - ci[:, 0], ci[:, 1] - vals]))
            ax.errorbar(np.arange(len(slaves)) + i * width, vals, yerr=yerr, fmt="o", ms=4, capsize=3, label=m)
        ax.set_xticks(np.arange(len(slaves)) + 0.4 - width / 2, slaves)
        if min(lows) > 0.0:
            ax.set_yscale("log")
        ax.set_ylabel(key.replace("_m", " (m)").replace("_", " "))
        ax.grid(alpha=0.3, axis="y", which="both")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Every method over the same {seeds} noise seeds: mean and its 95 % bootstrap interval")
    return _save(fig, path)


def write_figures(data: FigureData, out_dir: Path) -> dict[str, Path]:
    """Write Figs. 6–14 into ``out_dir``; return figure id → path."""
    fig6 = ("elite_angle_cost", "Fig. 6: cost of measured angle (elite mean)", "angle cost R¹")
    fig7 = ("elite_distance_cost", "Fig. 7: cost of relative distance (elite mean)", "distance cost R²")
    return {
        "fig06": _cost_curves(data, *fig6, out_dir / "fig06_angle_cost.png", log=False),
        "fig07": _cost_curves(data, *fig7, out_dir / "fig07_distance_cost.png", log=True),
        "fig08": fig_tracks_planned(data, out_dir / "fig08_trajectories.png"),
        "fig09": fig_ranges(data, out_dir / "fig09_distances.png"),
        "fig10": fig_angles(data, out_dir / "fig10_angles.png"),
        "fig11": fig_action_probabilities(data, out_dir / "fig11_action_probabilities.png"),
        "fig12": _tracks(data, "dr_m", "Fig. 12: dead-reckoned tracks of the slaves", out_dir / "fig12_dr_tracks.png"),
        "fig13": _tracks(
            data, "nav_m", "Fig. 13: cooperative navigation tracks of the slaves", out_dir / "fig13_cooperative_tracks.png"
        ),
        "fig14": fig_errors(data, out_dir / "fig14_errors.png"),
    }
