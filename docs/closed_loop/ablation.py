"""Where closed-loop ``fim``'s per-slave gains come from (docs/closed_loop.md, "slave3").

Usage: python docs/closed_loop/ablation.py SCENARIO.toml SEEDS CURRENT_EAST_MPS [REPORT_LOSS]

Runs, on the same seeds, open-loop ``fim`` and closed-loop ``fim`` variants that change one thing each, by
replacing one function for the run (these are measurements, not product options).  The product's replanning
is guarded by its incumbent (``guarded``); the diagnosis of the unguarded replanning that led to it changes
one thing each from ``unguarded``:

* ``guarded``: the product (belief with the pings credited; no slave predicted worse than the incumbent over
  the tree and the ``guard_cycles`` after it);
* ``guarded, tree only``: the same guard compared over the tree's cycles alone (``guard_cycles = 0``);
* ``unguarded``: every cycle's cheapest leaf from the belief (``FimPlanner.decide``), no incumbent;
* ``no ping credit``: the belief Σ_k = P_r + ΣQ (no ``PingModel``);
* ``planned slaves``: the belief offsets m_r − p_r forced to 0 (the reports' covariance and the masters'
  own poses only);
* ``true slaves``: the offsets replaced by the slaves' true position minus the plan at their latest node
  (an oracle);
* ``trace²``: open and closed loop both with the criterion Σ_s trace_s·(trace_s / 200 m²), which weighs the
  worst-served slave more than the sum of traces does.

Prints each variant's mean average error per slave and its paired difference (95 % CI) from the open loop
it is compared with.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numpy as np

import agents.cores.mission as agent_mission
import agents.planning.fim as fim
import eval.mission as eval_mission
from agents.estimation import information as info
from agents.planning.belief import SlaveBelief
from agents.planning.fim import FimPlanner
from eval.methods import make_method
from eval.metrics import by_agent, position_errors_m
from eval.scenario import Scenario, load_scenario, with_override
from eval.stats import paired_difference_ci

SLAVES = ("slave1", "slave2", "slave3")
CORES: dict[str, Any] = {}


@contextmanager
def replaced(owner: Any, name: str, value: Any) -> Iterator[None]:
    """Replace ``owner.name`` by ``value`` for the block."""
    saved = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, saved)


def errors(scenario: Scenario, seeds: int) -> np.ndarray:
    """Average error (m) of every slave and seed, shape (seeds, S), for ``fim``."""
    out = []
    for seed in range(seeds):
        rows = by_agent(eval_mission.run_inproc(scenario, make_method("fim", scenario), seed).records)
        out.append([float(position_errors_m(rows[s]).mean()) for s in SLAVES])
    return np.array(out)


def _keep_cores(build: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
    def wrapped(*args: Any, **kwargs: Any) -> dict[str, Any]:
        cores = build(*args, **kwargs)
        CORES.clear()
        CORES.update(cores)
        return cores

    return wrapped


def _true_offsets(self: SlaveBelief) -> np.ndarray:
    """The slaves' true position minus the plan, each at its latest node (masters tick first, so a slave
    is still at the node before the one being decided)."""
    out = []
    for i, name in enumerate(self.names):
        core = CORES[name]
        out.append(np.array(core.true_state().position_m) - self.planned_m[i, core.cycle])
    return np.array(out)


def _unguarded(
    self: FimPlanner,
    mission: Any,
    step: int,
    x_m: np.ndarray,
    y_m: np.ndarray,
    heading_rad: np.ndarray,
    offsets_m: np.ndarray,
    information: info.Sym2,
) -> np.ndarray:
    """Every cycle's cheapest leaf from the belief, with no incumbent."""
    shifted = replace(mission, slave_nodes_m=mission.slave_nodes_m + offsets_m[:, None, :])
    return self.decide(shifted, step, x_m, y_m, heading_rad, information)[0]


def _trace_squared(self: FimPlanner, j: info.Sym2) -> np.ndarray:
    t = info.trace_of_inverse_m2(j)
    return t * (t / 200.0)


def main() -> None:
    base = load_scenario(sys.argv[1])
    seeds, current = int(sys.argv[2]), float(sys.argv[3])
    report_loss = float(sys.argv[4]) if len(sys.argv) > 4 else 0.0
    opened = with_override(base, "environment.current.east_mps", current)
    opened = with_override(opened, "channel.loss.report_probability", report_loss)
    closed = with_override(opened, "planner.state_from", "reports")
    eval_mission.build_mission_cores = _keep_cores(eval_mission.build_mission_cores)  # type: ignore[assignment]
    runs: dict[str, np.ndarray] = {"open": errors(opened, seeds), "guarded": errors(closed, seeds)}
    runs["guarded, tree only"] = errors(with_override(closed, "planner.guard_cycles", 0), seeds)
    with replaced(FimPlanner, "decide_from_belief", _unguarded):
        runs["unguarded"] = errors(closed, seeds)
        with replaced(agent_mission, "ping_model", lambda mission: None):
            runs["no ping credit"] = errors(closed, seeds)
        with replaced(SlaveBelief, "offsets_m", lambda self: np.zeros((len(self.names), 2))):
            runs["planned slaves"] = errors(closed, seeds)
        with replaced(SlaveBelief, "offsets_m", _true_offsets):
            runs["true slaves"] = errors(closed, seeds)
        with replaced(FimPlanner, "_criterion", _trace_squared):
            fim._PLANNED.clear()  # the open-loop plan is kept once per process: plan it with this criterion
            runs["open, trace²"] = errors(opened, seeds)
            runs["unguarded, trace²"] = errors(closed, seeds)
        fim._PLANNED.clear()
    where = f"{seeds} seeds, {abs(current):g} m/s, report loss {report_loss:g}"
    print(f"| variant ({where}) | " + " | ".join(SLAVES) + " |")
    print("| --- " * (1 + len(SLAVES)) + "|")
    for name, err in runs.items():
        ref = runs["open, trace²"] if name == "unguarded, trace²" else runs["open"]
        cells = []
        for i in range(len(SLAVES)):
            if err is ref:
                cells.append(f"{err[:, i].mean():.2f}")
            else:
                d, lo, hi = paired_difference_ci(err[:, i], ref[:, i])
                cells.append(f"{err[:, i].mean():.2f} ({d:+.2f} [{lo:+.2f}, {hi:+.2f}])")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
