"""An EKF that estimates the slave's modem clock with its position (``filter.clock``, docs/ocean/clocks.md).

A one-way travel time is the slave's modem clock at the first arrival minus the master's transmit stamp
(``channel.acoustic.config.measured_time_of_flight_s``).  With the masters' clocks synchronised (surface
masters on GPS time: offset and drift 0) and the slave's clock reading t + b + d·t at true time t, the
measured time of flight is τ̂ = τ + b + d·t_a (t_a the true arrival time), so the range the slave measures
with its assumed sound speed c is

    z = c·τ̂ + w = ρ + c·(b + d·t) + w,   ρ = √(dx² + dy² + dz²),

and the filter's state is the horizontal position augmented with the clock's offset b (at t = 0) and,
with ``clock = "offset-drift"``, its drift d:

    x = (x, y, b, d),   h(x) = ρ(x, y) + c·(b + d·t),   H = ((x − b_x)/ρ, (y − b_y)/ρ, c, c·t).

b and d are constants of the clock (the channel's model): prediction moves the position only, and their
prior sets how fast they are learnt (``clock_offset_std_s``, ``clock_drift_std_ppm``).  Inside the filter
b is held in milliseconds and d in ppm, so that every column of H is of order metres.  t is the time of
the first arrival on the masters' clock (the transmit stamp plus the measured time of flight; its error,
b + d·t, is milliseconds and changes c·d·t by less than a millimetre).

The update is the Joseph form of filterpy's ``ExtendedKalmanFilter`` (its test oracle), in numpy, with the
χ² gate of ``agents.estimation.gating`` in front.  What the filter assumes: every master keeps the same
time (the state is the slave's clock relative to theirs); masters with clocks of their own would need an
offset per master.
"""

from __future__ import annotations

import math
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from agents.config import FilterConfig
from agents.estimation.gating import GateCounts, RangeGate, normalised_innovation_squared

ClockModel = Literal["offset", "offset-drift"]
MS_PER_S = 1e3
PPM = 1e-6
ClockState = tuple[np.ndarray, np.ndarray, GateCounts]
"""A snapshot: (x, P, the gate's counts), arrays copied."""


@runtime_checkable
class ClockFilter(Protocol):
    """A filter whose range model holds the slave's clock: each range comes with its time and speed."""

    def update_range_timed(
        self,
        range_m: float,
        beacon_m: tuple[float, float],
        variance_m2: float,
        depth_offset_m: float,
        time_s: float,
        sound_speed_mps: float,
    ) -> None:
        """Fuse a range measured at ``time_s`` (s, masters' clock), converted with ``sound_speed_mps``."""
        ...


def clock_prior(model: ClockModel, offset_std_s: float, drift_std_ppm: float) -> np.ndarray:
    """The clock states' prior covariance in the filter's units (ms², and ppm² with drift), zero mean."""
    variances = [(offset_std_s * MS_PER_S) ** 2]
    if model == "offset-drift":
        variances.append(drift_std_ppm**2)
    return np.diag(variances)


def timed_range_jacobian(
    x: np.ndarray, beacon_m: tuple[float, float], depth_offset_m: float, time_s: float, sound_speed_mps: float
) -> tuple[float, np.ndarray]:
    """h(x) = ρ + c·(b + d·t) and its Jacobian H (shape (n,)), for the state x = (x, y, b_ms[, d_ppm]).

    ρ = √(dx² + dy² + dz²); ∂h/∂(x, y) = (dx, dy)/ρ (zeros where ρ = 0), ∂h/∂b_ms = c·10⁻³ m/ms,
    ∂h/∂d_ppm = c·10⁻⁶·t m/ppm.
    """
    dx, dy = float(x[0]) - beacon_m[0], float(x[1]) - beacon_m[1]
    rho = math.hypot(dx, dy, depth_offset_m)
    clock_m = sound_speed_mps * float(x[2]) / MS_PER_S
    jac = np.zeros(x.shape[0])
    if rho > 0.0:
        jac[0], jac[1] = dx / rho, dy / rho
    jac[2] = sound_speed_mps / MS_PER_S
    if x.shape[0] == 4:
        clock_m += sound_speed_mps * PPM * float(x[3]) * time_s
        jac[3] = sound_speed_mps * PPM * time_s
    return rho + clock_m, jac


