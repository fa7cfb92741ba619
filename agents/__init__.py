"""The AUVs: vehicle and sensor models, paths, the slave filters, master planners, agent cores and nodes.

Agent cores hold no transport code; ``agents.inproc`` hosts them in-process and ``agents.node`` over Zenoh.
Imports only from ``channel``.
"""
