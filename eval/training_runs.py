"""Training from a scenario, as ``cenav train``, ``cenav reproduce`` and the leaderboard run it: the named
variants (sets of scenario overrides), seeds trained batched in one session, the run a study evaluates, and
a training kept on disk so that a resumed study does not train again.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.errors import BadInput
from eval.scenario import Scenario, to_dict, with_override
from training.results import as_read, read_json_or_none, write_json


@dataclass(frozen=True)
class Variant:
    """A named set of scenario overrides for training.

    Attributes:
        name: The name ``--variant`` takes.
        summary: One line for the report.
        overrides: Dotted config key → value (``eval.scenario.with_override``).
    """

    name: str
    summary: str
    overrides: Mapping[str, Any] = field(default_factory=dict)


VARIANTS: dict[str, Variant] = {
    "table2": Variant(
        "table2",
        "the paper's method read literally: Table 2 state, elite = the 30 cheapest whole trajectories, "
        "μ₁ = max(0.05, 0.4·0.99^m), the stop rule (27) with its absolute band alone",
        {"training.stop_relative": 0.0},
    ),
    "phase-window": Variant(
        "phase-window",
        "Table 2 state plus the node index (mdp.time_bins = N), per-step elites over the 12 nodes each "
        "action reaches first (training.elite_window = 12), μ₁ starting at 0.7 (training.smoothing_start)",
        {"mdp.time_bins": "steps", "training.elite_window": 12, "training.smoothing_start": 0.7},
    ),
}
DEFAULT_VARIANT = "phase-window"


def apply_variant(scenario: Scenario, variant: Variant) -> Scenario:
    """``scenario`` with the variant's overrides (the value ``"steps"`` stands for N)."""
    for key, value in variant.overrides.items():
        scenario = with_override(scenario, key, scenario.mission.steps if value == "steps" else value)
    return scenario


def variant_by_name(name: str) -> Variant:
    """The variant ``name``; ``BadInput`` naming the known ones otherwise."""
    if name not in VARIANTS:
        raise BadInput(f"--variant {name!r}: not known (known: {', '.join(VARIANTS)})")
    return VARIANTS[name]


def choose_run(runs: Sequence[Mapping[str, Any]]) -> int:
    """Index of the run to evaluate: distance cost 0 first, then converged, then the lowest greedy cost."""

    def key(i: int) -> tuple[int, int, float]:
        r = runs[i]
        total = r["greedy_angle_cost"] + r["greedy_distance_cost"]
        return (0 if r["greedy_distance_cost"] == 0 else 1, 0 if r["converged"] else 1, total)

    return min(range(len(runs)), key=key)


def train_variant(
    scenario: Scenario, seeds: Sequence[int], out_dir: Path, device: str, progress: bool, desc: str
) -> dict[str, Any]:
    """Train ``seeds`` batched into ``out_dir``; return ``training.json``'s content plus histories."""
    from training.job import training_job
    from training.session import Session

    session = Session(training_job(scenario, list(seeds), device), out_dir)
    trainer = session.run(progress=progress, desc=desc)
    summary = dict(session.summary)
    summary["histories"] = {st.seed: trainer.history[b] for b, st in enumerate(trainer.status)}
    summary["greedy_plans"] = session.greedy_plans
    return summary


def train_once(
    scenario: Scenario, train_seeds: Sequence[int], out: Path, progress: bool, desc: str
) -> tuple[Path, float, str]:
    """Train ``scenario`` (default variant) into ``out``, or reuse a finished training of the same scenario
    and seeds there (``out/leaderboard_training.json``: the leaderboard's cells train through here).

    Returns:
        The evaluated policy export, the training wall time (seconds) and its feasibility outcome
        (``training.feasibility``: ``feasible``, ``short`` or ``impossible``).
    """
    trained = apply_variant(scenario, variant_by_name(DEFAULT_VARIANT))
    key = {"scenario": to_dict(trained), "seeds": list(train_seeds)}
    done = read_json_or_none(out / "leaderboard_training.json")
    if done is not None and done.get("key") == as_read(key) and Path(done["policy"]).is_file():
        return Path(done["policy"]), float(done["seconds"]), str(done.get("feasibility", ""))
    start = time.perf_counter()
    summary = train_variant(trained, train_seeds, out, "cpu", progress, desc)
    seconds = time.perf_counter() - start
    run = summary["runs"][choose_run(summary["runs"])]
    policy = Path(run["directory"]) / "policy.npz"
    verdict = run.get("feasibility") or {}
    outcome = str(verdict.get("outcome", ""))
    write_json(
        out / "leaderboard_training.json",
        {"key": key, "policy": str(policy), "seconds": seconds, "feasibility": outcome,
         "feasibility_message": str(verdict.get("message", ""))},
    )  # fmt: skip
    return policy, seconds, outcome