class ClockRangeEkf:
    """EKF on (x, y, b[, d]): the slave's position and its modem clock's offset (and drift).

    Attributes:
        model: ``"offset"`` or ``"offset-drift"``.
        gate: The χ² innovation gate and its counts (``filter.gate_probability``).
    """

    def __init__(
        self,
        start_m: np.ndarray,
        initial_covariance_m2: np.ndarray,
        *,
        model: ClockModel = "offset-drift",
        offset_std_s: float = 0.01,
        drift_std_ppm: float = 20.0,
        gate_probability: float = 1.0,
    ) -> None:
        self.model = model
        prior = clock_prior(model, offset_std_s, drift_std_ppm)
        n = 2 + prior.shape[0]
        self._x = np.zeros(n)
        self._x[:2] = np.asarray(start_m, dtype=float).reshape(2)
        self._p = np.zeros((n, n))
        self._p[:2, :2] = np.asarray(initial_covariance_m2, dtype=float).reshape(2, 2)
        self._p[2:, 2:] = prior
        self.gate = RangeGate(gate_probability)

    @classmethod
    def from_config(
        cls,
        start_m: np.ndarray,
        initial_covariance_m2: np.ndarray,
        config: FilterConfig,
        rng: np.random.Generator,
    ) -> ClockRangeEkf:
        """The filter of a ``[filter]`` table with ``clock`` ≠ ``"none"`` (``rng`` unused: it draws nothing)."""
        assert config.clock != "none", "a plain EKF has no clock states"
        return cls(
            start_m,
            initial_covariance_m2,
            model=config.clock,
            offset_std_s=config.clock_offset_std_s,
            drift_std_ppm=config.clock_drift_std_ppm,
            gate_probability=config.gate_probability,
        )

    @property
    def position_m(self) -> np.ndarray:
        """Filtered position, shape (2,), metres (a new array)."""
        return self._x[:2].copy()

    @property
    def covariance_m2(self) -> np.ndarray:
        """The position block of the covariance, shape (2, 2), m² (a new array)."""
        return self._p[:2, :2].copy()

    @property
    def clock_offset_s(self) -> float:
        """Estimated clock offset b at t = 0, seconds."""
        return float(self._x[2]) / MS_PER_S

    @property
    def clock_drift_ppm(self) -> float:
        """Estimated clock drift d, ppm (0 for the offset-only model)."""
        return float(self._x[3]) if self._x.shape[0] == 4 else 0.0

    @property
    def clock_covariance(self) -> np.ndarray:
        """Covariance of (b in s[, d in ppm]), shape (1, 1) or (2, 2) (a new array)."""
        scale = np.array([1.0 / MS_PER_S, 1.0])[: self._x.shape[0] - 2]
        return self._p[2:, 2:] * np.outer(scale, scale)

    @property
    def rejected_ranges(self) -> int:
        """Ranges the gate rejected so far."""
        return self.gate.rejected

    def snapshot(self) -> ClockState:
        """Copies of (x, P) and the gate's counts."""
        return self._x.copy(), self._p.copy(), self.gate.counts()

    def restore(self, state: ClockState) -> None:
        """Put a snapshot back (the snapshot stays usable)."""
        x, p, counts = state
        self._x, self._p = x.copy(), p.copy()
        self.gate.set_counts(counts)

    def predict(self, increment_m: np.ndarray, process_covariance_m2: np.ndarray) -> None:
        """x ← x + (u, 0), P ← P + diag(Q, 0): the clock's offset and drift are constants."""
        self._x[:2] += np.asarray(increment_m, dtype=float).reshape(2)
        self._p[:2, :2] += np.asarray(process_covariance_m2, dtype=float).reshape(2, 2)

    def update_range(
        self,
        range_m: float,
        beacon_m: np.ndarray,
        variance_m2: float,
        offset_m: np.ndarray | None = None,
        depth_offset_m: float = 0.0,
    ) -> None:
        """A range without its time cannot be fused: this filter takes ``update_range_timed``.

        Raises:
            TypeError: always (the slave core calls ``update_range_timed`` for a ``ClockFilter``).
        """
        raise TypeError("ClockRangeEkf: a range needs its time and sound speed (update_range_timed)")

    def update_range_timed(
        self,
        range_m: float,
        beacon_m: tuple[float, float],
        variance_m2: float,
        depth_offset_m: float,
        time_s: float,
        sound_speed_mps: float,
    ) -> None:
        """Joseph-form update with h(x) = ρ + c·(b + d·t) if the range passes the gate, else count it:

        S = H P Hᵀ + R,  K = P Hᵀ / S,  x ← x + K·(z − h(x)),  P ← (I − K H) P (I − K H)ᵀ + K R Kᵀ.
        """
        predicted_m, jac = timed_range_jacobian(self._x, beacon_m, depth_offset_m, time_s, sound_speed_mps)
        p_ht = self._p @ jac
        innovation_var_m2 = float(jac @ p_ht) + variance_m2
        innovation_m = float(range_m) - predicted_m
        nis = 0.0 if self.gate.is_open else normalised_innovation_squared(innovation_m, innovation_var_m2)
        if not self.gate.admit(nis):
            return
        gain = p_ht / innovation_var_m2
        i_kh = np.eye(self._x.shape[0]) - np.outer(gain, jac)
        self._x = self._x + gain * innovation_m
        self._p = i_kh @ self._p @ i_kh.T + variance_m2 * np.outer(gain, gain)
