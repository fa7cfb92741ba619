"""``planner.fim.window = "hard"``: a lexicographic search (window violation first, the criterion second)
against an exhaustive itertools search written with np.linalg, and the guard's hard choice."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from agents.estimation import information as info
from agents.models.kinematics import advance_pose, odometry_covariance_m2, range_jacobian
from agents.planning.fim import FimOptions, FimPlanner, guarded_leaf
from agents.planning.fim.mission import Mission
from agents.planning.planners import PlanningProblem
from tests.test_fim import _problem, _start


def _windowed(problem: PlanningProblem, window_m: tuple[float, float]) -> PlanningProblem:
    assert problem.sensing is not None
    return dataclasses.replace(problem, sensing=dataclasses.replace(problem.sensing, range_window_m=window_m))


def _sequences(
    problem: PlanningProblem, step: int, poses: np.ndarray, information: list[np.ndarray], horizon: int, criterion: str
) -> list[tuple[float, float, tuple[int, ...]]]:
    """Every joint sequence by itertools.product: (window violation, criterion, first joint action), the
    violation the metres outside the window summed over pairs and cycles."""
    sensing = problem.sensing
    assert sensing is not None
    lo, hi = sensing.range_window_m
    m, actions = len(problem.master_names), range(len(problem.actions_rps))
    depth = min(horizon, problem.steps - step)
    scored: list[tuple[float, float, tuple[int, ...]]] = []
    for seq in itertools.product(itertools.product(actions, repeat=m), repeat=depth):
        pose = poses.copy()
        js = [j.copy() for j in information]
        criterion_total, violation = 0.0, 0.0
        for h, joint in enumerate(seq):
            k = step + h
            for i in range(m):
                rate = problem.actions_rps[joint[i]]
                pose[i] = advance_pose(pose[i, 0], pose[i, 1], pose[i, 2], problem.master_speeds_mps[i], rate, problem.dt_s)
            for s, nodes in enumerate(problem.slave_nodes_m):
                d = nodes[k + 1] - nodes[k]
                q = odometry_covariance_m2(
                    math.hypot(*d), math.atan2(d[1], d[0]), sensing.distance_std_m, sensing.heading_std_rad
                )
                j = np.linalg.inv(q + np.linalg.inv(js[s]))
                for i in range(m):
                    r = math.hypot(*(nodes[k + 1] - pose[i, :2]))
                    hv = range_jacobian(nodes[k + 1], pose[i, :2])
                    j = j + (hv.T @ hv) / sensing.range_std_m**2
                    violation += max(0.0, lo - r) + max(0.0, r - hi)
                js[s] = j
                inv = np.linalg.inv(j)
                criterion_total += float(np.trace(inv)) if criterion == "trace" else -math.log(np.linalg.det(j))
        scored.append((violation, criterion_total, seq[0]))
    return scored


def _lexicographic_decision(
    problem: PlanningProblem, step: int, poses: np.ndarray, information: list[np.ndarray], horizon: int, criterion: str
) -> tuple[tuple[int, ...], float]:
    """The first action of the sequence of least window violation, the least criterion among those, the
    lowest first action on ties; and that sequence's violation."""
    scored = _sequences(problem, step, poses, information, horizon, criterion)
    least = min(v for v, _, _ in scored)
    feasible = [(c, first) for v, c, first in scored if v <= least + 1e-9 * max(1.0, least)]
    best_c = min(c for c, _ in feasible)
    first = min(f for c, f in feasible if c <= best_c + 1e-9 * abs(best_c))
    return first, least


def _through_the_bound(monkeypatch: pytest.MonkeyPatch, masters: int) -> None:
    """Small leaf chunks, bounded from the first: every leaf goes through the branch and bound."""
    monkeypatch.setattr("agents.planning.fim.search.BOUND_ABOVE_LEAVES", 0)
    monkeypatch.setattr("agents.planning.fim.search.LEAF_CHUNK", 2 * 3**masters)


