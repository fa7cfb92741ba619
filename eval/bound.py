"""Posterior Cramér–Rao lower bound (Tichavský et al. 1998) for the slave position.

With F = I (the increment is an input):  J_{k+1} = (Q_k + J_k⁻¹)⁻¹ + Σ_masters h hᵀ / σ_r², h the unit vector
from the master to the slave, evaluated on the true trajectories with the ranges the slave received.  The
recursion is ``agents.estimation.information`` (the one the ``fim`` planner predicts with).

``channel_pcrlb_position_std_m`` is the bound for what the channel delivered: only the ranges that arrived,
each counted at the time it was measured and usable from its hand-over on, each weighted by the
information reduction of the contaminated range likelihood (``docs/metrics.md``), and each with its own
variance where it has one: the link budget's σ_r² over its path (``channel.acoustic.link_noise``) plus its
master's navigation covariance projected on the line of sight.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from agents.estimation import information as info
from agents.models.odometry import OdometryModel


def pcrlb_position_std_m(
    true_m: np.ndarray,
    beacons_m: Sequence[Sequence[np.ndarray]],
    *,
    initial_std_m: float,
    distance_std_m: float,
    heading_std_rad: float,
    range_std_m: float,
    depth_offsets_m: Sequence[Sequence[float]] | None = None,
) -> np.ndarray:
    """sqrt(trace J_k⁻¹) at nodes 1..N, metres.

    The odometry and range terms of every node are computed first (vectorised over the nodes), then the
    recursion runs on Python floats: the same operations of ``agents.estimation.information`` on scalars,
    so the same bits as on arrays.  A node with more than two ranges (where numpy's sum over the nodes'
    padded ranges could associate differently) or a singular step runs the recursion on numpy scalars.

    Args:
        true_m: True slave positions at nodes 0..N, shape (N+1, 2).
        beacons_m: For each node 1..N, the true positions of the masters whose ranges were received.
        initial_std_m: Standard deviation of the known launch position.
        distance_std_m: Odometry distance noise per cycle.
        heading_std_rad: Odometry heading noise.
        range_std_m: Range noise.
        depth_offsets_m: For each node 1..N, the depth difference (slave − master) of each of its
            ranges, metres (slant ranges: ``information.range_information``); ``None``: all 0.
    """
    true_m = np.asarray(true_m, dtype=float)
    odometry = OdometryModel(distance_std_m, heading_std_rad)
    first = info.sym2(np.eye(2) / initial_std_m**2)
    if depth_offsets_m is not None and any(dz != 0.0 for node in depth_offsets_m for dz in node):
        return _pcrlb_on_arrays(true_m, beacons_m, odometry, first, range_std_m, depth_offsets_m)
    if len(true_m) < 2 or any(len(node) > SCALAR_RANGES for node in beacons_m):
        return _pcrlb_on_arrays(true_m, beacons_m, odometry, first, range_std_m)
    chords = np.diff(true_m, axis=0)
    q = info.sym2(np.array([odometry.chord_covariance_m2(chord) for chord in chords]))
    nodes = len(chords)
    masters = np.zeros((nodes, SCALAR_RANGES, 2))
    received = np.zeros((nodes, SCALAR_RANGES))
    for k, node in enumerate(beacons_m[:nodes]):
        for i, b in enumerate(node):
            masters[k, i], received[k, i] = b, 1.0
    terms = info.range_information(true_m[1:, None, :], masters, range_std_m, received)
    ranges = list(zip(*(part.sum(axis=1).tolist() for part in terms), strict=True))
    steps = zip(*(part.tolist() for part in q), strict=True)
    j = info.Sym2(*(float(part) for part in first))  # type: ignore[arg-type]
    out = []
    try:
        for k, (qa, qb, qc) in enumerate(steps):
            summed = info.Sym2(*ranges[k]) if len(beacons_m[k]) else None  # type: ignore[arg-type]
            j = info.information_step(j, info.Sym2(qa, qb, qc), summed)  # type: ignore[arg-type]
            out.append(math.sqrt(info.trace_of_inverse_m2(j)))  # type: ignore[arg-type]
    except (ZeroDivisionError, ValueError):  # a singular step: numpy's inf and NaN, as before
        return _pcrlb_on_arrays(true_m, beacons_m, odometry, first, range_std_m)
    return np.array(out)


SCALAR_RANGES = 2
"""The most ranges a node may hold for the scalar recursion: a sum of at most two terms is one rounding,
whatever the padding and the order."""


def _pcrlb_on_arrays(
    true_m: np.ndarray,
    beacons_m: Sequence[Sequence[np.ndarray]],
    odometry: OdometryModel,
    first: info.Sym2,
    range_std_m: float,
    depth_offsets_m: Sequence[Sequence[float]] | None = None,
) -> np.ndarray:
    """``pcrlb_position_std_m`` node by node on numpy scalars (any number of ranges, singular steps;
    slant ranges)."""
    j = first
    out = np.empty(len(true_m) - 1)
    for k in range(1, len(true_m)):
        q = odometry.chord_covariance_m2(true_m[k] - true_m[k - 1])
        received = beacons_m[k - 1]
        dz: np.ndarray | float = (
            0.0 if depth_offsets_m is None else np.asarray(depth_offsets_m[k - 1], dtype=float)
        )
        ranges = (
            info.range_information(
                true_m[k], np.asarray(received, dtype=float).reshape(-1, 2), range_std_m, 1.0, dz
            )
            if len(received)
            else None
        )
        summed = info.Sym2(*(np.sum(part) for part in ranges)) if ranges is not None else None
        j = info.information_step(j, info.sym2(q), summed)
        out[k - 1] = float(np.sqrt(info.trace_of_inverse_m2(j)))
    return out


class DeliveredRange(NamedTuple):
    """One range the channel delivered to a slave, as the channel-aware bound reads it.

    Attributes:
        measured_s: When the filter takes it to have been measured (delay-aware: the sound's arrival;
            naive: the hand-over), seconds.
        handed_over_s: When the modem handed it to the vehicle, seconds.
        master_m: The master's true position at the transmit time, metres.
        depth_offset_m: The slave's depth minus the master's, metres (0: a horizontal range).
        range_var_m2: The range's variance, m² (σ_r² of its path, plus the master's covariance along
            the line of sight); NaN: ``range_std_m``².
    """

    measured_s: float
    handed_over_s: float
    master_m: tuple[float, float]
    depth_offset_m: float = 0.0
    range_var_m2: float = math.nan


def channel_pcrlb_position_std_m(
    true_m: np.ndarray,
    dt_s: float,
    ranges: Sequence[DeliveredRange],
    *,
    initial_std_m: float,
    distance_std_m: float,
    heading_std_rad: float,
    range_std_m: float,
    information_factor: float = 1.0,
    max_lag_cycles: int | None = None,
) -> np.ndarray:
    """sqrt(trace J_j⁻¹) at nodes 1..N from the ranges the channel delivered, metres.

    Each range's information (``information_factor`` times that of a Gaussian range: the reduction of a
    contaminated range likelihood, ``information.outlier_information_factor``) counts in the cycle it was
    measured in, at its time within the cycle (the slave's true position then), and only from the first
    node at or after its hand-over (``information.delayed_trace_of_inverse_m2``); one handed over
    ``max_lag_cycles`` or more cycles after its own is dropped, as the filter drops it.  A range with a
    ``range_var_m2`` of its own counts with that variance instead of ``range_std_m``².

    Args:
        true_m: True slave positions at nodes 0..N (node k at time k·dt), shape (N+1, 2).
        dt_s: Cycle length, seconds.
        ranges: The delivered ranges.
        initial_std_m, distance_std_m, heading_std_rad, range_std_m: As ``pcrlb_position_std_m``.
        information_factor: q ∈ (0, 1] applied to every range's information.
        max_lag_cycles: The filter's history; ``None``: no range is dropped.
    """
    true_m = np.asarray(true_m, dtype=float)
    nodes = len(true_m) - 1
    if nodes < 1:
        return np.zeros(0)
    odometry = OdometryModel(distance_std_m, heading_std_rad)
    q = [info.sym2(odometry.chord_covariance_m2(chord)) for chord in np.diff(true_m, axis=0)]
    first = info.sym2(np.eye(2) / initial_std_m**2)
    times = np.arange(nodes + 1) * dt_s
    timed = []
    for r in ranges:
        cycle = min(max(1, math.ceil(r.measured_s / dt_s - 1e-9)), nodes)
        usable = max(cycle, math.ceil(r.handed_over_s / dt_s - 1e-9))
        if max_lag_cycles is not None and usable > cycle and usable - cycle >= max(1, max_lag_cycles):
            continue  # handed over after its cycle closed, older than the filter's history
        share = min(1.0, max(1e-12, (r.measured_s - times[cycle - 1]) / dt_s))
        slave = np.array([np.interp(r.measured_s, times, true_m[:, i]) for i in (0, 1)])
        master = np.asarray(r.master_m, dtype=float)
        std_m = range_std_m if math.isnan(r.range_var_m2) else math.sqrt(r.range_var_m2)
        if r.depth_offset_m == 0.0:
            term = info.range_information(slave, master, std_m, information_factor)
        else:
            term = info.range_information(slave, master, std_m, information_factor, r.depth_offset_m)
        timed.append(info.TimedRange(cycle, share, usable, term))
    return np.sqrt(info.delayed_trace_of_inverse_m2(first, q, timed))
