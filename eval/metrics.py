"""Per-run error metrics, the bounds beside them, filter consistency, track loss and Monte Carlo aggregation.

Errors are Euclidean position errors e_k at nodes 1..N.  Per run and slave (``run_metrics``): the run's
average, maximum and RMS error, the bound of its own trajectories, dead reckoning's errors, the ranges the
gate rejected, the NEES ε_k = e_kᵀ P_k⁻¹ e_k of the slave's own covariance P_k (its mean over the run and over
the last third), ``lost`` and the per-node error curve.  Over the seeds (``aggregate``): the ensemble RMSE
``rmse_m`` = √(mean over seeds and nodes of e²) — the quantity the posterior Cramér–Rao bound bounds —
its per-node curve, ``rmse_over_bound``, the mean of every run statistic under an explicit name
(``run_rms_mean_m`` is the mean over seeds of each run's RMS), and the average NEES with its two-sided χ²
interval and a ``consistent`` verdict.  ``docs/metrics.md`` states every definition.
"""

from __future__ import annotations

import hashlib
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from agents.estimation.information import outlier_information_factor
from agents.models.depth import DepthTrack, depth_track
from agents.models.odometry import OdometryModel
from channel.acoustic.link_noise import LinkBudget, drawn_budget, range_std_m
from channel.messages import DeliveryLogEntry, NodeRecord
from common.memo import BoundedMemo
from eval.bound import DeliveredRange, channel_pcrlb_position_std_m, pcrlb_position_std_m
from eval.scenario import Scenario

RUN_KEYS = (
    "avg_error_m", "max_error_m", "rms_error_m", "pcrlb_m", "dr_avg_error_m", "dr_max_error_m", "rejected_ranges",
    "channel_pcrlb_m", "nees", "nees_tail", "tail_avg_error_m",
)  # fmt: skip
"""Per-run statistics, each summarised over the seeds with its mean, spread and interval."""
RUN_COUNTS = ("nees_nodes", "tail_nodes", "lost")
"""Per-run counts: the nodes behind ``nees`` and ``nees_tail``, and whether the track was lost (0 or 1)."""
RUN_FIELDS = RUN_KEYS + RUN_COUNTS
"""Every scalar of one run's slave metrics."""
CURVE_KEY = "error_curve_m"
"""The per-node error e_1..e_N of one run (a list, not summarised: ``aggregate`` builds the ensemble curve)."""
STATE_DIM = 2
"""Dimension of the estimated state (a horizontal position): E[ε] = 2 for a consistent filter."""
NEES_CONFIDENCE = 0.95
"""Level of the two-sided χ² interval of the average NEES."""
LOST_NEES_QUANTILE = 0.999
"""The χ² quantile the last third's average NEES must exceed for a track to be lost."""
TAIL_SHARE = 1.0 / 3.0
"""The share of the mission, at its end, over which track loss is judged."""
EXPLICIT_RUN_MEANS = {
    "run_avg_mean_m": "avg_error_m",
    "run_max_mean_m": "max_error_m",
    "run_rms_mean_m": "rms_error_m",
}
"""Explicit names of the means over seeds of per-run statistics (the same values as the keys they name)."""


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
    used = [[m for m in r.ranges_from if uses_ranges and r.cycle in master_at.get(m, {})] for r in rows[1:]]
    beacons = [[master_at[m][r.cycle] for m in node] for r, node in zip(rows[1:], used, strict=True)]
    depths = _depth_offsets_m(rows[0].agent, [r.time_s for r in rows[1:]], used, scenario)
    n = scenario.noise
    params = (scenario.filter.initial_std_m, n.slave_distance_std_m, n.slave_heading_std_rad, n.range_std_m)
    key = _bound_key(true, beacons, params, depths)
    bound = _BOUNDS.get(key)
    if bound is None:
        std = pcrlb_position_std_m(
            true,
            beacons,
            initial_std_m=params[0],
            distance_std_m=params[1],
            heading_std_rad=params[2],
            range_std_m=params[3],
            depth_offsets_m=depths,
        )
        bound = float(np.sqrt(np.mean(std**2))) if std.size else float("nan")
        _BOUNDS.put(key, bound)
    return bound