@pytest.mark.parametrize(
    ("masters", "slaves", "horizon", "criterion", "window_m"),
    [
        (2, 2, 2, "trace", (100.0, 700.0)),
        (2, 3, 2, "trace", (300.0, 450.0)),  # tight: most sequences leave it
        (1, 3, 3, "logdet", (200.0, 500.0)),
        (3, 1, 2, "trace", (100.0, 400.0)),
        (2, 2, 1, "trace", (50.0, 250.0)),  # infeasible everywhere: the least violation wins
    ],
)
@pytest.mark.parametrize("bounded", [False, True])
def test_a_hard_decision_equals_the_lexicographic_exhaustive_search(
    masters: int,
    slaves: int,
    horizon: int,
    criterion: str,
    window_m: tuple[float, float],
    bounded: bool,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    if bounded:
        _through_the_bound(monkeypatch, masters)
    problem = _windowed(_problem(masters, slaves, steps=6), window_m)
    planner = FimPlanner(hold_cycles=1, horizon=horizon, criterion=criterion, window="hard")  # type: ignore[arg-type]
    poses, js = _start(problem)
    mission = Mission.of(problem)
    for step in (0, 4):
        expected, _ = _lexicographic_decision(problem, step, poses, js, horizon, criterion)
        joint, _ = planner.decide(
            mission, step, poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy(), info.sym2(np.stack(js))
        )
        assert tuple(int(v) for v in joint) == expected


def test_the_hard_window_differs_from_the_soft_penalty_where_the_penalty_trades_metres_for_information() -> None:
    """With a tiny soft penalty the criterion wins over the window; hard keeps the least violation (the
    brute force's) at every decision whatever the penalty."""
    problem = _windowed(_problem(2, 3, steps=6), (300.0, 450.0))
    poses, js = _start(problem)
    mission = Mission.of(problem)
    j0 = info.sym2(np.stack(js))
    args = (mission, 0, poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy(), j0)
    hard = [tuple(FimPlanner(hold_cycles=1, horizon=2, window="hard", penalty=p).decide(*args)[0]) for p in (0.0, 1e-6, 1e3)]
    assert hard[0] == hard[1] == hard[2]  # the penalty is unused when hard
    soft_free = tuple(FimPlanner(hold_cycles=1, horizon=2, window="soft", penalty=0.0).decide(*args)[0])
    expected, least = _lexicographic_decision(problem, 0, poses, js, 2, "trace")
    assert hard[0] == expected
    assert least > 0.0 or soft_free == expected


def test_a_hard_beam_keeps_the_least_violating_parents() -> None:
    planner = FimPlanner(hold_cycles=1, window="hard", max_leaves=6)
    violation = np.array([3.0, 0.0, 0.0, 1.0, 0.0, 2.0])
    cost = np.array([0.0, 5.0, 4.0, 0.0, 6.0, 0.0])
    assert planner.beam_hard(violation, cost, width=3).tolist() == [1, 2]  # two parents fit: (0, 4), (0, 5)


def test_the_hard_guard_puts_the_window_before_the_incumbent() -> None:
    per_slave = np.array([[1.0, 2.0, 0.5, 3.0], [1.0, 0.5, 0.5, 3.0]])
    total = per_slave.sum(axis=0)
    roots = np.arange(4)
    # soft: leaf 2 is a Pareto improvement on the incumbent 0 and cheapest
    assert guarded_leaf(per_slave, total, roots, 0) == 2
    # hard, leaf 2 leaves the window: among the incumbent and leaf 1 (both inside), the guard keeps 0
    assert guarded_leaf(per_slave, total, roots, 0, np.array([0.0, 0.0, 5.0, 0.0])) == 0
    # hard, the incumbent leaves the window and leaf 3 alone keeps it: leaf 3, though worse for both slaves
    assert guarded_leaf(per_slave, total, roots, 0, np.array([4.0, 1.0, 5.0, 0.0])) == 3


def test_window_is_an_option_and_feasible_is_the_default() -> None:
    assert FimOptions().window == "feasible" and FimOptions().infeasible_penalty == 0.0
    from common.errors import BadInput

    with pytest.raises(BadInput, match=r"planner\.fim\.window"):
        FimPlanner(hold_cycles=1, window="firm")  # type: ignore[arg-type]


def _penalised_decision(scored: list[tuple[float, float, tuple[int, ...]]], penalty: float) -> tuple[int, ...]:
    """The first action of the sequence of least criterion + penalty · violation (the lowest on ties)."""
    costs = [(c + penalty * v, first) for v, c, first in scored]
    best = min(c for c, _ in costs)
    return min(f for c, f in costs if c <= best + 1e-9 * abs(best))


@pytest.mark.parametrize(
    ("masters", "slaves", "horizon", "window_m", "penalty"),
    [
        (2, 2, 2, (100.0, 700.0), 0.0),
        (2, 3, 2, (300.0, 450.0), 0.0),
        (3, 1, 2, (100.0, 400.0), 0.0),
        (2, 2, 2, (50.0, 250.0), 0.0),  # infeasible: the information alone
        (2, 2, 2, (50.0, 250.0), 5.0),  # infeasible: the soft fallback's penalty
        (2, 3, 1, (20.0, 60.0), 0.0),
    ],
)
@pytest.mark.parametrize("bounded", [False, True])
def test_a_feasible_window_decision_is_hard_where_a_leaf_keeps_the_window_and_soft_elsewhere(
    masters: int,
    slaves: int,
    horizon: int,
    window_m: tuple[float, float],
    penalty: float,
    bounded: bool,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    if bounded:
        _through_the_bound(monkeypatch, masters)
    problem = _windowed(_problem(masters, slaves, steps=6), window_m)
    planner = FimPlanner(hold_cycles=1, horizon=horizon, window="feasible", infeasible_penalty=penalty)
    poses, js = _start(problem)
    mission = Mission.of(problem)
    kinds = set()
    for step in (0, 4):
        scored = _sequences(problem, step, poses, js, horizon, "trace")
        hard, least = _lexicographic_decision(problem, step, poses, js, horizon, "trace")
        expected = hard if least == 0.0 else _penalised_decision(scored, penalty)
        kinds.add(least == 0.0)
        joint, _ = planner.decide(
            mission, step, poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy(), info.sym2(np.stack(js))
        )
        assert tuple(int(v) for v in joint) == expected
    if window_m == (50.0, 250.0):
        assert kinds == {False}  # the case meant to test the fallback does
    if window_m == (100.0, 700.0):
        assert kinds == {True}


def test_the_feasible_guard_falls_back_to_the_soft_total_where_no_leaf_keeps_the_window() -> None:
    problem = _windowed(_problem(2, 2, steps=6), (50.0, 250.0))
    poses, js = _start(problem)
    mission = Mission.of(problem)
    args = (mission, 0, poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy(), info.sym2(np.stack(js)))
    hard = FimPlanner(hold_cycles=1, horizon=2, window="hard", guard_cycles=0).leaf_scores(*args)
    feasible = FimPlanner(hold_cycles=1, horizon=2, window="feasible", infeasible_penalty=3.0, guard_cycles=0).leaf_scores(*args)
    assert hard[3].min() > 0.0 and not feasible[3].any()
    np.testing.assert_allclose(feasible[1], hard[1] + 3.0 * hard[3], rtol=1e-12)
    inside = _windowed(_problem(2, 2, steps=6), (100.0, 700.0))
    poses, js = _start(inside)
    args = (Mission.of(inside), 0, poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy(), info.sym2(np.stack(js)))
    hard = FimPlanner(hold_cycles=1, horizon=2, window="hard", guard_cycles=0).leaf_scores(*args)
    feasible = FimPlanner(hold_cycles=1, horizon=2, window="feasible", guard_cycles=0).leaf_scores(*args)
    assert hard[3].min() == 0.0
    np.testing.assert_array_equal(feasible[1], hard[1])
    np.testing.assert_array_equal(feasible[3], hard[3])


@pytest.mark.parametrize(
    ("masters", "slaves", "horizon", "window_m"),
    [
        (2, 2, 2, (100.0, 700.0)),  # feasible: the hard window
        (2, 2, 2, (50.0, 250.0)),  # infeasible: r_min alone, hard
        (2, 3, 1, (20.0, 60.0)),
        (2, 2, 2, (300.0, 320.0)),  # r_min binds where the whole window cannot be kept
    ],
)
@pytest.mark.parametrize("bounded", [False, True])
def test_keep_r_min_gives_up_r_fit_alone(
    masters: int,
    slaves: int,
    horizon: int,
    window_m: tuple[float, float],
    bounded: bool,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``keep_r_min``: the hard decision where a leaf keeps the window, else the hard decision of the
    window [r_min, ∞) by the exhaustive search (never the soft fallback's)."""
    if bounded:
        _through_the_bound(monkeypatch, masters)
    problem = _windowed(_problem(masters, slaves, steps=6), window_m)
    floor_problem = _windowed(problem, (window_m[0], math.inf))
    planner = FimPlanner(hold_cycles=1, horizon=horizon, window="feasible", keep_r_min=True)
    poses, js = _start(problem)
    mission = Mission.of(problem)
    for step in (0, 4):
        hard, least = _lexicographic_decision(problem, step, poses, js, horizon, "trace")
        floored, _ = _lexicographic_decision(floor_problem, step, poses, js, horizon, "trace")
        joint, _ = planner.decide(
            mission, step, poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy(), info.sym2(np.stack(js))
        )
        assert tuple(int(v) for v in joint) == (hard if least == 0.0 else floored)


def test_keep_r_min_differs_from_the_soft_fallback_where_r_min_binds() -> None:
    """Where no sequence keeps [300, 320] m, the kept r_min and the soft fallback (information alone)
    decide differently, and the kept one's best sequence passes fewer metres below r_min than the
    information's best does."""
    problem = _windowed(_problem(2, 2, steps=6), (300.0, 320.0))
    floor_problem = _windowed(problem, (300.0, math.inf))
    poses, js = _start(problem)
    scored = _sequences(problem, 0, poses, js, 2, "trace")
    below = _sequences(floor_problem, 0, poses, js, 2, "trace")  # the same sequences, in the same order
    _, least = _lexicographic_decision(problem, 0, poses, js, 2, "trace")
    floored, least_below = _lexicographic_decision(floor_problem, 0, poses, js, 2, "trace")
    informed = min(range(len(scored)), key=lambda k: scored[k][1])
    assert least > 0.0
    assert floored != _penalised_decision(scored, 0.0)
    assert least_below < below[informed][0]


def test_the_feasible_guard_keeps_r_min_where_no_leaf_keeps_the_window() -> None:
    """The guard's leaves (``leaf_scores``) under ``keep_r_min``: those of the hard window [r_min, ∞)."""
    problem = _windowed(_problem(2, 2, steps=6), (50.0, 250.0))
    floor_problem = _windowed(problem, (50.0, math.inf))
    poses, js = _start(problem)
    args = (Mission.of(problem), 0, poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy(), info.sym2(np.stack(js)))
    floor_args = (Mission.of(floor_problem), *args[1:])
    kept = FimPlanner(hold_cycles=1, horizon=2, window="feasible", keep_r_min=True, guard_cycles=0).leaf_scores(*args)
    hard = FimPlanner(hold_cycles=1, horizon=2, window="hard", guard_cycles=0).leaf_scores(*floor_args)
    full = FimPlanner(hold_cycles=1, horizon=2, window="hard", guard_cycles=0).leaf_scores(*args)
    assert full[3].min() > 0.0
    for got, expected in zip(kept, hard, strict=True):
        np.testing.assert_array_equal(got, expected)
