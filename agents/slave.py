"""The slave AUV core: follows its planned path, dead reckons, ranges to masters, runs its filter.

No transport code: ``tick``, ``deliver`` and ``finish`` take plain inputs and return an ``AgentOutput``.
Odometry follows "model A" of the README: each cycle the slave measures the travelled distance
d̂ = d + w_d and the heading ψ̂ = ψ + w_ψ of its true displacement, and dead reckoning adds
d̂·(cos ψ̂, sin ψ̂).  A range is c·(measured time of flight − assumed processing delay) + w_r.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.filters import SlaveFilter
from agents.kinematics import dead_reckoning_increment_m, odometry_covariance_m2
from agents.paths import Trajectory
from channel.messages import AgentOutput, Delivery, KinematicState, NodeRecord

TIME_EPS_S = 1e-9


@dataclass(frozen=True)
class SlaveSensors:
    """Sensor model of one slave.

    Attributes:
        distance_std_m: DVL travelled-distance noise per cycle, metres.
        heading_std_rad: Heading noise, radians.
        range_std_m: Acoustic range noise, metres.
        sound_speed_mps: Sound speed the slave assumes to turn time of flight into range, m/s.
        processing_delay_s: Modem processing delay the slave subtracts (delay-aware filters only), s.
        delay_aware: Subtract the processing delay from every time of flight.
    """

    distance_std_m: float
    heading_std_rad: float
    range_std_m: float
    sound_speed_mps: float = 1500.0
    processing_delay_s: float = 0.0
    delay_aware: bool = True


@dataclass(frozen=True)
class SlaveNoise:
    """Every noise draw of one slave, fixed before the run (common random numbers across methods).

    Attributes:
        odometry: Shape (N, 2): distance noise (m) and heading noise (rad) of cycles 1..N.
        ranges_m: Range noise per master name, each shape (N+1,), indexed by cycle, metres.
    """

    odometry: np.ndarray
    ranges_m: dict[str, np.ndarray]


class SlaveCore:
    """One slave AUV: truth, dead reckoning and its estimator."""

    role = "slave"

    def __init__(
        self,
        name: str,
        trajectory: Trajectory,
        dt_s: float,
        filt: SlaveFilter,
        sensors: SlaveSensors,
        noise: SlaveNoise,
    ) -> None:
        self.name, self.trajectory, self.dt_s = name, trajectory, dt_s
        self.filter, self.sensors, self.noise = filt, sensors, noise
        self.clock_s = 0.0
        self.cycle = 0
        self.dr_m = trajectory.position_at(0.0).copy()
        self.pending: list[Delivery] = []
        self.applied_from: list[str] = []
        self.rejected = 0

    def tick(self, time_s: float, cycle: int) -> AgentOutput:
        """Advance to node ``cycle``: close the previous node's record, dead reckon, apply due ranges."""
        records = (self._record(),) if cycle > 0 else ()
        if cycle > 0:
            self.applied_from = []
            self._dead_reckon(self.clock_s, time_s, cycle)
        self.clock_s, self.cycle = time_s, cycle
        due = [d for d in self.pending if d.arrival_time_s <= time_s + TIME_EPS_S]
        self.pending = [d for d in self.pending if d.arrival_time_s > time_s + TIME_EPS_S]
        for delivery in due:
            self._apply(delivery)
        return AgentOutput(state=self.true_state(), records=records)

    def deliver(self, delivery: Delivery) -> AgentOutput:
        """Take a ping: apply it now if it arrived at the current node time, else hold it for the next."""
        if delivery.ping.sender not in self.noise.ranges_m:
            self.rejected += 1
        elif delivery.arrival_time_s <= self.clock_s + TIME_EPS_S:
            self._apply(delivery)
        else:
            self.pending.append(delivery)
        return AgentOutput()

    def finish(self) -> AgentOutput:
        """Close the last node's record."""
        return AgentOutput(records=(self._record(),))

    def true_state(self) -> KinematicState:
        """True kinematics now."""
        p = self.trajectory.position_at(self.clock_s)
        v = self.trajectory.velocity_at(self.clock_s)
        return KinematicState(self.clock_s, (float(p[0]), float(p[1])), (float(v[0]), float(v[1])))

    def measured_range_m(self, delivery: Delivery) -> float:
        """The range this slave measures from a delivery, metres (c·time of flight + noise)."""
        tof_s = delivery.time_of_flight_s
        if self.sensors.delay_aware:
            tof_s -= self.sensors.processing_delay_s
        noise_m = float(self.noise.ranges_m[delivery.ping.sender][delivery.ping.cycle])
        return self.sensors.sound_speed_mps * tof_s + noise_m

    def _apply(self, delivery: Delivery) -> None:
        beacon = np.asarray(delivery.ping.position_m, dtype=float)
        variance = self.sensors.range_std_m**2
        self.filter.update_range(self.measured_range_m(delivery), beacon, variance)
        self.applied_from.append(delivery.ping.sender)

    def _dead_reckon(self, t0_s: float, t1_s: float, cycle: int) -> None:
        chord = self.trajectory.position_at(t1_s) - self.trajectory.position_at(t0_s)
        w_d, w_psi = self.noise.odometry[cycle - 1]
        d_hat = float(np.hypot(*chord)) + w_d
        psi_hat = math.atan2(chord[1], chord[0]) + w_psi
        inc = np.array(dead_reckoning_increment_m(d_hat, psi_hat, xp=math))
        q = odometry_covariance_m2(d_hat, psi_hat, self.sensors.distance_std_m, self.sensors.heading_std_rad)
        self.dr_m = self.dr_m + inc
        self.filter.predict(inc, q)

    def _record(self) -> NodeRecord:
        p = self.trajectory.position_at(self.clock_s)
        x, cov = self.filter.position_m, self.filter.covariance_m2
        return NodeRecord(
            agent=self.name,
            cycle=self.cycle,
            time_s=self.clock_s,
            true_m=(float(p[0]), float(p[1])),
            nav_m=(float(x[0]), float(x[1])),
            dr_m=(float(self.dr_m[0]), float(self.dr_m[1])),
            covariance_m2=tuple(float(c) for c in cov.reshape(4)),  # type: ignore[arg-type]
            ranges_from=tuple(self.applied_from),
        )
