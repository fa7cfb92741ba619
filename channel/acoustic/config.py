"""Frozen, validated configuration of the acoustic channel (the scenario's ``[channel]`` table).

Field-level limits (positive sound speed, probabilities in [0, 1], ...) are checked by msgspec when a
scenario loads; ``check_channel`` adds the checks that need the rest of the scenario (the TDMA schedule
against the masters and the cycle length, clock offsets against the agent names).  Every parameter is
documented with its unit and default in ``docs/channel.md``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Annotated, Literal

import msgspec

from channel.acoustic.link_noise import RangeNoiseConfig
from channel.acoustic.presets import PRESETS
from common.errors import BadInput

#: Largest value a bounded field takes (so inf is rejected; no setting here is that large).
MAX_VALUE = 1e9
Positive = Annotated[float, msgspec.Meta(gt=0.0, le=MAX_VALUE)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0, le=MAX_VALUE)]
Probability = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Decibel = Annotated[float, msgspec.Meta(ge=-400.0, le=400.0)]
ClockOffset = Annotated[float, msgspec.Meta(ge=-3600.0, le=3600.0)]
ClockDrift = Annotated[float, msgspec.Meta(ge=-1000.0, le=1000.0)]
PresetName = Literal["none", "whoi-micromodem-psk", "nm3", "evologics-s2c-18-34"]
UNSET = math.nan  # a modem key left out: the preset fills it
PRESET_KEYS = ("frequency_khz", "source_level_db", "bandwidth_hz", "bit_rate_bps", "packet_bits")

_STRUCT = {"frozen": True, "kw_only": True, "forbid_unknown_fields": True}


class LossConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """Packet loss model (``[channel.loss]``); only the ``acoustic`` channel loses packets.

    Attributes:
        model: ``"none"`` (nothing lost), ``"bernoulli"`` (each delivery lost with ``probability``),
            ``"range"`` (delivery probability 1 / (1 + exp((r − half_range_m) / width_m)) of the path
            length r) or ``"snr"`` (BPSK packet errors at the SNR of the link budget in ``[channel.modem]``).
        probability: Loss probability of the ``bernoulli`` model, in [0, 1].
        half_range_m: ``range`` model: path length at which half the packets are lost, metres.
        width_m: ``range`` model: how gradually delivery falls off around ``half_range_m``, metres.
        fading: ``snr`` model: ``"none"`` (white Gaussian noise only) or ``"rayleigh"`` (one Rayleigh fade
            per packet).
        report_probability: Loss probability of a slave's report on top of the loss model (whatever the
            model, ``"none"`` included), in [0, 1]; pings are not affected.  One uniform draw per link and
            report from ``child_rng(seed, "channel", "report-loss", sender, receiver)``, so the loss
            model's draws are unchanged and a higher value loses a superset of the reports.
    """

    model: Literal["none", "bernoulli", "range", "snr"] = "none"
    probability: Probability = 0.0
    half_range_m: Positive = 3000.0
    width_m: Positive = 300.0
    fading: Literal["none", "rayleigh"] = "none"
    report_probability: Probability = 0.0


class ModemConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """Acoustic modem and link budget (``[channel.modem]``).

    ``preset`` names a modem (``channel.acoustic.presets``); it fills the carrier, band, bit rate, packet
    length, source level (and ``channel.tdma.slot_s``) that the table leaves out, and a key written in the
    table overrides it.  Without a preset the left-out keys take cenav's generic values (preset ``none``).

    Attributes:
        preset: ``"none"``, ``"whoi-micromodem-psk"``, ``"nm3"`` or ``"evologics-s2c-18-34"``.
        frequency_khz: Carrier frequency (for Thorp absorption), kHz.
        source_level_db: Source level, dB re 1 µPa at 1 m.
        noise_level_db: Ambient noise spectral level, dB re 1 µPa²/Hz.
        bandwidth_hz: Receiver bandwidth, Hz.
        bit_rate_bps: Bit rate of the BPSK packet, bit/s (Eb/N0 = SNR·bandwidth/bit rate).
        packet_bits: Length of one ping packet, bits; its duration is packet_bits / bit_rate_bps.
        spreading_factor: Geometric spreading k in TL = k·10·log₁₀ r (1 cylindrical, 2 spherical).
    """

    preset: PresetName = "none"
    frequency_khz: Annotated[float, msgspec.Meta(gt=0.0, le=1000.0)] = UNSET
    source_level_db: Decibel = UNSET
    noise_level_db: Decibel = 50.0
    bandwidth_hz: Positive = UNSET
    bit_rate_bps: Positive = UNSET
    packet_bits: Annotated[int, msgspec.Meta(ge=1, le=10**9)] = 0  # 0: left out (the preset fills it)
    spreading_factor: Annotated[float, msgspec.Meta(ge=0.0, le=4.0)] = 1.5

    def __post_init__(self) -> None:
        """Fill the keys left out from the preset."""
        preset = PRESETS[self.preset]
        for key in PRESET_KEYS:
            value = getattr(self, key)
            if (key == "packet_bits" and value == 0) or (key != "packet_bits" and math.isnan(value)):
                msgspec.structs.force_setattr(self, key, getattr(preset, key))


class TdmaConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """Time-division schedule of the masters' pings within each cycle (``[channel.tdma]``).

    A slot holds one packet and its propagation: a packet sent at the start of a slot reaches every
    receiver within (slot_s − packet duration)·c metres before the slot ends.  Slots repeat every cycle,
    so a slot may run past the next node as long as it does not overlap the first slot of that cycle.

    Attributes:
        enabled: Give each master its own slot; off, every master pings at the start of the cycle.
        slot_s: Length of each slot, seconds (at least one packet); left out, the modem preset's (1.5 s
            without a preset).
        align: Where the default slots sit: ``"end"`` (back to back, the last one ending
            ``processing_delay_s`` before a node, modulo the cycle, so every packet of the slots is handed
            over by a node and ranges are fresh when the slaves' estimates are recorded) or ``"start"``
            (back to back from the node time).
        offsets_s: Explicit start of each master's slot after the node time, seconds, in master order,
            each within [0, mission.dt) (overrides ``align``); empty: the ``align`` layout.
    """

    enabled: bool = True
    slot_s: Positive = UNSET
    align: Literal["end", "start"] = "end"
    offsets_s: list[NonNegative] = msgspec.field(default_factory=list)


class ChannelConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """Acoustic channel (``[channel]``).

    Attributes:
        kind: ``"ideal"`` (every ping delivered at its transmit time, with the geometric time of flight,
            never lost: the paper's assumption) or ``"acoustic"`` (the SimPy channel with propagation delay,
            loss, half-duplex, collisions and TDMA).
        sound_speed_mps: Speed of sound in water, m/s.
        processing_delay_s: Fixed modem delay from the end of a packet's reception to its hand-over to
            the vehicle, seconds (``acoustic`` only).
        half_duplex: A node cannot receive while it transmits (``acoustic`` only).
        collisions: Packets whose receptions overlap at one receiver are all lost (``acoustic`` only).
        clock_offsets_s: Modem clock offset per agent name, seconds (missing agents: 0); a receiver's
            measured time of flight is off by its offset minus the sender's.
        clock_drift_ppm: Modem clock drift per agent name, parts per million (missing agents: 0): an
            agent's clock reads t + offset + drift·10⁻⁶·t at true time t (``clock_reading_s``), so one-way
            travel times carry the clocks' drift since the start.
        loss: Packet loss model.
        modem: Modem and link budget.
        tdma: The masters' transmit slots.
        range_noise: How each range's noise is drawn (``channel.acoustic.link_noise``): a fixed σ, or σ from
            the SNR of its path (``acoustic`` only).
    """

    kind: Literal["ideal", "acoustic"] = "ideal"
    sound_speed_mps: Annotated[float, msgspec.Meta(gt=0.0, le=1e5)] = 1500.0
    processing_delay_s: NonNegative = 0.0
    half_duplex: bool = True
    collisions: bool = True
    clock_offsets_s: dict[str, ClockOffset] = msgspec.field(default_factory=dict)
    clock_drift_ppm: dict[str, ClockDrift] = msgspec.field(default_factory=dict)
    loss: LossConfig = msgspec.field(default_factory=LossConfig)
    modem: ModemConfig = msgspec.field(default_factory=ModemConfig)
    tdma: TdmaConfig = msgspec.field(default_factory=TdmaConfig)
    range_noise: RangeNoiseConfig = msgspec.field(default_factory=RangeNoiseConfig)

    def __post_init__(self) -> None:
        """A TDMA slot left out takes the modem preset's.

        A preset named over a table whose preset keys all hold cenav's generic values (the slot
        included) takes the preset's values: that is what ``--set channel.modem.preset=...`` on a
        scenario without a preset produces, since the scenario's every key was written out.
        """
        preset = PRESETS[self.modem.preset]
        if self.modem.preset != "none" and _all_generic(self.modem, self.tdma.slot_s):
            filled = {key: getattr(preset, key) for key in PRESET_KEYS}
            msgspec.structs.force_setattr(self, "modem", msgspec.structs.replace(self.modem, **filled))
            msgspec.structs.force_setattr(
                self, "tdma", msgspec.structs.replace(self.tdma, slot_s=preset.slot_s)
            )
        elif math.isnan(self.tdma.slot_s):
            msgspec.structs.force_setattr(
                self, "tdma", msgspec.structs.replace(self.tdma, slot_s=preset.slot_s)
            )


def _all_generic(modem: ModemConfig, slot_s: float) -> bool:
    """Whether every key a preset fills holds the generic value (preset ``none``)."""
    generic = PRESETS["none"]
    return slot_s == generic.slot_s and all(getattr(modem, k) == getattr(generic, k) for k in PRESET_KEYS)


def clock_reading_s(config: ChannelConfig, agent: str, true_time_s: float) -> float:
    """What ``agent``'s modem clock reads at true time t: t + offset + drift·10⁻⁶·t, seconds."""
    drift = config.clock_drift_ppm.get(agent, 0.0) * 1e-6
    return true_time_s + config.clock_offsets_s.get(agent, 0.0) + drift * true_time_s


