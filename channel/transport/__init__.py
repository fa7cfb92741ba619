"""The Zenoh transport of distributed runs: the sealed wire format, session configs and the agent link."""
