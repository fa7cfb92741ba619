"""Acoustic channel: pure propagation physics, message types, channels and the time-owning coordinator.

This is the leftmost package: it imports nothing from ``agents``, ``training`` or ``eval``.
"""