def measured_time_of_flight_s(
    config: ChannelConfig, sender: str, receiver: str, transmit_s: float, arrival_s: float
) -> float:
    """The one-way travel time a receiver measures: its clock at the first arrival minus the sender's
    transmit stamp, seconds.

    τ̂ = (t_a − t_s) + (o_r − o_s) + 10⁻⁶·(d_r·t_a − d_s·t_s) with offsets o and drifts d of receiver and
    sender (``clock_reading_s`` of both, in this order, so that without drift it is the offset model bit for
    bit).
    """
    offsets, drifts = config.clock_offsets_s, config.clock_drift_ppm
    drift_s = 1e-6 * (drifts.get(receiver, 0.0) * arrival_s - drifts.get(sender, 0.0) * transmit_s)
    return arrival_s - transmit_s + offsets.get(receiver, 0.0) - offsets.get(sender, 0.0) + drift_s


def packet_duration_s(config: ChannelConfig) -> float:
    """Time one ping packet occupies a receiver, seconds: packet_bits / bit_rate_bps."""
    return config.modem.packet_bits / config.modem.bit_rate_bps


def slot_offsets_s(config: ChannelConfig, master_count: int, dt_s: float) -> list[float]:
    """The start of every master's TDMA slot after the node time, seconds (zeros without TDMA).

    The ``ideal`` channel has no slots: every master pings at the node time, as in the paper.
    """
    tdma = config.tdma
    if config.kind == "ideal" or not tdma.enabled:
        return [0.0] * master_count
    if tdma.offsets_s:
        return [float(v) for v in tdma.offsets_s[:master_count]]
    if tdma.align == "start":
        return [i * tdma.slot_s for i in range(master_count)]
    end_s = dt_s - config.processing_delay_s
    return [(end_s - (master_count - i) * tdma.slot_s) % dt_s for i in range(master_count)]


