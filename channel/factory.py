"""Build the channel a scenario asks for."""

from __future__ import annotations

from channel.base import Channel, IdealChannel
from channel.config import ChannelConfig
from channel.errors import BadInput


def make_channel(config: ChannelConfig, seed: int) -> Channel:
    """Return a fresh channel for ``config`` with generators derived from the root ``seed``."""
    if config.kind == "ideal":
        return IdealChannel(config.sound_speed_mps)
    raise BadInput(f"channel.kind: {config.kind!r} is not available yet")
