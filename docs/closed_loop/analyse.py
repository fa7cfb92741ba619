"""Tables and figures of the closed-loop study from the four ``cenav sweep`` outputs (docs/closed_loop.md).

Usage: python docs/closed_loop/analyse.py SWEEPS_DIR OUT_DIR
(SWEEPS_DIR holds current-open, current-closed, loss-open, loss-closed, each a ``cenav sweep --out``; the
open sweeps ran fim, ce and straight, the closed ones fim and ce, on the same seeds.)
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
COLUMNS = (  # (label, sweep, method)
    ("open fim", "open", "fim"),
    ("open ce", "open", "ce"),
    ("straight", "open", "straight"),
    ("closed fim", "closed", "fim"),
    ("closed ce", "closed", "ce"),
)
DIFFERENCES = (  # (label, minuend, subtrahend): paired, negative = the minuend is better
    ("closed fim − open fim", "closed fim", "open fim"),
    ("closed fim − open ce", "closed fim", "open ce"),
    ("closed fim − straight", "closed fim", "straight"),
    ("closed ce − open ce", "closed ce", "open ce"),
)


def _points(path: Path) -> list[dict]:
    return json.loads((path / "sweep.json").read_text())["points"]


def _per_seed(point: dict, method: str, slave: str) -> np.ndarray:
    return np.asarray(point["metrics"]["methods"][method]["per_seed"][slave]["avg_error_m"], dtype=float)


def _lost(point: dict, method: str) -> int:
    return int(point["metrics"]["methods"][method]["lost_tracks"])


def _ci(a: np.ndarray, b: np.ndarray) -> str:
    d, lo, hi = paired_difference_ci(a, b)
    return f"{d:+.2f} [{lo:+.2f}, {hi:+.2f}]"


def study(sweeps: Path, out: Path, which: str, xlabel: str) -> tuple[list[str], dict[str, list[float]]]:
    """One sweep pair (open and closed loop): a table of rows, a figure, and closed fim's means per slave."""
    points = {"open": _points(sweeps / f"{which}-open"), "closed": _points(sweeps / f"{which}-closed")}
    head = " | ".join(label for label, _, _ in COLUMNS)
    diffs = " | ".join(f"{label} (95 % CI)" for label, _, _ in DIFFERENCES)
    lines = [
        f"| {xlabel} | slave | {head} | {diffs} | lost tracks ({' / '.join(c[0] for c in COLUMNS)}) |",
        "| --- " * (3 + len(COLUMNS) + len(DIFFERENCES)) + "|",
    ]
    closed_fim: dict[str, list[float]] = {s: [] for s in SLAVES}
    fig, axes = plt.subplots(1, len(SLAVES), figsize=(13, 3.8), sharey=True)
    for s_i, slave in enumerate(SLAVES):
        series: dict[str, list[tuple[float, float, float]]] = {label: [] for label, _, _ in COLUMNS}
        xs = []
        for po, pc in zip(points["open"], points["closed"], strict=True):
            assert po["value"] == pc["value"]
            x = abs(float(po["value"]))
            xs.append(x)
            by = {"open": po, "closed": pc}
            runs = {label: _per_seed(by[sweep], method, slave) for label, sweep, method in COLUMNS}
            for label, v in runs.items():
                lo, hi = mean_ci(v)
                series[label].append((float(v.mean()), lo, hi))
            closed_fim[slave].append(float(runs["closed fim"].mean()))
            lost = " / ".join(str(_lost(by[sweep], method)) for _, sweep, method in COLUMNS)
            lines.append(
                f"| {x:g} | {slave} | "
                + " | ".join(f"{runs[label].mean():.2f}" for label, _, _ in COLUMNS)
                + " | "
                + " | ".join(_ci(runs[a], runs[b]) for _, a, b in DIFFERENCES)
                + (f" | {lost} |" if slave == SLAVES[0] else " | |")
            )
        ax = axes[s_i]
        for label, rows in series.items():
            if label == "straight":
                continue  # 15-25 m above the others: it would flatten them
            m = np.array(rows)
            ax.plot(xs, m[:, 0], marker="o", label=label)
            ax.fill_between(xs, m[:, 1], m[:, 2], alpha=0.15)
        ax.set_title(slave)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("average error, m (95 % CI)")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(out / f"{which}.png", dpi=110)
    return lines, closed_fim


def main() -> None:
    sweeps, out = Path(sys.argv[1]), Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    current, closed_fim = study(sweeps, out, "current", "current, m/s")
    ratios = ", ".join(f"{s} {max(v) / v[0]:.2f}×" for s, v in closed_fim.items())
    text = [
        "## current (westward), m/s",
        *current,
        "",
        f"closed fim, worst current / no current: {ratios}",
        "",
    ]
    loss, _ = study(sweeps, out, "loss", "report loss")
    text += ["## report loss probability (pings lossless), at 0.2 m/s", *loss]
    (out / "tables.md").write_text("\n".join(text) + "\n")
    print("\n".join(text))


if __name__ == "__main__":
    main()