def transmit_offset_s(config: ChannelConfig, master_index: int, master_count: int, dt_s: float) -> float:
    """Offset of master ``master_index``'s ping from the start of each cycle, seconds (its TDMA slot)."""
    return slot_offsets_s(config, master_count, dt_s)[master_index]


def check_channel(
    config: ChannelConfig, master_names: Sequence[str], agent_names: Sequence[str], dt_s: float
) -> None:
    """Checks of ``[channel]`` that need the rest of the scenario.

    Raises:
        BadInput: naming the field: overlapping or misplaced TDMA slots, a slot shorter than a packet,
            a clock offset for an unknown agent.
    """
    for key in ("clock_offsets_s", "clock_drift_ppm"):
        for name in getattr(config, key):
            if name not in agent_names:
                raise BadInput(f"channel.{key}.{name}: no agent of that name")
    if config.range_noise.kind == "snr" and config.kind != "acoustic":
        raise BadInput(
            "channel.range_noise.kind: 'snr' needs channel.kind = 'acoustic' (the ideal channel keeps a fixed σ)"
        )
    if config.kind != "acoustic" or not config.tdma.enabled:
        return
    tdma, count = config.tdma, len(master_names)
    if tdma.offsets_s and len(tdma.offsets_s) != count:
        raise BadInput(f"channel.tdma.offsets_s: {len(tdma.offsets_s)} slots for {count} masters")
    if tdma.slot_s < packet_duration_s(config):
        raise BadInput(
            f"channel.tdma.slot_s: {tdma.slot_s:g} s is shorter than one packet "
            f"({packet_duration_s(config):g} s = modem.packet_bits / modem.bit_rate_bps)"
        )
    if count * tdma.slot_s > dt_s:
        raise BadInput(
            f"channel.tdma.slot_s: {count} slots of {tdma.slot_s:g} s do not fit in one cycle "
            f"(mission.dt = {dt_s:g} s)"
        )
    for i, start in enumerate(tdma.offsets_s):
        if start >= dt_s:
            raise BadInput(
                f"channel.tdma.offsets_s[{i}]: {start:g} s is not within the cycle (mission.dt = {dt_s:g} s)"
            )
    _check_slots_apart(
        sorted(zip(slot_offsets_s(config, count, dt_s), master_names, strict=True)),
        tdma.slot_s,
        dt_s,
        "channel.tdma.offsets_s" if tdma.offsets_s else "channel.tdma.slot_s",
    )


def _check_slots_apart(slots: list[tuple[float, str]], slot_s: float, dt_s: float, key: str) -> None:
    """Sorted (start, master) slots must not overlap, the last one included against the next cycle's first."""
    pairs = list(itertools.pairwise(slots))
    if len(slots) > 1:
        (first_start, first), (last_start, last) = slots[0], slots[-1]
        pairs.append(((last_start, last), (first_start + dt_s, first)))
    for (start_a, a), (start_b, b) in pairs:
        if start_b < start_a + slot_s - 1e-9:
            where = (
                f"{start_a:g} s and {start_b - dt_s:g} s of the next cycle"
                if start_b >= dt_s
                else f"{start_a:g} s and {start_b:g} s"
            )
            raise BadInput(f"{key}: the slots of {a} and {b} overlap ({where}, slots of {slot_s:g} s)")
