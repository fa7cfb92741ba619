"""Evaluation methods: which planner the masters run and which filter the slaves run.

``dr`` is dead reckoning alone; ``straight``, ``zigzag`` and ``random`` are the paper's kind of
baselines; ``ce`` runs a trained policy greedily.  Any other name is looked up in the planner registry
(``module:attr`` included) and runs with the scenario's filter.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from agents.planning.planners import Planner
from agents.registry import resolve_planner
from channel.common.errors import BadInput
from eval.scenario import Scenario

BUILTIN = ("dr", "straight", "zigzag", "random", "ce")
DEFAULT_EVAL = ("dr", "straight", "zigzag", "random")


@dataclass(frozen=True)
class Method:
    """A method: a planner for the masters and a filter name for the slaves."""

    name: str
    planner: Planner
    filter_kind: str

    @property
    def uses_ranges(self) -> bool:
        """Whether the slaves' estimator uses ranges (everything but dead reckoning)."""
        return self.filter_kind != "dr"


def make_method(name: str, scenario: Scenario, policy: Path | None = None) -> Method:
    """Build the method ``name`` for ``scenario`` (``policy`` is the checkpoint ``ce`` needs)."""
    if name == "dr":
        return Method(name, resolve_planner("straight")(), "dr")
    if name == "zigzag":
        b = scenario.baselines
        planner = resolve_planner("zigzag")(b.zigzag_course_deg, b.zigzag_amplitude_deg, b.zigzag_leg_steps)
        return Method(name, planner, scenario.filter.kind)
    if name in ("ce", "ce-sampled"):  # ce-sampled draws each action from the policy instead of the argmax
        if policy is None:
            raise BadInput(f"--methods {name}: needs --policy FILE (a trained policy.pt or its exported .npz)")
        planner = resolve_planner("ce")(policy=policy, sampled=name == "ce-sampled")
        return Method(name, planner, scenario.filter.kind)
    return Method(name, resolve_planner(name)(), scenario.filter.kind)


def parse_methods(text: str) -> list[str]:
    """``"dr,ce"`` → ``["dr", "ce"]``, rejecting empties and repeats."""
    names = [n.strip() for n in text.split(",")]
    if not names or any(not n for n in names):
        raise BadInput(f"--methods {text!r}: expected a comma-separated list of method names")
    if len(set(names)) != len(names):
        raise BadInput(f"--methods {text!r}: a method is named twice")
    return names