_BOUNDS: BoundedMemo[bytes, float] = BoundedMemo(256, "bounds")
"""Bounds already computed in this process, by the digest of their inputs: a deterministic plan repeats
the same trajectories and ranges on every seed, and the bound depends on nothing else."""


def _bound_key(
    true_m: np.ndarray,
    beacons: Sequence[Sequence[np.ndarray]],
    params: tuple[float, ...],
    depth_offsets_m: Sequence[Sequence[float]] | None = None,
) -> bytes:
    """A digest of everything the bound reads: the true track, the beacons of each node, the noise and the
    depth offsets of a 3-D mission."""
    h = hashlib.blake2b(true_m.tobytes(), digest_size=20)
    h.update(np.asarray(params, dtype=float).tobytes())
    for node in beacons:
        h.update(len(node).to_bytes(2, "little"))
        for b in node:
            h.update(np.asarray(b, dtype=float).tobytes())
    if depth_offsets_m is not None:
        h.update(b"depth")
        for node_dz in depth_offsets_m:
            h.update(np.asarray(node_dz, dtype=float).tobytes())
    return h.digest()


def _depth_track(name: str, scenario: Scenario) -> DepthTrack | None:
    """The slave ``name``'s depth over time, or ``None`` for a master or an unknown name."""
    for s in scenario.slaves:
        if s.name == name:
            return depth_track(s.depth_m, s.depth_profile)
    return None


def _depth_offsets_m(
    slave: str, times_s: Sequence[float], masters_used: Sequence[Sequence[str]], scenario: Scenario
) -> list[list[float]] | None:
    """For each node, the slave's depth minus each master's whose range it used (``None`` in a flat world:
    the bound is then exactly the 2-D one)."""
    track = _depth_track(slave, scenario)
    master_depth = {m.name: m.depth_m for m in scenario.masters}
    if track is None or (track.at_surface and all(d == 0.0 for d in master_depth.values())):
        return None
    return [
        [track.at_m(t) - master_depth[m] for m in node] for t, node in zip(times_s, masters_used, strict=True)
    ]


def range_information_factor(scenario: Scenario) -> float:
    """The information reduction factor of the scenario's range likelihood (1 without outliers)."""
    n = scenario.noise
    o = n.range_outliers
    return outlier_information_factor(n.range_std_m, o.probability, o.excess_min_m, o.excess_max_m)


def _track_at(rows: Sequence[NodeRecord]) -> tuple[np.ndarray, np.ndarray]:
    """(node times, true positions) of one agent's rows."""
    return np.array([r.time_s for r in rows], dtype=float), np.array([r.true_m for r in rows], dtype=float)


def delivered_ranges(
    slave: str,
    rows: Sequence[NodeRecord],
    masters: Mapping[str, Sequence[NodeRecord]],
    deliveries: Iterable[DeliveryLogEntry],
    scenario: Scenario,
) -> list[DeliveredRange]:
    """The masters' pings the channel delivered to ``slave``, timed as the slave's filter times them.

    Delay-aware: measured when the sound reached the slave (transmit time + time of flight, the flight
    solved on the true tracks; never after the hand-over); naive: at the hand-over.  Each range's own
    variance (``range_variance_m2``) where the link budget or its master's navigation error sets it.
    """
    times, track = _track_at(rows)
    tracks = {name: _track_at(recs) for name, recs in masters.items() if recs}
    c = scenario.channel.sound_speed_mps
    depth = _depth_track(slave, scenario)
    master_depth = {m.name: m.depth_m for m in scenario.masters}
    budget = link_budget(scenario)
    errors = {name: master_error_m2(name, recs, scenario) for name, recs in masters.items() if recs}
    out = []
    for d in deliveries:
        if d.receiver != slave or d.outcome != "delivered" or d.sender not in tracks:
            continue
        mt, mx = tracks[d.sender]
        master = (
            float(np.interp(d.transmit_time_s, mt, mx[:, 0])),
            float(np.interp(d.transmit_time_s, mt, mx[:, 1])),
        )
        arrive = d.transmit_time_s
        dz = 0.0
        for _ in range(2):  # the flight to where the slave is when the sound reaches it (the slant path)
            at = (np.interp(arrive, times, track[:, 0]), np.interp(arrive, times, track[:, 1]))
            dz = 0.0 if depth is None else depth.at_m(arrive) - master_depth.get(d.sender, 0.0)
            flight_m = (
                math.hypot(at[0] - master[0], at[1] - master[1], dz)
                if dz
                else math.hypot(at[0] - master[0], at[1] - master[1])
            )
            arrive = d.transmit_time_s + flight_m / c
        measured = min(arrive, d.arrival_time_s) if scenario.filter.delay_aware else d.arrival_time_s
        if depth is not None:
            dz = depth.at_m(measured) - master_depth.get(d.sender, 0.0)
        offset = (float(at[0]) - master[0], float(at[1]) - master[1])
        var_m2 = range_variance_m2(budget, errors[d.sender], d.cycle, offset, dz, scenario.noise.range_std_m)
        out.append(DeliveredRange(measured, d.arrival_time_s, master, dz, var_m2))
    return out


