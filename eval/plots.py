"""Trajectory figure of one mission (matplotlib, Agg backend, PNG), with a depth-versus-time panel where
the vehicles' depths differ, and the 2σ covariance ellipses the track figures draw on a slave's estimate."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from channel.messages import NodeRecord
from common.atomic import atomic_write_with
from eval.metrics import by_agent
from eval.ocean_plots import draw_depths, track_axes
from eval.ocean_summary import DepthSeries

ELLIPSE_SIGMA = 2.0
"""The ellipses are the 2σ contours of the slave filter's position covariance (about 86 % of the mass of a
2-D Gaussian)."""
ELLIPSES_PER_TRACK = 10
"""About this many ellipses along each track (one every N / 10 nodes)."""


def covariance_ellipse_m(
    centre_m: Sequence[float], covariance_m2: np.ndarray, sigma: float = ELLIPSE_SIGMA, points: int = 64
) -> np.ndarray:
    """The ``sigma`` contour {x : (x − c)ᵀ P⁻¹ (x − c) = σ²} of a 2×2 covariance P, shape (points, 2), metres
    (``None``-free: a covariance that is not positive semi-definite is clipped to its non-negative part)."""
    values, vectors = np.linalg.eigh(0.5 * (covariance_m2 + covariance_m2.T))
    radii = sigma * np.sqrt(np.clip(values, 0.0, None))
    angle = np.linspace(0.0, 2.0 * np.pi, points)
    circle = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return np.asarray(centre_m, dtype=float) + (circle * radii) @ vectors.T


def draw_ellipses(ax: plt.Axes, rows: Sequence[NodeRecord], color: Any, every: int | None = None) -> int:
    """Draw the 2σ ellipse of the estimate (``nav_m``, ``covariance_m2``) every ``every`` nodes (default:
    ``ELLIPSES_PER_TRACK`` along the track); rows without a covariance are skipped.  Returns how many."""
    scored = [r for r in rows if r.cycle > 0 and any(r.covariance_m2)]
    step = every or max(1, len(scored) // ELLIPSES_PER_TRACK)
    drawn = 0
    for r in scored[step - 1 :: step]:
        outline = covariance_ellipse_m(r.nav_m, np.reshape(np.asarray(r.covariance_m2, dtype=float), (2, 2)))
        ax.plot(outline[:, 0], outline[:, 1], "-", color=color, lw=0.7, alpha=0.6)
        drawn += 1
    return drawn


def plot_trajectories(
    records: Iterable[NodeRecord],
    masters: Sequence[str],
    slaves: Sequence[str],
    title: str,
    path: Path,
    depths: DepthSeries | None = None,
) -> None:
    """True, dead-reckoned and estimated tracks of every slave (with 2σ covariance ellipses of the
    estimate every few nodes), and the masters' tracks, to ``path``; where ``depths`` differ, a
    depth-versus-time panel under the plan view."""
    groups = by_agent(records)
    fig, ax, depth_ax = track_axes(depths, (8, 7), dpi=110)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, name in enumerate(slaves):
        rows = groups.get(name, [])
        if not rows:
            continue
        c = colors[i % len(colors)]
        true, dr, nav = (np.array([getattr(r, f) for r in rows]) for f in ("true_m", "dr_m", "nav_m"))
        ax.plot(true[:, 0], true[:, 1], "-", color=c, lw=2, label=f"{name} true")
        ax.plot(dr[:, 0], dr[:, 1], ":", color=c, lw=1.2, label=f"{name} DR")
        ax.plot(nav[:, 0], nav[:, 1], "--", color=c, lw=1.2, label=f"{name} estimate")
        draw_ellipses(ax, rows, c)
    for name in masters:
        rows = groups.get(name, [])
        if rows:
            true = np.array([r.true_m for r in rows])
            ax.plot(true[:, 0], true[:, 1], "-", color="black", lw=1.5, alpha=0.7)
            ax.plot(*true[0], "k^")
            ax.annotate(name, true[-1], fontsize=8)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(f"{title}\nellipses: 2σ of the slave filter's covariance, every few nodes", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="best")
    if depth_ax is not None and depths is not None:
        draw_depths(depth_ax, depths, [colors[i % len(colors)] for i in range(len(slaves))])
    fig.tight_layout()
    atomic_write_with(path, fig.savefig)
    plt.close(fig)
