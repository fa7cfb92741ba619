"""The ``acoustic`` channel: propagation delay, packet loss, half-duplex and collisions, in SimPy.

Each transmission is a SimPy process.  At its transmit time it marks the sender busy for one packet
duration and, for every other node (in name order), solves the arrival time with the receiver moving
(``channel.acoustic.physics``; along the slant path between the two depths, at the harmonic-mean
sound speed of ``channel.acoustic.sound_speed``) and starts a reception process.  A reception occupies its receiver from the first
arrival of the packet to its end; at the end the outcome is decided, in this order:

1. ``half-duplex``: the receiver transmitted during the reception (if ``half_duplex``);
2. ``collision``: another packet's reception overlapped it at the same receiver (if ``collisions``;
   every arriving packet interferes, whether or not it would have been decoded);
3. ``loss``: the loss model (one uniform draw per link and ping from ``child_rng(seed, "channel",
   "loss", sender, receiver)``, so raising a loss probability loses a superset of the pings), and for a
   slave's report also ``loss.report_probability`` (one more uniform per link and report from
   ``child_rng(seed, "channel", "report-loss", sender, receiver)``: lost if it is below the probability);

and a decoded packet is handed to the receiver ``processing_delay_s`` later.  With
``range_noise.kind = "snr"`` the modem also mistimes the first arrival: by σ_r / c times one standard
normal per link and packet (``child_rng(seed, "channel", "range-noise", sender, receiver)``, drawn at
transmit time for every packet, lost or not), σ_r the link budget's range noise over the packet's path
(``channel.acoustic.link_noise.range_std_m``).  The modem measures the
time of flight from the transmit stamp to the first arrival of the packet, on its own clock: a clock
offset per agent biases it by (receiver offset − sender offset), and a clock drift per agent by what
each clock has drifted since the start (``channel.acoustic.config.measured_time_of_flight_s``).
Simultaneous events run in the order they were created (SimPy's event counter), which the name order
above fixes, so a seed gives one trace.
"""

from __future__ import annotations

from collections.abc import Generator, Mapping
from dataclasses import dataclass
from typing import Any

import simpy

from channel.acoustic.config import ChannelConfig, measured_time_of_flight_s, packet_duration_s
from channel.acoustic.ideal import DeliverFn
from channel.acoustic.link_noise import channel_budget, range_std_m
from channel.acoustic.physics import (
    ebn0_db,
    extrapolate_depth_m,
    extrapolate_position_m,
    logistic_range_success_probability,
    moving_receiver_travel_time_s,
    packet_success_probability,
    snr_db,
    transmission_loss_db,
)
from channel.acoustic.sound_speed import SoundSpeedProfile, constant_profile
from channel.messages import Delivery, DeliveryLogEntry, KinematicState, Report, Transmission
from common.seeding import child_rng


@dataclass(frozen=True)
class Reception:
    """One packet meeting one receiver.

    Attributes:
        tx: The transmission.
        receiver: Receiving node.
        start_s: First arrival of the packet at the receiver, seconds.
        end_s: Last arrival (start + packet duration), seconds.
        path_m: Distance the sound travelled (c · travel time), metres.
        model_lost: Whether the loss model (or, for a report, the report loss) drops it (drawn at
            transmit time).
        timing_error_s: The modem's error timing the first arrival (``range_noise.kind = "snr"``), s.
    """

    tx: Transmission
    receiver: str
    start_s: float
    end_s: float
    path_m: float
    model_lost: bool
    timing_error_s: float = 0.0


def success_probability(config: ChannelConfig, path_m: float) -> float:
    """Probability that the loss model delivers a packet over ``path_m`` metres of sound path."""
    loss = config.loss
    if loss.model == "none":
        return 1.0
    if loss.model == "bernoulli":
        return 1.0 - loss.probability
    if loss.model == "range":
        return logistic_range_success_probability(path_m, loss.half_range_m, loss.width_m)
    modem = config.modem
    tl_db = transmission_loss_db(path_m, modem.frequency_khz, modem.spreading_factor)
    snr = snr_db(modem.source_level_db, tl_db, modem.noise_level_db, modem.bandwidth_hz)
    return packet_success_probability(
        ebn0_db(snr, modem.bandwidth_hz, modem.bit_rate_bps), modem.packet_bits, loss.fading
    )


