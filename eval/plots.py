"""Trajectory figure of one mission (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from channel.common.atomic import atomic_write_with
from channel.common.messages import NodeRecord
from eval.metrics import by_agent


def plot_trajectories(
    records: Iterable[NodeRecord], masters: Sequence[str], slaves: Sequence[str], title: str, path: Path
) -> None:
    """True, dead-reckoned and estimated tracks of every slave, and the masters' tracks, to ``path``."""
    groups = by_agent(records)
    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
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
    for name in masters:
        rows = groups.get(name, [])
        if rows:
            true = np.array([r.true_m for r in rows])
            ax.plot(true[:, 0], true[:, 1], "-", color="black", lw=1.5, alpha=0.7)
            ax.plot(*true[0], "k^")
            ax.annotate(name, true[-1], fontsize=8)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="best")
    fig.tight_layout()
    atomic_write_with(path, fig.savefig)
    plt.close(fig)
