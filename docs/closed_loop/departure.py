"""How far the slaves' true tracks depart from their planned paths (docs/closed_loop.md).

Usage: python docs/closed_loop/departure.py SCENARIO.toml SEEDS
Prints, per current and method, the mean distance of the slaves' true node positions from their planned
track (the planned path sampled every second) and from the planned position at the same time.
"""

from __future__ import annotations

import sys

import numpy as np

from agents.models.paths import build_trajectory
from eval.methods import make_method
from eval.mission import run_inproc
from eval.scenario import load_scenario, with_override


def off_track_m(point: tuple[float, float], track_m: np.ndarray) -> float:
    """Distance from ``point`` to the polyline ``track_m``, metres."""
    a, b = track_m[:-1], track_m[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", np.asarray(point) - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return float(np.min(np.hypot(*(a + t[:, None] * ab - np.asarray(point)).T)))


def main() -> None:
    base, seeds = load_scenario(sys.argv[1]), int(sys.argv[2])
    duration_s = base.mission.steps * base.mission.dt
    tracks = {s.name: build_trajectory(s, duration_s) for s in base.slaves}
    print(
        "| current, m/s | method | off the planned track, m | from the planned position, m | avg error, m |"
    )
    print("| --- | --- | --- | --- | --- |")
    for current in (0.0, -0.2, -0.5):
        for label, method, state_from in (
            ("open fim", "fim", "planned"),
            ("closed fim", "fim", "reports"),
            ("straight", "straight", "planned"),
        ):
            sc = with_override(
                with_override(base, "environment.current.east_mps", current), "planner.state_from", state_from
            )
            off, lag, err = [], [], []
            for seed in range(seeds):
                result = run_inproc(sc, make_method(method, sc), seed)
                for r in result.records:
                    if r.agent in tracks and r.cycle > 0:
                        tr = tracks[r.agent]
                        off.append(off_track_m(r.true_m, tr.positions_m))
                        lag.append(float(np.hypot(*(np.array(r.true_m) - tr.position_at(r.time_s)))))
                        err.append(float(np.hypot(r.true_m[0] - r.nav_m[0], r.true_m[1] - r.nav_m[1])))
            print(
                f"| {abs(current):g} | {label} | {np.mean(off):.1f} | {np.mean(lag):.1f} | {np.mean(err):.1f} |"
            )


if __name__ == "__main__":
    main()