def link_budget(scenario: Scenario) -> LinkBudget | None:
    """The channel's link budget where it sets each range's noise (``channel.range_noise.kind = "snr"`` on
    the acoustic channel), else ``None``."""
    return drawn_budget(scenario.channel)


def master_error_m2(name: str, rows: Sequence[NodeRecord], scenario: Scenario) -> np.ndarray | None:
    """The covariance of master ``name``'s broadcast position at each node 0..N, shape (N+1, 2, 2), m²:
    σ_gps²·I for a master at the surface with GPS, Σ Q_k along its true chords for a dead-reckoning one;
    ``None`` for a master that broadcasts the truth."""
    n = scenario.noise
    depth_m = next((m.depth_m for m in scenario.masters if m.name == name), 0.0)
    gps_std_m = n.gps_std_m(depth_m)
    if gps_std_m > 0.0:
        return np.broadcast_to(np.eye(2) * gps_std_m**2, (len(rows), 2, 2))
    if not n.masters_dead_reckon or (n.master_distance_std_m == 0.0 and n.master_heading_std_rad == 0.0):
        return None
    odometry = OdometryModel(n.master_distance_std_m, n.master_heading_std_rad)
    chords = np.diff(np.array([r.true_m for r in rows], dtype=float), axis=0)
    steps = [odometry.chord_covariance_m2(chord) for chord in chords]
    return np.concatenate([np.zeros((1, 2, 2)), np.cumsum(np.array(steps).reshape(-1, 2, 2), axis=0)])


def range_variance_m2(
    budget: LinkBudget | None,
    master_error_m2: np.ndarray | None,
    cycle: int,
    offset_m: tuple[float, float],
    depth_offset_m: float,
    fixed_std_m: float,
) -> float:
    """The variance of one delivered range for the bound, m²: σ_r² of the link budget over the slant path
    (else ``fixed_std_m``²) plus the master's covariance at the ping's node along the line of sight,
    d_hᵀ P d_h / r² (d_h the horizontal offset from the master to the slave, r the slant range); NaN where
    neither applies (the bound's own fixed σ, the same bits as before)."""
    if budget is None and master_error_m2 is None:
        return math.nan
    slant2 = offset_m[0] ** 2 + offset_m[1] ** 2 + depth_offset_m**2
    var_m2 = fixed_std_m**2 if budget is None else range_std_m(budget, math.sqrt(slant2)) ** 2
    if master_error_m2 is not None and slant2 > 0.0:
        p = master_error_m2[min(cycle, len(master_error_m2) - 1)]
        dx, dy = offset_m
        var_m2 += float(p[0, 0] * dx * dx + 2.0 * p[0, 1] * dx * dy + p[1, 1] * dy * dy) / slant2
    return var_m2


