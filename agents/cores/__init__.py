"""Agent cores (inputs in, messages out, no transport) and the in-process host and harness."""
