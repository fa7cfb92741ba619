"""Every typed message cenav passes between agents, channel and coordinator, in one module.

The same structs serve the in-process driver and the Zenoh wire (msgspec, never pickle).  ``Ping`` is
what an acoustic modem carries; everything else is simulation plumbing that a real vehicle would not
send acoustically (true kinematics for the channel's physics, trace records for evaluation).
"""

from __future__ import annotations

import msgspec

Vec2 = tuple[float, float]

WIRE_VERSION = 1


class Ping(msgspec.Struct, frozen=True, tag="ping", omit_defaults=True):
    """Acoustic payload of a master: what a real modem gives the receiver.

    Attributes:
        sender: Name of the transmitting master.
        cycle: Acoustic cycle index k (1..N) the ping belongs to.
        position_m: The sender's own navigation position at transmit time, metres (x east, y north).
        transmit_time_s: Simulated transmit time stamped by the sender, seconds.
        depth_m: The sender's depth at transmit time, metres, positive down (0, the surface, is left out
            of the encoding, so a surface ping encodes as it did before depths existed).
        covariance_m2: Row-major 2x2 covariance of ``position_m`` (xx, xy, yx, yy), m²: the sender's own
            navigation uncertainty (GPS at the surface, dead reckoning submerged); zeros, a master that
            knows where it is, are left out of the encoding.
    """

    sender: str
    cycle: int
    position_m: Vec2
    transmit_time_s: float
    depth_m: float = 0.0
    covariance_m2: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


class Report(msgspec.Struct, frozen=True, tag="report"):
    """Acoustic payload of a slave: its own navigation estimate, broadcast in its report slot.

    Attributes:
        sender: Name of the reporting slave.
        cycle: Node index k of the estimate (the report is sent in cycle k's report slot).
        position_m: The slave's estimate at node k, metres.
        covariance_m2: Row-major 2x2 covariance of ``position_m`` (xx, xy, yx, yy), m².
        estimate_time_s: Time of the estimate (node time k·Δt), seconds.
        transmit_time_s: Simulated transmit time stamped by the sender, seconds.
    """

    sender: str
    cycle: int
    position_m: Vec2
    covariance_m2: tuple[float, float, float, float]
    estimate_time_s: float
    transmit_time_s: float


Message = Ping | Report
"""What a modem carries: a master's ping or a slave's report (tagged on the wire)."""


class KinematicState(msgspec.Struct, frozen=True, omit_defaults=True):
    """True kinematics of one vehicle at ``time_s``: the channel's physics input, never seen by receivers.

    Attributes:
        time_s: Time of the state, seconds.
        position_m: True (horizontal) position, metres.
        velocity_mps: True horizontal velocity, m/s (used to extrapolate the position within a cycle).
        depth_m: True depth, metres, positive down (0 is left out of the encoding).
        depth_rate_mps: True vertical speed, m/s, positive descending (extrapolates the depth within a
            cycle; 0 is left out of the encoding).
    """

    time_s: float
    position_m: Vec2
    velocity_mps: Vec2
    depth_m: float = 0.0
    depth_rate_mps: float = 0.0


class Transmission(msgspec.Struct, frozen=True, omit_defaults=True):
    """A message (ping or report) handed to the channel with the sender's true position at transmit time
    (``true_depth_m``: its true depth, metres, positive down; 0 is left out of the encoding)."""

    ping: Message
    true_position_m: Vec2
    true_depth_m: float = 0.0


class Delivery(msgspec.Struct, frozen=True):
    """A message as it reaches one receiver.

    Attributes:
        ping: The payload (a master's ``Ping`` or a slave's ``Report``).
        arrival_time_s: Simulated time the receiver is handed the message, seconds (``acoustic``: after
            the whole packet and the processing delay).
        time_of_flight_s: One-way time of flight the receiver's modem measures: from the transmit stamp
            to the first arrival of the packet, on the receiver's clock (so off by the clock offsets;
            without the hand-over delay), seconds.
    """

    ping: Message
    arrival_time_s: float
    time_of_flight_s: float


class NodeRecord(msgspec.Struct, frozen=True):
    """What one agent knew at node ``cycle``: its trace row.

    Attributes:
        agent: Agent name.
        cycle: Node index k (0..N).
        time_s: Node time k·Δt, seconds.
        true_m: True position, metres.
        nav_m: The agent's navigation estimate (EKF for slaves, broadcast position for masters), metres.
        dr_m: Pure dead-reckoning position, metres.
        covariance_m2: Row-major 2x2 covariance of ``nav_m`` (xx, xy, yx, yy), m²; zeros where none.
        ranges_from: Senders whose ranges were applied between node ``cycle - 1`` and this node.
        action: Index of the action a master chose at this node (-1 for slaves and the last node).
        rejected_ranges: Ranges the slave's innovation gate rejected up to this node (0 for masters and
            for filters without a gate); last, with a default, so that records without it still decode.
    """

    agent: str
    cycle: int
    time_s: float
    true_m: Vec2
    nav_m: Vec2
    dr_m: Vec2
    covariance_m2: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    ranges_from: tuple[str, ...] = ()
    action: int = -1
    rejected_ranges: int = 0


class AgentOutput(msgspec.Struct, frozen=True):
    """Everything an agent core emits in answer to one tick, delivery or finish call.

    Attributes:
        state: True kinematics after a tick (``None`` for deliveries).
        transmissions: Pings the agent sends now.
        records: Trace rows completed by this call.
    """

    state: KinematicState | None = None
    transmissions: tuple[Transmission, ...] = ()
    records: tuple[NodeRecord, ...] = ()


class DeliveryLogEntry(msgspec.Struct, frozen=True):
    """One row of the channel's delivery trace: a ping meeting one receiver, delivered or lost.

    Attributes:
        sender: Transmitting agent.
        receiver: Receiving agent.
        cycle: Acoustic cycle of the ping.
        transmit_time_s: Transmit time, seconds.
        arrival_time_s: Arrival time at the receiver, seconds.
        outcome: ``"delivered"`` or why it was lost (``"loss"``, ``"collision"``, ``"half-duplex"``,
            ``"late"``).
    """

    sender: str
    receiver: str
    cycle: int
    transmit_time_s: float
    arrival_time_s: float
    outcome: str
