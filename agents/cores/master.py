"""The master AUV core: executes its column of the joint plan and pings once per cycle.

No transport code.  By default the broadcast position is the true position (the paper's masters are
references); with dead reckoning on, the master broadcasts its own DR position (Table 1 master noise) and,
in every ping, its covariance Σ Q_k (model A's odometry covariance of each cycle, from the measured
increments); a master at the surface with GPS (``noise.master_gps_std_m``) broadcasts the truth plus one
Gaussian fix error per node (σ per axis, from ``child_rng(seed, "master", name, "gps")``) and σ²·I.
A master drifts with the ocean current (``agents.models.current``): its navigation sees the drift (it
is the truth), unless it dead-reckons, whose odometry measures motion through the water only.

Closed loop (``planner.state_from = "reports"``): instead of executing its column of a fixed plan, the
master keeps a belief of every slave (``agents.planning.belief``), updated by every report that reaches
it, and at every node runs its planner (``fim``, or a trained CE policy whose state is computed from the
believed positions) from that belief and its own navigation position; it executes its own column of the
joint action it decides (``Replanner``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from agents.config import CurrentConfig
from agents.models.current import current_velocity_mps, drift_m, is_still
from agents.models.kinematics import advance_pose, dead_reckoning_increment_m, odometry_covariance_terms_m2
from agents.models.odometry import OdometryModel
from agents.planning.belief import SlaveBelief
from channel.messages import (
    AgentOutput,
    Delivery,
    KinematicState,
    NodeRecord,
    Ping,
    Report,
    Transmission,
)


@dataclass(frozen=True)
class MasterMotion:
    """Motion of one master.

    Attributes:
        start_m: Launch position, metres.
        heading_rad: Initial heading, radians.
        speed_mps: Speed, m/s.
        actions: Action index held over each cycle 0..N-1, shape (N,).
        turn_rates_rps: Turn rate of each cycle, shape (N,), rad/s.
        depth_m: Depth the master holds, metres, positive down (its own depth sensor's reading is taken
            as exact and sent in every ping).
    """

    start_m: tuple[float, float]
    heading_rad: float
    speed_mps: float
    actions: np.ndarray
    turn_rates_rps: np.ndarray
    depth_m: float = 0.0


ODOMETRY = OdometryModel(distance_std_m=0.0, heading_std_rad=0.0)
"""The masters' model-A odometry (a master fuses no covariance, so its σ are not needed here)."""


@dataclass(frozen=True)
class MasterNavigation:
    """How the master knows its own position.

    Attributes:
        dead_reckon: Broadcast a dead-reckoned position instead of the truth.
        odometry_noise: Shape (N, 2): distance (m) and heading (rad) noise of cycles 1..N.
        distance_std_m: σ of the distance noise (the DR covariance), metres.
        heading_std_rad: σ of the heading noise (the DR covariance), radians.
        gps_noise_m: Shape (N+1, 2): the GPS fix error at nodes 0..N, metres; ``None``: no GPS.
        gps_std_m: σ of the GPS fix per axis, metres (its broadcast covariance σ²·I).
    """

    dead_reckon: bool = False
    odometry_noise: np.ndarray | None = None
    distance_std_m: float = 0.0
    heading_std_rad: float = 0.0
    gps_noise_m: np.ndarray | None = None
    gps_std_m: float = 0.0


class BeliefPlanner(Protocol):
    """A planner that decides one joint action from a belief of the slaves (``fim``, a trained policy)."""

    def prepare(self, problem: Any) -> Any:
        """The mission data every decision of ``problem`` shares."""
        ...

    def decide_from_belief(
        self,
        mission: Any,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        offsets_m: np.ndarray,
        information: Any,
    ) -> np.ndarray:
        """The joint action (M,) at node ``step``."""
        ...