def slave_channel_bound_m(
    rows: Sequence[NodeRecord],
    masters: Mapping[str, Sequence[NodeRecord]],
    deliveries: Sequence[DeliveryLogEntry] | None,
    scenario: Scenario,
    uses_ranges: bool = True,
) -> float:
    """sqrt(mean_j trace J_j⁻¹) of the channel-aware bound for one slave, metres (NaN without a delivery
    log; the odometry-only bound when the method uses no ranges)."""
    if deliveries is None or len(rows) < 2:
        return math.nan
    ranges = delivered_ranges(rows[0].agent, rows, masters, deliveries, scenario) if uses_ranges else []
    n, f = scenario.noise, scenario.filter
    std = channel_pcrlb_position_std_m(
        np.array([r.true_m for r in rows], dtype=float),
        scenario.mission.dt,
        ranges,
        initial_std_m=f.initial_std_m,
        distance_std_m=n.slave_distance_std_m,
        heading_std_rad=n.slave_heading_std_rad,
        range_std_m=n.range_std_m,
        information_factor=range_information_factor(scenario),
        max_lag_cycles=f.max_lag_cycles if f.delay_aware and scenario.channel.kind != "ideal" else None,
    )
    return float(np.sqrt(np.mean(std**2)))


def nees_per_node(rows: Sequence[NodeRecord]) -> np.ndarray:
    """ε_k = e_kᵀ P_k⁻¹ e_k at nodes 1..N of one slave's rows (NaN where P_k is not positive definite)."""
    scored = [r for r in rows if r.cycle > 0]
    if not scored:
        return np.zeros(0)
    e = np.array([r.nav_m for r in scored], dtype=float) - np.array([r.true_m for r in scored], dtype=float)
    p = np.array([r.covariance_m2 for r in scored], dtype=float)
    a, b, c = p[:, 0], 0.5 * (p[:, 1] + p[:, 2]), p[:, 3]
    det = a * c - b * b
    quad = c * e[:, 0] ** 2 - 2.0 * b * e[:, 0] * e[:, 1] + a * e[:, 1] ** 2
    ok = (a > 0.0) & (det > 0.0)
    return np.divide(quad, det, out=np.full(len(scored), np.nan), where=ok)


def tail_start(nodes: int) -> int:
    """Index of the first node of the last third of ``nodes`` scored nodes (at least one node)."""
    return min(nodes - 1, math.floor(nodes * (1.0 - TAIL_SHARE))) if nodes else 0


def lost_nees_threshold(nodes: int) -> float:
    """The ``LOST_NEES_QUANTILE`` quantile of the average of ``nodes`` NEES values, χ²(2n) / n."""
    from scipy.stats import chi2

    return float(chi2.ppf(LOST_NEES_QUANTILE, STATE_DIM * nodes) / nodes) if nodes else math.inf


def track_lost(run: Mapping[str, float], uses_ranges: bool, lost_floor_m: float) -> bool:
    """Whether one run of a slave lost its track; no method's own bound enters the rule.

    A method without ranges (dead reckoning) has no track to lose.  Otherwise the track is lost when the
    run's average error exceeds dead reckoning's on the same run, or when the average NEES over the last
    third of the mission exceeds the χ² ``LOST_NEES_QUANTILE`` quantile (the filter's covariance no longer
    explains its error) while the average error over that third is above ``lost_floor_m``.
    """
    if not uses_ranges:
        return False
    if run["avg_error_m"] > run["dr_avg_error_m"]:
        return True
    tail = int(run["tail_nodes"])
    return bool(run["nees_tail"] > lost_nees_threshold(tail) and run["tail_avg_error_m"] > lost_floor_m)


def _nees_stats(rows: Sequence[NodeRecord]) -> dict[str, float]:
    """The run's mean NEES over its nodes and over the last third, with their node counts."""
    nees = nees_per_node(rows)
    tail = nees[tail_start(len(nees)) :]
    finite, tail_finite = nees[np.isfinite(nees)], tail[np.isfinite(tail)]
    return {
        "nees": float(np.mean(finite)) if finite.size else math.nan,
        "nees_tail": float(np.mean(tail_finite)) if tail_finite.size else math.nan,
        "nees_nodes": float(finite.size),
        "tail_nodes": float(tail_finite.size),
    }


