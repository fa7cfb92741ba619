"""The slave AUV core: follows its planned path, dead reckons, ranges to masters, runs its filter.

No transport code: ``tick``, ``deliver`` and ``finish`` take plain inputs and return an ``AgentOutput``.
Odometry follows "model A" of the README: each cycle the slave measures the travelled distance
d̂ = d + w_d and the heading ψ̂ = ψ + w_ψ of its true displacement, and dead reckoning adds
d̂·(cos ψ̂, sin ψ̂).  A range is c·(measured one-way time of flight) + w_r, with c the speed the slave
assumes (``SlaveSensors.sound_speed_mps``, or the harmonic mean of its assumed profile between the
master's depth, sent in its ping, and the slave's measured depth).

Depth (``docs/ocean.md``): the slave holds its depth or swims a yo-yo (``agents.models.depth``) and reads
it with a depth sensor when each ping arrives (σ ``depth_std_m`` per reading; a slave at the surface reads
0).  A range between different depths is a slant range; the filter keeps a horizontal state and is handed
dz = (slave's measured depth − master's depth) with h(x) = √(dx² + dy² + dz²), and R grows by
(dz / r)²·σ_depth² (the depth reading's error seen along the line of sight).  Where dz = 0 the filter is
called exactly as in a flat world.

R of each range (``filter.range_noise``, ``filter.master_uncertainty``): σ_r² of ``noise.range_std_m``, or
of the filter's own link budget at the measured range (``channel.acoustic.link_noise.range_std_m``); with
the master's broadcast covariance P_m taken into account, plus d_hᵀ P_m d_h / r² (d_h the horizontal offset
from the master to the slave's estimate when the range is taken, r the measured range, at least |d_h|); it
is fixed for each range when the range is taken, and passed to the filter with it.

Clocks (``docs/ocean/clocks.md``): a filter with clock states (``agents.estimation.clock.ClockFilter``,
``filter.clock``) is handed each range with the time of its first arrival on the masters' clock (transmit
stamp + measured time of flight) and the speed it was converted with, and models it as
ρ + c·(b + d·t); every other filter is called as before.

Every range carries the time the filter believes it was taken:

* ``delay_aware`` (the default): when the sound reached the slave, transmit stamp + time of flight (the
  modem times the packet's first arrival; the hand-over delay that follows does not matter);
* naive: when the message was handed over, as if ranges were instantaneous.

A delivery that reaches the slave at its current node time (the ``ideal`` channel) is a range taken
now.  Ranges taken inside a cycle are fused when the cycle closes at the next node, where its
dead-reckoning increment u and covariance Q are known: the filter predicts through the cycle in pieces,
to each range's time (fraction f of the cycle: f·u with f·Q, the odometry noise spread over the cycle
like a random walk, so the node covariance is exactly the one-step Q), fuses the range against the
master's transmit-time position there, and predicts on to the node.  A cycle without ranges is one
prediction with u and Q, as in the paper.

A delivery handed over between nodes waits for the next tick, so a node's record holds only what had
reached the vehicle by that node's time.  A delay-aware range handed over after its cycle closed
(hand-over delays past the node, or out of order) is inserted into the kept history at that tick and the
filter is re-run from that cycle's start node (buffer and re-filter); one older than ``max_lag_cycles``
is dropped and counted in ``late_dropped``.  Records already emitted stay as they were.  The history
holds the filter's own state at each cycle's start node (``snapshot``), not copies of the filter, and
is not kept at all where no range can be late (naive timing, or ``late_ranges`` off: the ``ideal``
channel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from agents.config import CurrentConfig
from agents.estimation.clock import ClockFilter
from agents.estimation.filters import (
    EkfState,
    FilterState,
    Matrix2,
    Pair,
    ScalarFilter,
    SlaveFilter,
    rejected_range_count,
    restore_filter,
    snapshot_filter,
)
from agents.models.depth import DepthTrack
from agents.models.guidance import GuidedMotion, PlannedMotion
from agents.models.kinematics import dead_reckoning_increment_m, odometry_covariance_terms_m2
from agents.models.odometry import OdometryModel, debiased_covariance_terms_m2, debiased_increment_m
from agents.models.paths import Trajectory
from channel.acoustic.link_noise import LinkBudget, range_std_m
from channel.acoustic.sound_speed import SoundSpeedProfile
from channel.messages import (
    AgentOutput,
    Delivery,
    KinematicState,
    NodeRecord,
    Ping,
    Report,
    Transmission,
)

TIME_EPS_S = 1e-9
_NOTHING = AgentOutput()  # a delivery's answer: a slave emits nothing when it takes a ping (frozen, shared)


@dataclass(frozen=True)
class SlaveSensors:
    """Sensor model of one slave.

    Attributes:
        distance_std_m: DVL travelled-distance noise per cycle, metres.
        heading_std_rad: Heading noise, radians.
        range_std_m: Acoustic range noise, metres.
        sound_speed_mps: Sound speed the slave assumes to turn time of flight into range, m/s.
        delay_aware: Time each range by its time of flight and re-filter late ones (else: naive).
        max_lag_cycles: Cycles of history kept for re-filtering late ranges (delay-aware only).
        late_ranges: Whether a range can reach the slave after the node that closes its cycle (not on
            the ``ideal`` channel, where every range arrives when it is taken); off, no history is kept.
        debias_odometry: Hand the filter the debiased increment λ⁻¹·u and its covariance Q̃
            (``agents.models.odometry``) instead of u and the linearised Q; the dead-reckoning track
            (``dr_m``) stays model A's own.
        depth_std_m: Depth-sensor noise per reading, metres.
        slant: Hand the filter the depth offset of each range (else: every range taken as horizontal).
        assumed_profile: The sound-speed profile the slave assumes (``None``: ``sound_speed_mps``).
        range_budget: The link budget of the filter's R (``None``: R = ``range_std_m``²).
        master_uncertainty: Inflate R by the master's broadcast covariance along the line of sight.
    """

    distance_std_m: float
    heading_std_rad: float
    range_std_m: float
    sound_speed_mps: float = 1500.0
    delay_aware: bool = True
    max_lag_cycles: int = 10
    late_ranges: bool = True
    debias_odometry: bool = False
    depth_std_m: float = 0.0
    slant: bool = True
    assumed_profile: SoundSpeedProfile | None = None
    range_budget: LinkBudget | None = None
    master_uncertainty: bool = False

    @property
    def keeps_history(self) -> bool:
        """Whether the slave keeps the cycles it may have to re-filter."""
        return self.delay_aware and self.late_ranges and self.max_lag_cycles > 0


@dataclass(frozen=True)
class SlaveNoise:
    """Every noise draw of one slave, fixed before the run (common random numbers across methods).

    Attributes:
        odometry: Shape (N, 2): distance noise (m) and heading noise (rad) of cycles 1..N.
        ranges_m: Range noise per master name, each shape (N+1,), indexed by cycle, metres.
        depths_m: Depth-sensor noise per master name (a reading at each ping), each shape (N+1,),
            indexed by cycle, metres; none: no depth noise.
    """

    odometry: np.ndarray
    ranges_m: dict[str, np.ndarray]
    depths_m: dict[str, np.ndarray] | None = None


@dataclass(frozen=True)
class ReportSchedule:
    """When a slave reports its estimate (``[reports]``, ``docs/closed_loop.md``).

    Attributes:
        period_cycles: A report at every node k ≥ 1 with k mod period = 0 (and k < N: a report sent at
            the last node would arrive after the mission).
        transmit_offset_s: Start of the slave's report slot after the node time, seconds.
    """

    period_cycles: int
    transmit_offset_s: float

    def due(self, cycle: int, steps: int) -> bool:
        """Whether a report is sent at node ``cycle`` of a mission of ``steps`` cycles."""
        return 1 <= cycle < steps and cycle % self.period_cycles == 0


class RangeMeasurement(NamedTuple):
    """One range as the filter uses it.

    Attributes:
        time_s: When the filter takes the range to have been measured, seconds.
        sender: Master that sent the ping.
        cycle: Cycle of the ping.
        range_m: Measured range, metres.
        beacon_m: The master's broadcast position at transmit time, metres.
        depth_offset_m: The slave's measured depth minus the master's, metres (0: a horizontal range).
        range_var_m2: σ_r² of this range (the filter's model, the master's covariance included), m²; NaN:
            the slave's fixed one.
        clock_time_s: First arrival on the masters' clock, transmit stamp + measured time of flight, s
            (what a filter with clock states multiplies the drift by).
        sound_speed_mps: The speed the range was converted with, m/s (the clock term's c).
    """

    time_s: float
    sender: str
    cycle: int
    range_m: float
    beacon_m: tuple[float, float]
    depth_offset_m: float = 0.0
    range_var_m2: float = math.nan
    clock_time_s: float = 0.0
    sound_speed_mps: float = 0.0


@dataclass
class CycleStep:
    """One closed cycle of the filter's history: what is needed to run it again.

    Attributes:
        start_s: Node time the cycle starts at, seconds.
        end_s: Node time it ends at, seconds.
        increment_m: Dead-reckoning increment of the cycle, metres.
        covariance_m2: Its covariance Q, m².
        before: The filter's state at the start node (``snapshot_filter``); ``None`` where no history is
            kept.
        ranges: Ranges taken inside the cycle.
    """

    start_s: float
    end_s: float
    increment_m: np.ndarray
    covariance_m2: np.ndarray
    before: FilterState
    ranges: list[RangeMeasurement] = field(default_factory=list)


def _matrix(terms: Matrix2) -> np.ndarray:
    """A 2×2 array from its entries row by row."""
    return np.array([[terms[0], terms[1]], [terms[2], terms[3]]])


def slant_variance_m2(m: RangeMeasurement, range_var_m2: float, depth_var_m2: float) -> float:
    """R of a slant range: σ_r² + (dz / r)²·σ_depth², with r the measured range (at least |dz|), m²."""
    dz = m.depth_offset_m
    return range_var_m2 + (dz / max(abs(m.range_m), abs(dz))) ** 2 * depth_var_m2


def update_with(
    filt: SlaveFilter, m: RangeMeasurement, range_var_m2: float, depth_var_m2: float, clocked: bool = False
) -> None:
    """Fuse one range: as in a flat world where dz = 0, else a slant range with its R (the range's own
    σ_r² where it has one, else ``range_var_m2``); a ``clocked`` filter (``ClockFilter``) also gets the
    range's time and sound speed."""
    if not math.isnan(m.range_var_m2):
        range_var_m2 = m.range_var_m2
    if clocked:
        variance_m2 = range_var_m2 if m.depth_offset_m == 0.0 else slant_variance_m2(m, range_var_m2, depth_var_m2)
        timed = filt.update_range_timed  # type: ignore[attr-defined]
        timed(m.range_m, m.beacon_m, variance_m2, m.depth_offset_m, m.clock_time_s, m.sound_speed_mps)
        return
    beacon = np.asarray(m.beacon_m, dtype=float)
    if m.depth_offset_m == 0.0:
        filt.update_range(m.range_m, beacon, range_var_m2)
        return
    variance_m2 = slant_variance_m2(m, range_var_m2, depth_var_m2)
    filt.update_range(m.range_m, beacon, variance_m2, depth_offset_m=m.depth_offset_m)  # type: ignore[call-arg]


def run_cycle(
    filt: SlaveFilter, step: CycleStep, range_var_m2: float, depth_var_m2: float = 0.0, clocked: bool = False
) -> None:
    """Predict ``filt`` through one cycle, fusing each range at its time (see the module docstring)."""
    span_s = step.end_s - step.start_s
    done = 0.0
    for m in sorted(step.ranges, key=lambda m: (m.time_s, m.sender, m.cycle)):
        frac = min(1.0, max(0.0, (m.time_s - step.start_s) / span_s))
        if frac > done:
            filt.predict((frac - done) * step.increment_m, (frac - done) * step.covariance_m2)
            done = frac
        update_with(filt, m, range_var_m2, depth_var_m2, clocked)
    if done < 1.0:
        filt.predict((1.0 - done) * step.increment_m, (1.0 - done) * step.covariance_m2)


class SlaveCore:
    """One slave AUV: truth, dead reckoning and its estimator.

    Attributes:
        pending: Deliveries handed over since the last node, fused at the next tick.
        applied_from: Senders of the ranges fused since the last node record.
        rejected: Deliveries from senders that are not masters of this run.
        late_refiltered: Late ranges fused by re-running the filter from their cycle.
        late_dropped: Late ranges older than the kept history, dropped.
    """

    role = "slave"

    def __init__(
        self,
        name: str,
        trajectory: Trajectory,
        dt_s: float,
        filt: SlaveFilter,
        sensors: SlaveSensors,
        noise: SlaveNoise,
        motion: GuidedMotion | None = None,
        reports: ReportSchedule | None = None,
        current: CurrentConfig | None = None,
        depth: DepthTrack | None = None,
    ) -> None:
        self.name, self.trajectory, self.dt_s = name, trajectory, dt_s
        self.depth = depth or DepthTrack()
        self._depth_noise_m: dict[str, list[float]] = {
            m: np.asarray(v, dtype=float).tolist() for m, v in (noise.depths_m or {}).items()
        }
        self._depth_var_m2 = sensors.depth_std_m**2
        self.filter, self.sensors, self.noise = filt, sensors, noise
        self.odometry = OdometryModel(sensors.distance_std_m, sensors.heading_std_rad)
        self._odometry_noise: list[list[float]] = np.asarray(noise.odometry, dtype=float).tolist()
        self._range_noise_m: dict[str, list[float]] = {
            m: np.asarray(v, dtype=float).tolist() for m, v in noise.ranges_m.items()
        }
        self._range_var_m2 = sensors.range_std_m**2
        self._steps = len(noise.odometry)
        self.clock_s = 0.0
        self.cycle = 0
        self.track = trajectory.sample_nodes(len(noise.odometry), dt_s)
        start = self.track.position_m(0.0, 0)
        self.dr_m: tuple[float, float] = (float(start[0]), float(start[1]))
        self.pending: list[Delivery] = []
        self.applied_from: list[str] = []
        self.history: list[CycleStep] = []
        self.rejected = 0
        self.late_refiltered = 0
        self.late_dropped = 0
        self.reports_heard = 0
        self.reports = reports
        self.motion: PlannedMotion | GuidedMotion = (
            motion if motion is not None else PlannedMotion(self.track, current or CurrentConfig())
        )
        self.motion.start_cycle(0.0, 0, self._estimate())

    @property
    def filter(self) -> SlaveFilter:
        """The slave's estimator."""
        return self._filter

    @filter.setter
    def filter(self, filt: SlaveFilter) -> None:
        """Set the estimator and look its float entry points up once (``None`` where it is no
        ``ScalarFilter``)."""
        self._filter = filt
        scalar = filt if isinstance(filt, ScalarFilter) else None
        self._update_floats = None if scalar is None else scalar.update_range_floats
        self._predict_floats = None if scalar is None else scalar.predict_floats
        self._state_floats = None if scalar is None else scalar.state_floats
        self._clocked = isinstance(filt, ClockFilter)

    def _estimate(self) -> tuple[float, float]:
        return self._state()[0]

    def _state(self) -> EkfState:
        """The filter's position and covariance (row by row) as floats."""
        state_floats = self._state_floats
        if state_floats is not None:
            return state_floats()  # type: ignore[no-any-return]
        x, cov = self.filter.position_m, self.filter.covariance_m2
        p00, p01, p10, p11 = np.asarray(cov, dtype=float).reshape(4).tolist()
        return (float(x[0]), float(x[1])), (p00, p01, p10, p11)

    def tick(self, time_s: float, cycle: int) -> AgentOutput:
        """Advance to node ``cycle``: close the previous node's record, re-filter late ranges, dead reckon,
        fuse the cycle's ranges."""
        records = (self._record(),) if cycle > 0 else ()
        if cycle > 0:
            self.applied_from = []
            if self.pending:
                is_late = [self.measurement_time_s(d) <= self.clock_s + TIME_EPS_S for d in self.pending]
                late = [d for d, flag in zip(self.pending, is_late, strict=True) if flag]
                self.pending = [d for d, flag in zip(self.pending, is_late, strict=True) if not flag]
                self._fuse_late([self._measurement(d, self.measurement_time_s(d)) for d in late])
            self._close_cycle(self.clock_s, time_s, cycle)
        self.clock_s, self.cycle = time_s, cycle
        steps = self._steps
        if 0 < cycle < steps and self.motion.steers:  # a planned motion decides nothing
            self.motion.start_cycle(time_s, cycle, self._estimate())
        tx = (self._report(),) if self.reports is not None and self.reports.due(cycle, steps) else ()
        return AgentOutput(state=self.true_state(), transmissions=tx, records=records)

    def _report(self) -> Transmission:
        """The report of the estimate at this node, sent at the start of the slave's report slot."""
        assert self.reports is not None
        transmit_s = self.clock_s + self.reports.transmit_offset_s
        x, cov = self._state()
        report = Report(
            sender=self.name,
            cycle=self.cycle,
            position_m=x,
            covariance_m2=cov,
            estimate_time_s=self.clock_s,
            transmit_time_s=transmit_s,
        )
        position = self.motion.position_floats(transmit_s, self.cycle)
        return Transmission(ping=report, true_position_m=position, true_depth_m=self.depth.at_m(transmit_s))

    def deliver(self, delivery: Delivery) -> AgentOutput:
        """Take a ping: fuse it now if it arrived at the current node time, else keep it for the next tick.

        Nothing handed over after a node changes that node's record: what the vehicle knew at the time.
        """
        ping = delivery.ping
        if isinstance(ping, Report):
            self.reports_heard += 1  # another slave's report: no range is taken from it
        elif ping.sender not in self._range_noise_m:
            self.rejected += 1
        elif delivery.arrival_time_s > self.clock_s + TIME_EPS_S:
            self.pending.append(delivery)
        elif self.measurement_time_s(delivery) >= self.clock_s - TIME_EPS_S:
            self._fuse_now(delivery)
        else:
            self._fuse_late([self._measurement(delivery, self.measurement_time_s(delivery))])
        return _NOTHING

    def finish(self) -> AgentOutput:
        """Close the last node's record."""
        return AgentOutput(records=(self._record(),))

    def true_state(self) -> KinematicState:
        """True kinematics now."""
        motion, t_s, cycle = self.motion, self.clock_s, self.cycle
        position, velocity = motion.position_floats(t_s, cycle), motion.velocity_mps(t_s, cycle)
        depth = self.depth
        if not depth.varies:
            return KinematicState(t_s, position, velocity, depth.mean_m)
        return KinematicState(t_s, position, velocity, depth.at_m(t_s), depth.rate_mps(t_s))

    def measured_depth_m(self, delivery: Delivery) -> float:
        """The slave's depth-sensor reading when the ping of ``delivery`` arrives (its first arrival as
        the modem times it), metres (at the surface: 0)."""
        depth = self.depth
        if depth.at_surface:
            return 0.0
        ping = delivery.ping
        true_m = depth.at_m(min(ping.transmit_time_s + delivery.time_of_flight_s, delivery.arrival_time_s))
        noise = self._depth_noise_m.get(ping.sender)
        return true_m + (noise[ping.cycle] if noise is not None else 0.0)

    def measured_range_m(self, delivery: Delivery) -> float:
        """The range this slave measures from a delivery, metres (c·time of flight + noise, c the speed it
        assumes: ``range_speed_mps``)."""
        noise_m = self._range_noise_m[delivery.ping.sender][delivery.ping.cycle]
        return self.range_speed_mps(delivery) * delivery.time_of_flight_s + noise_m

    def range_speed_mps(self, delivery: Delivery) -> float:
        """The speed this slave turns the time of flight of ``delivery`` into range with, m/s: the constant
        it assumes, or its assumed profile's harmonic mean between the two depths."""
        profile = self.sensors.assumed_profile
        if profile is None:
            return self.sensors.sound_speed_mps
        ping = delivery.ping
        master_depth_m = ping.depth_m if isinstance(ping, Ping) else 0.0
        return profile.harmonic_mean_mps(master_depth_m, self.measured_depth_m(delivery))

    def depth_offset_m(self, delivery: Delivery) -> float:
        """dz the filter is handed for the range of ``delivery``: measured depth − the master's, metres
        (0 without ``sensors.slant``)."""
        ping = delivery.ping
        if not self.sensors.slant or not isinstance(ping, Ping):
            return 0.0
        if self.depth.at_surface and ping.depth_m == 0.0:
            return 0.0
        return self.measured_depth_m(delivery) - ping.depth_m

    def measurement_time_s(self, delivery: Delivery) -> float:
        """When this slave's filter takes the range of ``delivery`` to have been measured, seconds.

        Delay-aware: the first arrival of the sound, transmit stamp + time of flight (never after the
        hand-over; on the ``ideal`` channel the two coincide with the transmit time).  Naive: the hand-over.
        """
        if not self.sensors.delay_aware:
            return delivery.arrival_time_s
        return min(delivery.ping.transmit_time_s + delivery.time_of_flight_s, delivery.arrival_time_s)

    def _measurement(self, delivery: Delivery, time_s: float) -> RangeMeasurement:
        ping = delivery.ping
        beacon = (float(ping.position_m[0]), float(ping.position_m[1]))
        range_m, dz_m = self.measured_range_m(delivery), self.depth_offset_m(delivery)
        var_m2 = self.range_variance_m2(ping, range_m, beacon)
        if not self._clocked:
            return RangeMeasurement(time_s, ping.sender, ping.cycle, range_m, beacon, dz_m, var_m2)
        clock_s = ping.transmit_time_s + delivery.time_of_flight_s
        speed = self.range_speed_mps(delivery)
        return RangeMeasurement(time_s, ping.sender, ping.cycle, range_m, beacon, dz_m, var_m2, clock_s, speed)

    def range_variance_m2(self, ping: Ping | Report, range_m: float, beacon_m: tuple[float, float]) -> float:
        """R of a range (see the module docstring), m²: the fixed σ_r² object itself where neither the link
        model nor the master's covariance applies."""
        sensors = self.sensors
        var_m2 = self._range_var_m2
        if sensors.range_budget is not None:
            var_m2 = range_std_m(sensors.range_budget, abs(range_m)) ** 2
        cov = ping.covariance_m2 if isinstance(ping, Ping) else None
        if sensors.master_uncertainty and cov is not None and any(cov):
            x_m = self._estimate()
            dx, dy = x_m[0] - beacon_m[0], x_m[1] - beacon_m[1]
            r2 = max(range_m * range_m, dx * dx + dy * dy)
            if r2 > 0.0:
                var_m2 = var_m2 + (cov[0] * dx * dx + (cov[1] + cov[2]) * dx * dy + cov[3] * dy * dy) / r2
        return var_m2

    def _fuse_now(self, delivery: Delivery) -> None:
        """The range of a delivery taken at the current node: fuse it into the current estimate (by the
        filter's float fast path where it has one and the range is horizontal and untimed)."""
        measurement = self._measurement(delivery, self.clock_s)
        update_floats = self._update_floats
        if update_floats is not None and not self._clocked and measurement.depth_offset_m == 0.0:
            update_floats(measurement.range_m, measurement.beacon_m, measurement.range_var_m2)
        else:
            update_with(self.filter, measurement, self._range_var_m2, self._depth_var_m2, self._clocked)
        if self.history:
            self.history[-1].ranges.append(measurement)
        self.applied_from.append(delivery.ping.sender)

    def _fuse_late(self, late: list[RangeMeasurement]) -> None:
        """Ranges taken in closed cycles: put them into the history and re-run the filter from the earliest
        one's cycle; drop (and count) those older than the history."""
        first = len(self.history)
        for m in late:
            index = next(
                (i for i, s in enumerate(self.history) if s.start_s < m.time_s <= s.end_s + TIME_EPS_S), None
            )
            if index is None:
                self.late_dropped += 1
                continue
            self.history[index].ranges.append(m)
            self.applied_from.append(m.sender)
            self.late_refiltered += 1
            first = min(first, index)
        if first == len(self.history):
            return
        filt = restore_filter(self.filter, self.history[first].before)
        for step in self.history[first:]:
            step.before = snapshot_filter(filt)
            run_cycle(filt, step, self._range_var_m2, self._depth_var_m2, self._clocked)
        self.filter = filt

    def _close_cycle(self, t0_s: float, t1_s: float, cycle: int) -> None:
        """Dead reckon cycle ``cycle`` and run the filter through it with the ranges taken inside it."""
        u, q_terms = self._dead_reckon(t0_s, t1_s, self.cycle, cycle)
        keep = self.sensors.keeps_history
        if not self.pending and not keep:  # run_cycle without ranges: one prediction with u and Q
            predict_floats = self._predict_floats
            if predict_floats is not None:
                predict_floats(u, q_terms)
            else:
                self.filter.predict(np.array(u), _matrix(q_terms))
            return
        increment, q = np.array(u), _matrix(q_terms)
        due = [d for d in self.pending if self.measurement_time_s(d) <= t1_s + TIME_EPS_S]
        self.pending = [d for d in self.pending if self.measurement_time_s(d) > t1_s + TIME_EPS_S]
        step = CycleStep(t0_s, t1_s, increment, q, snapshot_filter(self.filter) if keep else None)
        step.ranges.extend(self._measurement(d, self.measurement_time_s(d)) for d in due)
        run_cycle(self.filter, step, self._range_var_m2, self._depth_var_m2, self._clocked)
        self.applied_from.extend(m.sender for m in step.ranges)
        if keep:
            self.history = [*self.history, step][-self.sensors.max_lag_cycles :]

    def _dead_reckon(self, t0_s: float, t1_s: float, node0: int, cycle: int) -> tuple[Pair, Matrix2]:
        """Model-A odometry of cycle ``cycle`` (node ``node0`` at ``t0_s`` to node ``cycle`` at ``t1_s``):
        update the DR track, return the filter's increment and its covariance (row by row) as floats
        (debiased where ``sensors.debias_odometry``)."""
        chord = self.motion.water_chord_m(t0_s, t1_s, node0, cycle)
        d_hat, psi_hat = self.odometry.measure(chord, self._odometry_noise[cycle - 1])
        u = dead_reckoning_increment_m(d_hat, psi_hat, xp=math)
        odo = self.odometry
        self.dr_m = (self.dr_m[0] + u[0], self.dr_m[1] + u[1])
        if self.sensors.debias_odometry:
            u_filter = debiased_increment_m(d_hat, psi_hat, odo.heading_std_rad)
            q = debiased_covariance_terms_m2(d_hat, psi_hat, odo.distance_std_m, odo.heading_std_rad)
            return u_filter, q
        q = odometry_covariance_terms_m2(d_hat, psi_hat, odo.distance_std_m, odo.heading_std_rad)
        return u, q

    def _record(self) -> NodeRecord:
        x, cov = self._state()
        return NodeRecord(
            agent=self.name,
            cycle=self.cycle,
            time_s=self.clock_s,
            true_m=self.motion.position_floats(self.clock_s, self.cycle),
            nav_m=x,
            dr_m=self.dr_m,
            covariance_m2=cov,
            ranges_from=tuple(self.applied_from),
            rejected_ranges=rejected_range_count(self.filter),
        )