@dataclass
class Replanner:
    """A master's online planning from its belief of the slaves.

    The other masters' poses are predicted from the joint actions this master decided (they run the same
    planner on what reaches them), moved by this master's own navigation offset from its prediction (the
    current drifts every vehicle alike).

    Attributes:
        planner: The planner (``fim``, or ``agents.planning.belief.PolicyFromBelief``).
        mission: The planner's mission data (its ``prepare``).
        belief: The belief of every slave.
        index: This master's column of the joint action.
        speeds_mps: Every master's speed, shape (M,).
        actions_rps: Turn rate of each action, shape (A,).
        dt_s: Cycle length, seconds.
        x_m, y_m, heading_rad: Every master's predicted pose at the current node, shape (M,).
        decisions: The joint action decided at every node so far, each shape (M,).
    """

    planner: BeliefPlanner
    mission: Any
    belief: SlaveBelief
    index: int
    speeds_mps: np.ndarray
    actions_rps: np.ndarray
    dt_s: float
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    decisions: list[np.ndarray] = field(default_factory=list)

    def decide(self, step: int, nav_m: tuple[float, float]) -> int:
        """Plan the joint action at node ``step`` from the belief and this master's ``nav_m``; return this
        master's action and predict every master's pose at the next node."""
        shift_x, shift_y = nav_m[0] - self.x_m[self.index], nav_m[1] - self.y_m[self.index]
        x, y = self.x_m + shift_x, self.y_m + shift_y
        x[self.index], y[self.index] = nav_m[0], nav_m[1]
        self.belief.masters_at(step, np.column_stack([x, y]))
        joint = self.planner.decide_from_belief(
            self.mission, step, x, y, self.heading_rad, self.belief.offsets_m(), self.belief.information(step)
        )
        self.decisions.append(np.asarray(joint))
        self.x_m, self.y_m, self.heading_rad = advance_pose(
            self.x_m, self.y_m, self.heading_rad, self.speeds_mps, self.actions_rps[joint], self.dt_s
        )
        return int(joint[self.index])


