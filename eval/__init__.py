"""Evaluation: scenarios, in-process and distributed runs, Monte Carlo, metrics, bound, figures, CLI."""
