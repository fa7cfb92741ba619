"""The acoustic model: pure propagation physics, the [channel] config, and the channels that decide delivery."""