class MasterCore:
    """One master AUV."""

    role = "master"

    def __init__(
        self,
        name: str,
        motion: MasterMotion,
        dt_s: float,
        transmit_offset_s: float = 0.0,
        navigation: MasterNavigation | None = None,
        current: CurrentConfig | None = None,
        replanner: Replanner | None = None,
    ) -> None:
        self.name, self.motion, self.dt_s, self.transmit_offset_s = name, motion, dt_s, transmit_offset_s
        self.navigation = navigation or MasterNavigation()
        self.current = current or CurrentConfig()
        self.still = is_still(self.current)
        self.replanner = replanner
        self.actions: list[int] = np.asarray(motion.actions, dtype=np.int64).tolist()  # Python ints and floats:
        self.turn_rates_rps: list[float] = np.asarray(motion.turn_rates_rps, dtype=float).tolist()  # no scalars
        self.reports_received = 0
        self.x_m, self.y_m = motion.start_m
        self.heading_rad = motion.heading_rad
        self.nav_m: tuple[float, float] = (float(motion.start_m[0]), float(motion.start_m[1]))
        self.nav_covariance_m2: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        gps = self.navigation.gps_noise_m
        self._gps_m: list[list[float]] | None = None if gps is None else np.asarray(gps, dtype=float).tolist()
        if self._gps_m is not None:
            self._gps_fix(0)
        self.clock_s, self.cycle = 0.0, 0
        self.received = 0

    @property
    def steps(self) -> int:
        """Number of cycles in the plan."""
        return len(self.motion.actions)

    def tick(self, time_s: float, cycle: int) -> AgentOutput:
        """Move through cycle ``cycle - 1`` to node ``cycle``, record it, and ping (cycles ≥ 1)."""
        if cycle > 0:
            self._move(cycle, time_s)
        self.clock_s, self.cycle = time_s, cycle
        if self.replanner is not None and cycle < self.steps:
            action = self.replanner.decide(cycle, self.nav_m)
            self.actions[cycle] = action
            self.turn_rates_rps[cycle] = float(self.replanner.actions_rps[action])
        tx = (self._ping(),) if cycle > 0 else ()
        return AgentOutput(state=self.true_state(), transmissions=tx, records=(self._record(),))

    def deliver(self, delivery: Delivery) -> AgentOutput:
        """Masters take no ranges; a slave's report updates the belief (when replanning); count them."""
        self.received += 1
        message = delivery.ping
        if isinstance(message, Report):
            self.reports_received += 1
            if self.replanner is not None and message.sender in self.replanner.belief.names:
                self.replanner.belief.report(
                    message.sender, message.cycle, message.position_m, message.covariance_m2
                )
        return AgentOutput()

    def finish(self) -> AgentOutput:
        """Nothing left to record."""
        return AgentOutput()

    def turn_rate_now_rps(self) -> float:
        """Turn rate held over the cycle that starts now (0 after the last cycle)."""
        return self.turn_rates_rps[self.cycle] if self.cycle < self.steps else 0.0

    def true_state(self) -> KinematicState:
        """True kinematics now."""
        v = self.motion.speed_mps
        h = self.heading_rad
        velocity = (v * math.cos(h), v * math.sin(h))
        if not self.still:
            cx, cy = current_velocity_mps(self.current, self.clock_s, (self.x_m, self.y_m))
            velocity = (velocity[0] + cx, velocity[1] + cy)
        return KinematicState(self.clock_s, (self.x_m, self.y_m), velocity, self.motion.depth_m)

    def _move(self, cycle: int, time_s: float) -> None:
        """Move through cycle ``cycle - 1`` (ending at ``time_s``): turn and run through the water, drift."""
        omega = self.turn_rate_of_rps(cycle - 1)
        x0, y0, h0 = self.x_m, self.y_m, self.heading_rad
        self.x_m, self.y_m, self.heading_rad = advance_pose(
            x0, y0, h0, self.motion.speed_mps, omega, self.dt_s, xp=math
        )
        chord = (self.x_m - x0, self.y_m - y0)  # through the water
        if not self.still:
            dx, dy = drift_m(self.current, self.clock_s, time_s, (x0, y0))
            self.x_m, self.y_m = self.x_m + dx, self.y_m + dy
        if self.navigation.dead_reckon and self.navigation.odometry_noise is not None:
            d_hat, psi_hat = ODOMETRY.measure(chord, self.navigation.odometry_noise[cycle - 1])
            u0, u1 = dead_reckoning_increment_m(d_hat, psi_hat, xp=math)  # ODOMETRY.increment_m on floats
            self.nav_m = (self.nav_m[0] + u0, self.nav_m[1] + u1)
            nav = self.navigation
            if nav.distance_std_m > 0.0 or nav.heading_std_rad > 0.0:
                q = odometry_covariance_terms_m2(d_hat, psi_hat, nav.distance_std_m, nav.heading_std_rad)
                self.nav_covariance_m2 = (
                    self.nav_covariance_m2[0] + q[0],
                    self.nav_covariance_m2[1] + q[1],
                    self.nav_covariance_m2[2] + q[2],
                    self.nav_covariance_m2[3] + q[3],
                )
        elif self._gps_m is not None:
            self._gps_fix(cycle)
        else:
            self.nav_m = (float(self.x_m), float(self.y_m))

    def _gps_fix(self, node: int) -> None:
        """The GPS fix at node ``node``: the truth plus that node's fix error, with covariance σ²·I."""
        assert self._gps_m is not None
        ex, ey = self._gps_m[node]
        self.nav_m = (float(self.x_m) + ex, float(self.y_m) + ey)
        var_m2 = self.navigation.gps_std_m**2
        self.nav_covariance_m2 = (var_m2, 0.0, 0.0, var_m2)

    def turn_rate_of_rps(self, cycle: int) -> float:
        """Turn rate held over cycle ``cycle`` (the plan's, or the one decided online)."""
        return self.turn_rates_rps[cycle]

    def _ping(self) -> Transmission:
        """Ping at ``t_k + transmit_offset_s`` with the true and the navigation position at that instant."""
        tau = self.transmit_offset_s
        omega = self.turn_rate_now_rps()
        x, y, _ = advance_pose(
            self.x_m, self.y_m, self.heading_rad, self.motion.speed_mps, omega, tau, xp=math
        )
        nav = (self.nav_m[0] + x - self.x_m, self.nav_m[1] + y - self.y_m)
        if not self.still:
            dx, dy = drift_m(self.current, self.clock_s, self.clock_s + tau, (self.x_m, self.y_m))
            x, y = x + dx, y + dy
            if not self.navigation.dead_reckon:
                nav = (nav[0] + dx, nav[1] + dy)
        depth_m = self.motion.depth_m
        ping = Ping(
            sender=self.name,
            cycle=self.cycle,
            position_m=nav,
            transmit_time_s=self.clock_s + tau,
            depth_m=depth_m,
            covariance_m2=self.nav_covariance_m2,
        )
        return Transmission(ping=ping, true_position_m=(float(x), float(y)), true_depth_m=depth_m)

    def _record(self) -> NodeRecord:
        action = self.actions[self.cycle] if self.cycle < self.steps else -1
        return NodeRecord(
            agent=self.name,
            cycle=self.cycle,
            time_s=self.clock_s,
            true_m=(self.x_m, self.y_m),
            nav_m=self.nav_m,
            dr_m=self.nav_m,
            action=action,
        )
