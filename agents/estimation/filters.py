"""Slave position estimators: the on-board EKF (filterpy, Joseph form) and pure dead reckoning.

State is the slave's position (x, y) in metres; its heading is measured directly.  Prediction adds the
dead-reckoning increment with the linearised odometry covariance Q; each range to a master updates
the estimate with R = σ_r².

A slave that may re-run its filter from an earlier node (late ranges) keeps the filter's state there:
``snapshot()`` returns it (copies, never views of live arrays) and ``restore(state)`` puts it back, so
that predicting and updating after ``restore`` gives bit for bit what the filter gave after the
``snapshot``.  The state holds everything ``predict`` and ``update_range`` read or change (a counter of
rejected ranges included).  A filter without the pair is deep-copied instead (``snapshot_filter``).

A filter that gates its ranges (``GatedRangeEkf``, ``RangeUkf``, ``GaussianSumRangeFilter``) counts the
ranges it rejected in ``rejected_ranges``; ``rejected_range_count`` reads it, as 0 for a filter without a
gate, so the attribute stays optional for the filters a scenario names by module path.
"""

from __future__ import annotations

import copy
from typing import Any, Protocol

import numpy as np

from agents.models.kinematics import range_jacobian, range_m


class SlaveFilter(Protocol):
    """What a slave core needs of its estimator."""

    @property
    def position_m(self) -> np.ndarray:
        """Current position estimate, shape (2,), metres."""
        ...

    @property
    def covariance_m2(self) -> np.ndarray:
        """Current covariance, shape (2, 2), m²."""
        ...

    def predict(self, increment_m: np.ndarray, process_covariance_m2: np.ndarray) -> None:
        """Move the estimate by a dead-reckoning increment with process noise Q."""
        ...

    def update_range(
        self, range_m: float, beacon_m: np.ndarray, variance_m2: float, offset_m: np.ndarray | None = None
    ) -> None:
        """Correct with a measured range to ``beacon_m``.

        ``offset_m`` is the displacement from the filtered position to where the slave was when the
        range was taken (a delay-aware filter's motion compensation); ``None`` means zero.
        """
        ...


FilterState = Any  # what a filter's snapshot() returns and its restore() takes: the filter's own choice


class RestorableFilter(SlaveFilter, Protocol):
    """A filter that can hand out its state and be put back into it (cheaper than a deep copy)."""

    def snapshot(self) -> FilterState:
        """The filter's state now: copies of everything predict and update read or change."""
        ...

    def restore(self, state: FilterState) -> None:
        """Put the filter back into a state ``snapshot`` returned (which stays usable afterwards)."""
        ...


class GatingFilter(SlaveFilter, Protocol):
    """A filter with an innovation gate, which counts the ranges it did not fuse."""

    @property
    def rejected_ranges(self) -> int:
        """Ranges the gate rejected so far."""
        ...


def rejected_range_count(filt: SlaveFilter) -> int:
    """The ranges ``filt`` rejected so far: its ``rejected_ranges`` (``GatingFilter``), 0 without a gate."""
    return int(getattr(filt, "rejected_ranges", 0))


class _DeepCopy:
    """The snapshot of a filter without ``snapshot``/``restore``: a deep copy of the whole filter."""

    def __init__(self, filt: SlaveFilter) -> None:
        self.filter = copy.deepcopy(filt)


def snapshot_filter(filt: SlaveFilter) -> FilterState:
    """``filt.snapshot()`` where the filter has one, else a deep copy of it."""
    snapshot = getattr(filt, "snapshot", None)
    return snapshot() if snapshot is not None else _DeepCopy(filt)


def restore_filter(filt: SlaveFilter, state: FilterState) -> SlaveFilter:
    """The filter in ``state`` (from ``snapshot_filter(filt)``): ``filt`` restored in place, or a copy."""
    if isinstance(state, _DeepCopy):
        return copy.deepcopy(state.filter)
    filt.restore(state)  # type: ignore[attr-defined]
    return filt