def run_metrics(
    records: Iterable[NodeRecord],
    scenario: Scenario,
    uses_ranges: bool = True,
    deliveries: Sequence[DeliveryLogEntry] | None = None,
) -> dict[str, dict[str, Any]]:
    """Per-slave metrics of one run: errors, DR errors, both bounds (no ranges unless ``uses_ranges``;
    the channel-aware one from ``deliveries``, NaN without them), the ranges the gate rejected, the NEES,
    ``lost`` (``track_lost``) and the per-node error curve."""
    groups = by_agent(records)
    masters = {m.name: groups.get(m.name, []) for m in scenario.masters}
    out: dict[str, dict[str, Any]] = {}
    for slave in scenario.slaves:
        rows = groups.get(slave.name, [])
        errors = position_errors_m(rows)
        summary: dict[str, Any] = error_summary_m(errors)
        dr = error_summary_m(position_errors_m(rows, "dr_m"))
        summary["dr_avg_error_m"], summary["dr_max_error_m"] = dr["avg_error_m"], dr["max_error_m"]
        summary["pcrlb_m"] = (
            slave_bound_m(rows, masters, scenario, uses_ranges) if len(rows) > 1 else float("nan")
        )
        summary["channel_pcrlb_m"] = slave_channel_bound_m(rows, masters, deliveries, scenario, uses_ranges)
        summary["rejected_ranges"] = float(rows[-1].rejected_ranges) if rows else 0.0
        summary.update(_nees_stats(rows))
        tail = errors[tail_start(len(errors)) :]
        summary["tail_avg_error_m"] = float(np.mean(tail)) if tail.size else math.nan
        summary["lost"] = float(track_lost(summary, uses_ranges, scenario.metrics.lost_floor_m))
        summary[CURVE_KEY] = errors.tolist()
        out[slave.name] = summary
    return out


def is_lost(run: Mapping[str, Any]) -> bool:
    """Whether a run lost its track (its ``lost`` flag, set by ``track_lost``)."""
    return bool(run["lost"])


def lost_slaves(slaves: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The slaves of one run's metrics whose track was lost, in order."""
    return [name for name, run in slaves.items() if is_lost(run)]


def ensemble_rmse_m(mse_m2: Sequence[float] | np.ndarray) -> float:
    """√(mean over runs of each run's mean squared error): the ensemble RMSE over seeds and nodes, metres
    (every run of a scenario scores the same nodes)."""
    x = np.asarray(mse_m2, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x))) if x.size else math.nan


def ensemble_curve_m(curves: Sequence[Sequence[float]]) -> list[float]:
    """√(mean over runs of e_k²) at every node k the runs share (the shortest run's nodes), metres."""
    if not curves:
        return []
    nodes = min(len(c) for c in curves)
    e = np.array([list(c)[:nodes] for c in curves], dtype=float)
    return np.sqrt(np.mean(e**2, axis=0)).tolist() if nodes else []


def nees_interval(nodes: int, confidence: float = NEES_CONFIDENCE) -> tuple[float, float]:
    """The two-sided interval of the average of ``nodes`` NEES values of a consistent filter: T·ε̄ ~ χ²(2T)."""
    from scipy.stats import chi2

    if nodes <= 0:
        return (math.nan, math.nan)
    tail = 0.5 * (1.0 - confidence)
    dof = STATE_DIM * nodes
    return (float(chi2.ppf(tail, dof) / nodes), float(chi2.ppf(1.0 - tail, dof) / nodes))


def _ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b > 0.0 else math.nan


