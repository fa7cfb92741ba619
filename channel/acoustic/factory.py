"""Build the channel a scenario asks for."""

from __future__ import annotations

from channel.acoustic.config import ChannelConfig
from channel.acoustic.ideal import Channel, IdealChannel
from channel.acoustic.model import AcousticChannel


def make_channel(config: ChannelConfig, seed: int) -> Channel:
    """Return a fresh channel for ``config`` with generators derived from the root ``seed``."""
    if config.kind == "acoustic":
        return AcousticChannel(config, seed)
    return IdealChannel(config.sound_speed_mps)
