"""Frozen, validated configuration of the acoustic channel (the scenario's ``[channel]`` table)."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

Positive = Annotated[float, msgspec.Meta(gt=0.0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Probability = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]


class LossConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Packet loss model (``[channel.loss]``).

    Attributes:
        model: ``"none"`` (nothing lost), ``"bernoulli"`` (each delivery lost with ``probability``),
            ``"range"`` or ``"snr"`` (physics-based, see the channel docs).
        probability: Loss probability of the ``bernoulli`` model, in [0, 1].
    """

    model: Literal["none", "bernoulli", "range", "snr"] = "none"
    probability: Probability = 0.0


class ChannelConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Acoustic channel (``[channel]``).

    Attributes:
        kind: ``"ideal"`` (every ping delivered at its transmit time, with the geometric time of flight)
            or ``"acoustic"`` (the SimPy channel with propagation delay, loss, half-duplex, collisions).
        sound_speed_mps: Speed of sound in water, m/s.
        processing_delay_s: Fixed modem processing delay added to every arrival, s.
        loss: Packet loss model.
    """

    kind: Literal["ideal", "acoustic"] = "ideal"
    sound_speed_mps: Positive = 1500.0
    processing_delay_s: NonNegative = 0.0
    loss: LossConfig = msgspec.field(default_factory=LossConfig)


def transmit_offset_s(config: ChannelConfig, master_index: int) -> float:
    """Offset of master ``master_index``'s ping from the start of each cycle, seconds (its TDMA slot)."""
    return 0.0