class DeadReckoningFilter:
    """Dead reckoning only: ranges are ignored."""

    def __init__(self, start_m: np.ndarray, initial_covariance_m2: np.ndarray) -> None:
        self._x = np.asarray(start_m, dtype=float).copy()
        self._p = np.asarray(initial_covariance_m2, dtype=float).copy()

    @property
    def position_m(self) -> np.ndarray:
        """Dead-reckoned position, metres."""
        return self._x

    @property
    def covariance_m2(self) -> np.ndarray:
        """Accumulated odometry covariance, m²."""
        return self._p

    def predict(self, increment_m: np.ndarray, process_covariance_m2: np.ndarray) -> None:
        """Add the increment; grow the covariance by Q."""
        self._x = self._x + increment_m
        self._p = self._p + process_covariance_m2

    def update_range(
        self, range_m: float, beacon_m: np.ndarray, variance_m2: float, offset_m: np.ndarray | None = None
    ) -> None:
        """Ignore the range."""

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (x, P)."""
        return self._x.copy(), self._p.copy()

    def restore(self, state: tuple[np.ndarray, np.ndarray]) -> None:
        """Set (x, P) to copies of a snapshot's."""
        x, p = state
        self._x, self._p = x.copy(), p.copy()


class RangeEkf:
    """EKF on (x, y) with range updates, on filterpy's ``ExtendedKalmanFilter`` (Joseph-form update)."""

    def __init__(self, start_m: np.ndarray, initial_covariance_m2: np.ndarray) -> None:
        from filterpy.kalman import ExtendedKalmanFilter  # imported here: it pulls in scipy (~0.6 s)

        self._ekf = ExtendedKalmanFilter(dim_x=2, dim_z=1)
        self._ekf.x = np.asarray(start_m, dtype=float).reshape(2, 1).copy()
        self._ekf.P = np.asarray(initial_covariance_m2, dtype=float).copy()
        self._ekf.F = np.eye(2)
        self._ekf.B = np.eye(2)

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (x, P): filterpy's other attributes are outputs of the last step, or set before use."""
        return self._ekf.x.copy(), self._ekf.P.copy()

    def restore(self, state: tuple[np.ndarray, np.ndarray]) -> None:
        """Set (x, P) to copies of a snapshot's."""
        x, p = state
        self._ekf.x, self._ekf.P = x.copy(), p.copy()

    @property
    def position_m(self) -> np.ndarray:
        """Filtered position, metres."""
        return self._ekf.x.reshape(2)

    @property
    def covariance_m2(self) -> np.ndarray:
        """Filter covariance, m²."""
        return np.asarray(self._ekf.P)

    def predict(self, increment_m: np.ndarray, process_covariance_m2: np.ndarray) -> None:
        """x ← x + u, P ← P + Q."""
        self._ekf.Q = process_covariance_m2
        self._ekf.predict(u=np.asarray(increment_m, dtype=float).reshape(2, 1))

    def update_range(
        self, range_m: float, beacon_m: np.ndarray, variance_m2: float, offset_m: np.ndarray | None = None
    ) -> None:
        """Joseph-form EKF update with h(x) = ‖x + offset − beacon‖."""
        shift = np.zeros(2) if offset_m is None else np.asarray(offset_m, dtype=float)
        beacon = np.asarray(beacon_m, dtype=float) - shift
        self._ekf.update(
            np.array([[range_m]]),
            HJacobian=lambda x: range_jacobian(x.reshape(2), beacon),
            Hx=lambda x: np.array([[range_m_of(x, beacon)]]),
            R=np.array([[variance_m2]]),
        )


def range_m_of(state: np.ndarray, beacon_m: np.ndarray) -> float:
    """Range from a filter state column to the beacon, metres."""
    return range_m(state.reshape(2), beacon_m)
