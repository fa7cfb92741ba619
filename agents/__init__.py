"""The AUVs: vehicle and sensor models, paths, the slave filters, master planners, agent cores and nodes.

Agent cores hold no transport code; ``agents.cores.inproc`` hosts them in-process and ``agents.process.node`` over Zenoh.
Imports only from ``channel``.
"""
