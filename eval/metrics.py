"""Per-run error metrics, the bound beside them, and Monte Carlo aggregation.

Errors are Euclidean position errors at nodes 1..N.  A track is *lost* when the run's average error
exceeds ``LOST_TRACK_FACTOR`` times its average bound.  ``rejected_ranges`` is the number of ranges the
slave's innovation gate rejected over the run (its last record's count; 0 without a gate).
"""

from __future__ import annotations

import hashlib
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from channel.common.memo import BoundedMemo
from channel.common.messages import NodeRecord
from eval.bound import pcrlb_position_std_m
from eval.scenario import Scenario

LOST_TRACK_FACTOR = 3.0
RUN_KEYS = (
    "avg_error_m", "max_error_m", "rms_error_m", "pcrlb_m", "dr_avg_error_m", "dr_max_error_m", "rejected_ranges",
)  # fmt: skip


def by_agent(records: Iterable[NodeRecord]) -> dict[str, list[NodeRecord]]:
    """Records grouped by agent, each sorted by cycle."""
    out: dict[str, list[NodeRecord]] = defaultdict(list)
    for r in records:
        out[r.agent].append(r)
    return {k: sorted(v, key=lambda r: r.cycle) for k, v in out.items()}


def position_errors_m(rows: Sequence[NodeRecord], field: str = "nav_m") -> np.ndarray:
    """‖estimate − truth‖ at nodes 1..N of one agent's rows, metres."""
    est = np.array([getattr(r, field) for r in rows if r.cycle > 0], dtype=float)
    true = np.array([r.true_m for r in rows if r.cycle > 0], dtype=float)
    return np.hypot(*(est - true).T) if len(est) else np.zeros(0)


def error_summary_m(errors_m: np.ndarray) -> dict[str, float]:
    """Average, maximum and RMS of an error series, metres."""
    if errors_m.size == 0:
        return {"avg_error_m": float("nan"), "max_error_m": float("nan"), "rms_error_m": float("nan")}
    return {
        "avg_error_m": float(np.mean(errors_m)),
        "max_error_m": float(np.max(errors_m)),
        "rms_error_m": float(np.sqrt(np.mean(errors_m**2))),
    }


def slave_bound_m(
    rows: Sequence[NodeRecord],
    masters: Mapping[str, Sequence[NodeRecord]],
    scenario: Scenario,
    uses_ranges: bool = True,
) -> float:
    """sqrt(mean_k trace J_k⁻¹) over nodes 1..N for one slave, metres (comparable to the RMS error).

    The ranges in the bound are those the slave received (``ranges_from``); none when the estimator
    does not use ranges (dead reckoning), so each method is compared with its own bound.
    """
    true = np.array([r.true_m for r in rows], dtype=float)
    master_at = {name: {r.cycle: np.asarray(r.true_m) for r in recs} for name, recs in masters.items()}
    beacons = [
        [master_at[m][r.cycle] for m in r.ranges_from if uses_ranges and r.cycle in master_at.get(m, {})]
        for r in rows[1:]
    ]
    n = scenario.noise
    params = (scenario.filter.initial_std_m, n.slave_distance_std_m, n.slave_heading_std_rad, n.range_std_m)
    key = _bound_key(true, beacons, params)
    bound = _BOUNDS.get(key)
    if bound is None:
        std = pcrlb_position_std_m(
            true,
            beacons,
            initial_std_m=params[0],
            distance_std_m=params[1],
            heading_std_rad=params[2],
            range_std_m=params[3],
        )
        bound = float(np.sqrt(np.mean(std**2))) if std.size else float("nan")
        _BOUNDS.put(key, bound)
    return bound


_BOUNDS: BoundedMemo[bytes, float] = BoundedMemo(256)
"""Bounds already computed in this process, by the digest of their inputs: a deterministic plan repeats
the same trajectories and ranges on every seed, and the bound depends on nothing else."""


def _bound_key(true_m: np.ndarray, beacons: Sequence[Sequence[np.ndarray]], params: tuple[float, ...]) -> bytes:
    """A digest of everything the bound reads: the true track, the beacons of each node and the noise."""
    h = hashlib.blake2b(true_m.tobytes(), digest_size=20)
    h.update(np.asarray(params, dtype=float).tobytes())
    for node in beacons:
        h.update(len(node).to_bytes(2, "little"))
        for b in node:
            h.update(np.asarray(b, dtype=float).tobytes())
    return h.digest()


def run_metrics(
    records: Iterable[NodeRecord], scenario: Scenario, uses_ranges: bool = True
) -> dict[str, dict[str, float]]:
    """Per-slave metrics of one run: errors, DR errors, the bound (no ranges unless ``uses_ranges``) and
    the ranges the gate rejected."""
    groups = by_agent(records)
    masters = {m.name: groups.get(m.name, []) for m in scenario.masters}
    out: dict[str, dict[str, float]] = {}
    for slave in scenario.slaves:
        rows = groups.get(slave.name, [])
        summary = error_summary_m(position_errors_m(rows))
        dr = error_summary_m(position_errors_m(rows, "dr_m"))
        summary["dr_avg_error_m"], summary["dr_max_error_m"] = dr["avg_error_m"], dr["max_error_m"]
        summary["pcrlb_m"] = (
            slave_bound_m(rows, masters, scenario, uses_ranges) if len(rows) > 1 else float("nan")
        )
        summary["rejected_ranges"] = float(rows[-1].rejected_ranges) if rows else 0.0
        out[slave.name] = summary
    return out


def is_lost(run: Mapping[str, float]) -> bool:
    """Whether a run lost its track (average error above ``LOST_TRACK_FACTOR`` × its bound)."""
    return bool(run["avg_error_m"] > LOST_TRACK_FACTOR * run["pcrlb_m"])


def aggregate(per_seed: Sequence[Mapping[str, Mapping[str, float]]]) -> dict[str, dict[str, Any]]:
    """Mean, standard deviation and 5–95 % range over seeds of per-slave run metrics, plus lost tracks."""
    slaves: dict[str, dict[str, Any]] = {}
    for slave in per_seed[0] if per_seed else []:
        runs = [run[slave] for run in per_seed]
        entry: dict[str, Any] = {}
        for key in RUN_KEYS:
            values = np.array([r[key] for r in runs], dtype=float)
            entry[key] = float(np.mean(values))
            entry[f"{key}_std"] = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
            entry[f"{key}_p05"], entry[f"{key}_p95"] = (float(v) for v in np.percentile(values, [5, 95]))
        entry["lost_tracks"] = int(sum(is_lost(r) for r in runs))
        entry["runs"] = len(runs)
        slaves[slave] = entry
    return slaves
