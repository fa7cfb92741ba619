"""Tables and figures of the closed-loop study from the four ``cenav sweep`` outputs (docs/closed_loop.md).

Usage: python docs/closed_loop/analyse.py SWEEPS_DIR OUT_DIR
(SWEEPS_DIR holds current-open, current-closed, loss-open, loss-closed, each a ``cenav sweep --out``.)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from eval.stats import mean_ci, paired_difference_ci

SLAVES = ("slave1", "slave2", "slave3")


def _points(path: Path) -> list[dict]:
    return json.loads((path / "sweep.json").read_text())["points"]


def _per_seed(point: dict, method: str, slave: str) -> np.ndarray:
    return np.asarray(point["metrics"]["methods"][method]["per_seed"][slave]["avg_error_m"], dtype=float)


def _lost(point: dict, method: str) -> int:
    return int(point["metrics"]["methods"][method]["lost_tracks"])


def study(sweeps: Path, out: Path, which: str, xlabel: str, scale: float) -> list[str]:
    """One sweep pair (open and closed loop): a table of rows and a figure."""
    opened, closed = _points(sweeps / f"{which}-open"), _points(sweeps / f"{which}-closed")
    lines = [
        f"| {xlabel} | slave | open fim | straight | closed fim | closed − open fim (95 % CI) | "
        "closed − straight (95 % CI) | lost tracks open fim / straight / closed |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    fig, axes = plt.subplots(1, len(SLAVES), figsize=(12, 3.6), sharey=True)
    for s_i, slave in enumerate(SLAVES):
        series: dict[str, list[tuple[float, float, float]]] = {
            "open fim": [],
            "straight": [],
            "closed fim": [],
        }
        xs = []
        for po, pc in zip(opened, closed, strict=True):
            assert po["value"] == pc["value"]
            x = abs(float(po["value"])) * scale
            xs.append(x)
            o, st, c = (
                _per_seed(po, "fim", slave),
                _per_seed(po, "straight", slave),
                _per_seed(pc, "fim", slave),
            )
            for name, v in (("open fim", o), ("straight", st), ("closed fim", c)):
                lo, hi = mean_ci(v)
                series[name].append((float(v.mean()), lo, hi))
            d_o, lo_o, hi_o = paired_difference_ci(c, o)
            d_s, lo_s, hi_s = paired_difference_ci(c, st)
            lines.append(
                f"| {x:g} | {slave} | {o.mean():.1f} | {st.mean():.1f} | {c.mean():.1f} | "
                f"{d_o:+.1f} [{lo_o:+.1f}, {hi_o:+.1f}] | {d_s:+.1f} [{lo_s:+.1f}, {hi_s:+.1f}] | "
                + (
                    f"{_lost(po, 'fim')} / {_lost(po, 'straight')} / {_lost(pc, 'fim')} |"
                    if slave == SLAVES[0]
                    else "|"
                )
            )
        ax = axes[s_i]
        for name, rows in series.items():
            m = np.array(rows)
            ax.plot(xs, m[:, 0], marker="o", label=name)
            ax.fill_between(xs, m[:, 1], m[:, 2], alpha=0.2)
        ax.set_title(slave)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("average error, m (95 % CI)")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(out / f"{which}.png", dpi=110)
    return lines


def main() -> None:
    sweeps, out = Path(sys.argv[1]), Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    text = ["## current (westward), m/s", *study(sweeps, out, "current", "current, m/s", 1.0), ""]
    text += ["## loss probability (every packet)", *study(sweeps, out, "loss", "loss probability", 1.0)]
    (out / "tables.md").write_text("\n".join(text) + "\n")
    print("\n".join(text))


if __name__ == "__main__":
    main()
