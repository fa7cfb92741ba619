"""Training of the masters' policy: MDP encoding, cost, batched torch rollouts, the CE trainer.

Imports from ``channel`` and ``agents`` only; torch is imported here and nowhere to the left.
"""