class AcousticChannel:
    """The SimPy acoustic channel (``channel.kind = "acoustic"``); see the module docstring.

    Attributes:
        log: The delivery trace, one entry per ping and receiver, in decision order.
    """

    def __init__(self, config: ChannelConfig, seed: int, profile: SoundSpeedProfile | None = None) -> None:
        self.config, self.seed = config, seed
        self.profile = profile if profile is not None else constant_profile(config.sound_speed_mps)
        self.duration_s = packet_duration_s(config)
        self.log: list[DeliveryLogEntry] = []
        self._env: simpy.Environment | None = None
        self._deliver: DeliverFn | None = None
        self._loss_rngs: dict[tuple[str, str], Any] = {}
        self._report_loss_rngs: dict[tuple[str, str], Any] = {}
        self._timing_rngs: dict[tuple[str, str], Any] = {}
        self._budget = channel_budget(config) if config.range_noise.kind == "snr" else None
        self._receptions: dict[str, list[Reception]] = {}
        self._transmitting: dict[str, list[tuple[float, float]]] = {}

    def bind(self, env: simpy.Environment, deliver: DeliverFn) -> None:
        """Attach to the kernel and the delivery callback."""
        self._env, self._deliver = env, deliver

    def transmit(self, tx: Transmission, states: Mapping[str, KinematicState]) -> None:
        """Start the process that sends ``tx`` at its transmit time to every other node."""
        assert self._env is not None, "bind() the channel first"
        if tx.ping.transmit_time_s < self._env.now:
            raise ValueError(f"{tx.ping.sender}: transmit time {tx.ping.transmit_time_s} s is in the past")
        self._env.process(self._transmission(tx, dict(states)))

    def _transmission(self, tx: Transmission, states: dict[str, KinematicState]) -> Generator[Any, Any, None]:
        env = self._env
        assert env is not None
        yield env.timeout(tx.ping.transmit_time_s - env.now)
        t_s = tx.ping.transmit_time_s
        self._prune(t_s)
        self._transmitting.setdefault(tx.ping.sender, []).append((t_s, t_s + self.duration_s))
        for receiver in sorted(states):
            if receiver != tx.ping.sender:
                reception = self._reception_of(tx, receiver, states[receiver])
                self._receptions.setdefault(receiver, []).append(reception)
                env.process(self._receive(reception))

    def _reception_of(self, tx: Transmission, receiver: str, state: KinematicState) -> Reception:
        t_s = tx.ping.transmit_time_s
        rx_m, rx_depth_m = extrapolate_position_m(state, t_s), extrapolate_depth_m(state, t_s)
        c = self.profile.harmonic_mean_mps(tx.true_depth_m, rx_depth_m)  # along the straight ray
        dz_m, vz = rx_depth_m - tx.true_depth_m, state.depth_rate_mps
        tau_s = moving_receiver_travel_time_s(tx.true_position_m, rx_m, state.velocity_mps, c, dz_m, vz)
        path_m = c * tau_s
        u = float(self._loss_rng(tx.ping.sender, receiver).random())
        lost = u >= success_probability(self.config, path_m)
        if isinstance(tx.ping, Report) and self.config.loss.report_probability > 0.0:
            lost = self._report_lost(tx.ping.sender, receiver) or lost  # drawn for every report and link
        start_s = t_s + tau_s
        timing_s = 0.0 if self._budget is None else self._timing_error_s(tx.ping.sender, receiver, path_m)
        return Reception(tx, receiver, start_s, start_s + self.duration_s, path_m, lost, timing_s)

    def _timing_error_s(self, sender: str, receiver: str, path_m: float) -> float:
        """One draw of the modem's arrival-time error on the link ``sender`` → ``receiver``, seconds."""
        assert self._budget is not None
        key = (sender, receiver)
        if key not in self._timing_rngs:
            self._timing_rngs[key] = child_rng(self.seed, "channel", "range-noise", sender, receiver)
        z = float(self._timing_rngs[key].standard_normal())
        return z * range_std_m(self._budget, path_m) / self._budget.sound_speed_mps

    def _loss_rng(self, sender: str, receiver: str) -> Any:
        key = (sender, receiver)
        if key not in self._loss_rngs:
            self._loss_rngs[key] = child_rng(self.seed, "channel", "loss", sender, receiver)
        return self._loss_rngs[key]

    def _report_lost(self, sender: str, receiver: str) -> bool:
        """One draw of the report loss on the link ``sender`` → ``receiver``."""
        key = (sender, receiver)
        if key not in self._report_loss_rngs:
            self._report_loss_rngs[key] = child_rng(self.seed, "channel", "report-loss", sender, receiver)
        return float(self._report_loss_rngs[key].random()) < self.config.loss.report_probability

    def _receive(self, rec: Reception) -> Generator[Any, Any, None]:
        env = self._env
        assert env is not None and self._deliver is not None
        yield env.timeout(rec.end_s - env.now)
        outcome = self._outcome(rec)
        handover_s = rec.end_s + self.config.processing_delay_s
        ping = rec.tx.ping
        self.log.append(
            DeliveryLogEntry(ping.sender, rec.receiver, ping.cycle, ping.transmit_time_s, handover_s, outcome)
        )
        if outcome != "delivered":
            return
        tof_s = measured_time_of_flight_s(
            self.config, ping.sender, rec.receiver, ping.transmit_time_s, rec.start_s
        )
        if self._budget is not None:
            tof_s = tof_s + rec.timing_error_s
        delivery = Delivery(ping=ping, arrival_time_s=handover_s, time_of_flight_s=tof_s)
        if handover_s > env.now:
            yield env.timeout(handover_s - env.now)
        self._deliver(rec.receiver, delivery)

    def _outcome(self, rec: Reception) -> str:
        if self.config.half_duplex and any(
            a < rec.end_s and rec.start_s < b for a, b in self._transmitting.get(rec.receiver, [])
        ):
            return "half-duplex"
        if self.config.collisions and any(
            other is not rec and other.start_s < rec.end_s and rec.start_s < other.end_s
            for other in self._receptions.get(rec.receiver, [])
        ):
            return "collision"
        return "loss" if rec.model_lost else "delivered"

    def _prune(self, now_s: float) -> None:
        """Forget receptions and transmissions that ended long enough ago to overlap nothing new."""
        horizon_s = now_s - 2.0 * self.duration_s
        for name, recs in self._receptions.items():
            self._receptions[name] = [r for r in recs if r.end_s >= horizon_s]
        for name, spans in self._transmitting.items():
            self._transmitting[name] = [s for s in spans if s[1] >= horizon_s]