def ensemble_metrics(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One slave's ensemble figures over its runs: RMSE and its curve, the bound on it, average NEES.

    ``pcrlb_rmse_m`` = √(mean over seeds of ``pcrlb_m``²) = √(mean over seeds and nodes of trace J⁻¹), the
    bound on ``rmse_m``; ``channel_pcrlb_rmse_m`` the same of the channel-aware bound.  ``nees_mean`` is the NEES averaged over every run and node (weighted by nodes),
    ``nees_interval`` its two-sided χ² interval and ``consistent`` whether it lies inside (``None`` without
    a covariance).
    """
    rmse = ensemble_rmse_m([r["rms_error_m"] ** 2 for r in runs])
    bound = ensemble_rmse_m([r["pcrlb_m"] ** 2 for r in runs])
    channel = ensemble_rmse_m([r["channel_pcrlb_m"] ** 2 for r in runs])
    nodes = np.array([r["nees_nodes"] for r in runs], dtype=float)
    nees = np.array([r["nees"] for r in runs], dtype=float)
    ok = np.isfinite(nees) & (nodes > 0)
    total = int(nodes[ok].sum())
    mean = float(np.sum(nees[ok] * nodes[ok]) / total) if total else math.nan
    low, high = nees_interval(total)
    out: dict[str, Any] = {
        "rmse_m": rmse,
        "pcrlb_rmse_m": bound,
        "rmse_over_bound": _ratio(rmse, bound),
        "channel_pcrlb_rmse_m": channel,
        "rmse_over_channel_bound": _ratio(rmse, channel),
        "nees_mean": mean,
        "nees_interval": [low, high],
        "consistent": bool(low <= mean <= high) if total else None,
    }
    if all(CURVE_KEY in r for r in runs):
        out["rmse_curve_m"] = ensemble_curve_m([r[CURVE_KEY] for r in runs])
    return out


def aggregate(per_seed: Sequence[Mapping[str, Mapping[str, Any]]]) -> dict[str, dict[str, Any]]:
    """Per slave over seeds: mean, standard deviation and 5–95 % range of every run statistic, their
    explicitly named means (``EXPLICIT_RUN_MEANS``), the ensemble figures (``ensemble_metrics``) and the
    lost tracks."""
    slaves: dict[str, dict[str, Any]] = {}
    for slave in per_seed[0] if per_seed else []:
        runs = [run[slave] for run in per_seed]
        entry: dict[str, Any] = {}
        for key in RUN_KEYS:
            values = np.array([r[key] for r in runs], dtype=float)
            finite = values[np.isfinite(values)]
            entry[key] = float(np.mean(values))
            entry[f"{key}_std"] = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
            entry[f"{key}_p05"], entry[f"{key}_p95"] = (
                (float(v) for v in np.percentile(finite, [5, 95])) if finite.size else (math.nan, math.nan)
            )
        entry.update({name: entry[key] for name, key in EXPLICIT_RUN_MEANS.items()})
        entry.update(ensemble_metrics(runs))
        entry["lost_tracks"] = int(sum(is_lost(r) for r in runs))
        entry["runs"] = len(runs)
        slaves[slave] = entry
    return slaves


ENSEMBLE_HEADER = (
    "ensemble RMSE (m) | bound on it (m) | RMSE / bound | channel bound (m) | RMSE / channel bound "
    "| average NEES [95 % χ²] | consistent"
)
"""The Markdown header cells of ``ensemble_cells`` (the tables put them beside the per-run error columns)."""


def _fixed(value: Any, digits: int = 1) -> str:
    return f"{value:.{digits}f}" if isinstance(value, int | float) and math.isfinite(value) else "—"


def ensemble_cells(entry: Mapping[str, Any]) -> str:
    """One slave's ensemble figures as the Markdown cells under ``ENSEMBLE_HEADER``."""
    low, high = entry["nees_interval"]
    consistent = {True: "yes", False: "no", None: "—"}[entry["consistent"]]
    return (
        f"{_fixed(entry['rmse_m'])} | {_fixed(entry['pcrlb_rmse_m'])} | {_fixed(entry['rmse_over_bound'], 2)} | "
        f"{_fixed(entry['channel_pcrlb_rmse_m'])} | {_fixed(entry['rmse_over_channel_bound'], 2)} | "
        f"{_fixed(entry['nees_mean'], 2)} [{_fixed(low, 2)}, {_fixed(high, 2)}] | {consistent}"
    )
