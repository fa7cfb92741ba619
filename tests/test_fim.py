"""The ``fim`` planner against an exhaustive itertools search written with np.linalg, and its options."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from typing import Any

import msgspec
import numpy as np
import pytest

from agents.config import FilterConfig, NoiseConfig
from agents.models.kinematics import advance_pose, odometry_covariance_m2, range_jacobian
from agents.planning.fim import FimPlanner, delivery_probability
from agents.planning.fim.mission import Mission
from agents.planning.planners import PlanningProblem, SensingModel, master_tracks_m, sensing_model
from agents.registry import resolve_planner
from channel.acoustic.config import ChannelConfig
from common.errors import BadInput

Delivery = Callable[[np.ndarray], np.ndarray] | None
WINDOW_M = (100.0, 700.0)


def _problem(
    masters: int, slaves: int, steps: int, *, channel: ChannelConfig | None = None
) -> PlanningProblem:
    """A small problem: slaves on gently curving paths, masters spread around them, three turn rates."""
    rng = np.random.default_rng(masters * 10 + slaves)
    heading = rng.uniform(0.0, 2 * np.pi, (slaves, 1)) + 0.1 * np.arange(steps + 1)
    step_m = np.stack([np.cos(heading), np.sin(heading)], -1) * 30.0
    nodes = rng.uniform(-200.0, 200.0, (slaves, 1, 2)) + np.concatenate(
        [np.zeros((slaves, 1, 2)), np.cumsum(step_m[:, :-1], axis=1)], axis=1
    )
    sensing = sensing_model(NoiseConfig(), FilterConfig(), channel or ChannelConfig(), WINDOW_M)
    return PlanningProblem(
        steps=steps,
        dt_s=10.0,
        master_names=tuple(f"m{i}" for i in range(masters)),
        master_starts_m=rng.uniform(-500.0, 500.0, (masters, 2)),
        master_headings_rad=rng.uniform(0.0, 2 * np.pi, masters),
        master_speeds_mps=np.full(masters, 3.0),
        slave_names=tuple(f"s{i}" for i in range(slaves)),
        slave_nodes_m=nodes,
        actions_rps=np.array([-0.08, 0.0, 0.05]),
        sensing=sensing,
    )


def _curvature_weight(
    covariance: np.ndarray, slave: np.ndarray, master: np.ndarray, range_std_m: float
) -> float:
    """σ_r² / (σ_r² + σ⊥⁴ / (2 r²)), σ⊥² = h⊥ᵀ P h⊥ across the line of sight (written with vectors)."""
    d = slave - master
    r = float(np.linalg.norm(d))
    across = np.array([-d[1], d[0]]) / r
    variance = float(across @ covariance @ across)
    return range_std_m**2 / (range_std_m**2 + variance**2 / (2.0 * r * r))


def _brute_decision(
    problem: PlanningProblem,
    step: int,
    poses: np.ndarray,
    information: list[np.ndarray],
    horizon: int,
    criterion: str,
    penalty: float,
    delivery: Delivery,
    hold: int = 1,
    tail: int = 0,
    curvature: float = 0.0,
) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Every joint sequence by itertools.product, scored with np.linalg; the first action (lowest on ties).

    Each joint action of a sequence is held ``hold`` cycles, then every master holds its course ``tail``
    cycles, all cut at the mission's end; the J returned is the one after the first cycle.  With
    ``curvature`` κ > 0 every range term is weighted by ``_curvature_weight`` at κ² times the slave's
    covariance at ``step`` plus the odometry covariances since.
    """
    sensing = problem.sensing
    assert sensing is not None
    m, actions = len(problem.master_names), range(len(problem.actions_rps))
    remaining = problem.steps - step
    depth = min(horizon, -(-remaining // hold))
    best: tuple[float, tuple[int, ...]] | None = None
    after: dict[tuple[int, ...], list[np.ndarray]] = {}
    for seq in itertools.product(itertools.product(actions, repeat=m), repeat=depth):
        pose = poses.copy()
        js = [j.copy() for j in information]
        drift = [np.linalg.inv(j) for j in information]
        total = 0.0
        rates = [problem.actions_rps[list(joint)] for joint in seq for _ in range(hold)]
        rates = (rates + [np.zeros(m)] * tail)[:remaining]
        for h, rate in enumerate(rates):
            k = step + h
            for i in range(m):
                x, y, psi = advance_pose(
                    pose[i, 0], pose[i, 1], pose[i, 2], problem.master_speeds_mps[i], rate[i], problem.dt_s
                )
                pose[i] = (x, y, psi)
            for s, nodes in enumerate(problem.slave_nodes_m):
                d = nodes[k + 1] - nodes[k]
                q = odometry_covariance_m2(
                    math.hypot(*d), math.atan2(d[1], d[0]), sensing.distance_std_m, sensing.heading_std_rad
                )
                j = np.linalg.inv(q + np.linalg.inv(js[s]))
                drift[s] = drift[s] + q
                for i in range(m):
                    r = math.hypot(*(nodes[k + 1] - pose[i, :2]))
                    p = 1.0 if delivery is None else float(delivery(np.array(r)))
                    if curvature:
                        p *= _curvature_weight(curvature**2 * drift[s], nodes[k + 1], pose[i, :2], sensing.range_std_m)
                    hv = range_jacobian(nodes[k + 1], pose[i, :2])
                    j = j + p * (hv.T @ hv) / sensing.range_std_m**2
                    lo, hi = sensing.range_window_m
                    total += penalty * (max(0.0, lo - r) + max(0.0, r - hi))
                js[s] = j
                inv = np.linalg.inv(j)
                if criterion == "trace":
                    total += float(np.trace(inv))
                elif criterion == "logdet":
                    total += -math.log(np.linalg.det(j))
                else:  # max-eig
                    total += float(np.linalg.eigvalsh(inv)[-1])
            if h == 0:
                after.setdefault(seq[0], list(js))
        if (
            best is None
            or total < best[0] - 1e-9 * abs(best[0])
            or (abs(total - best[0]) <= 1e-9 * abs(best[0]) and seq[0] < best[1])
        ):
            best = (total, seq[0])
    assert best is not None
    return best[1], after[best[1]]


def _fim_decision(
    planner: FimPlanner, problem: PlanningProblem, step: int, poses: np.ndarray, information: list[np.ndarray]
) -> tuple[tuple[int, ...], np.ndarray]:
    from agents.estimation import information as info

    mission = Mission.of(problem)
    joint, j = planner.decide(
        mission,
        step,
        poses[:, 0].copy(),
        poses[:, 1].copy(),
        poses[:, 2].copy(),
        info.sym2(np.stack(information)),
    )
    return tuple(int(v) for v in joint), info.matrix(j)


def _start(problem: PlanningProblem) -> tuple[np.ndarray, list[np.ndarray]]:
    poses = np.column_stack([problem.master_starts_m, problem.master_headings_rad])
    assert problem.sensing is not None
    return poses, [np.eye(2) / problem.sensing.initial_std_m**2 for _ in problem.slave_names]


@pytest.mark.parametrize(
    ("masters", "slaves", "horizon", "criterion", "penalty"),
    [
        (2, 2, 1, "trace", 10.0),
        (2, 2, 2, "trace", 10.0),
        (2, 3, 3, "trace", 1.0),
        (2, 2, 2, "logdet", 0.01),
        (2, 3, 1, "max-eig", 10.0),  # at step 4 the E-optimal choice differs from the A-optimal one
        (2, 3, 2, "max-eig", 0.0),  # likewise
        (1, 3, 3, "max-eig", 1.0),
        (1, 2, 3, "trace", 10.0),
        (3, 1, 2, "trace", 10.0),
    ],
)
@pytest.mark.parametrize("bounded", [False, True])
def test_a_decision_equals_the_exhaustive_search(
    masters: int,
    slaves: int,
    horizon: int,
    criterion: str,
    penalty: float,
    bounded: bool,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    if bounded:  # small chunks: the leaves go through the branch and bound
        monkeypatch.setattr("agents.planning.fim.search.BOUND_ABOVE_LEAVES", 0)
        monkeypatch.setattr("agents.planning.fim.search.LEAF_CHUNK", 4 * len(range(3)) ** masters)
    problem = _problem(masters, slaves, steps=6)
    planner = FimPlanner(hold_cycles=1, horizon=horizon, criterion=criterion, penalty=penalty, window="soft")  # type: ignore[arg-type]
    poses, js = _start(problem)
    for step in (0, 4):  # step 4: the horizon is cut at the mission's end for horizon 3
        expected, after = _brute_decision(problem, step, poses, js, horizon, criterion, penalty, None)
        joint, j = _fim_decision(planner, problem, step, poses, js)
        assert joint == expected
        assert np.allclose(j, np.stack(after), rtol=1e-10)


@pytest.mark.parametrize(
    ("masters", "horizon", "hold", "tail"),
    [(1, 3, 2, 0), (1, 2, 3, 2), (2, 2, 2, 1), (2, 1, 1, 3), (1, 2, 1, 2)],
)
@pytest.mark.parametrize("bounded", [False, True])
def test_held_actions_and_a_tail_equal_the_exhaustive_search(
    masters: int, horizon: int, hold: int, tail: int, bounded: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each level held ``hold`` cycles and a course-holding tail: the same optimum as the brute force at
    every node, the mission's end cutting the hold and the tail (steps 0, 3, 5 and 7 of 8)."""
    if bounded:
        monkeypatch.setattr("agents.planning.fim.search.BOUND_ABOVE_LEAVES", 0)
        monkeypatch.setattr("agents.planning.fim.search.LEAF_CHUNK", 2 * 3**masters)
    problem = _problem(masters, 2, steps=8)
    planner = FimPlanner(horizon=horizon, window="soft", penalty=10.0, hold_cycles=hold, tail_cycles=tail)
    poses, js = _start(problem)
    for step in (0, 3, 5, 7):
        expected, after = _brute_decision(problem, step, poses, js, horizon, "trace", 10.0, None, hold, tail)
        joint, j = _fim_decision(planner, problem, step, poses, js)
        assert joint == expected
        assert np.allclose(j, np.stack(after), rtol=1e-10)


@pytest.mark.parametrize("bounded", [False, True])
def test_the_e_optimal_criterion_with_a_held_look_ahead_equals_the_exhaustive_search(
    bounded: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``max-eig`` (Σ λ_max(J⁻¹)) through the branch and bound of a held look-ahead with a tail."""
    if bounded:
        monkeypatch.setattr("agents.planning.fim.search.BOUND_ABOVE_LEAVES", 0)
        monkeypatch.setattr("agents.planning.fim.search.LEAF_CHUNK", 2 * 3)
    problem = _problem(1, 3, steps=8)
    planner = FimPlanner(horizon=3, criterion="max-eig", window="soft", penalty=1.0, hold_cycles=2, tail_cycles=2)
    poses, js = _start(problem)
    for step in (0, 3, 7):
        expected, after = _brute_decision(problem, step, poses, js, 3, "max-eig", 1.0, None, 2, 2)
        joint, j = _fim_decision(planner, problem, step, poses, js)
        assert joint == expected
        assert np.allclose(j, np.stack(after), rtol=1e-10)


def test_holding_and_a_tail_change_the_plan_only_when_asked() -> None:
    problem = _problem(1, 3, steps=12)
    plain = FimPlanner(hold_cycles=1, horizon=2).plan(problem, np.random.default_rng(0))
    assert np.array_equal(
        FimPlanner(horizon=2).plan(problem, np.random.default_rng(0)),
        FimPlanner(horizon=2, hold_cycles=3, tail_cycles=0).plan(problem, np.random.default_rng(0)),
    )
    assert not np.array_equal(
        plain, FimPlanner(horizon=2, hold_cycles=4, tail_cycles=4).plan(problem, np.random.default_rng(0))
    )
    assert FimPlanner(horizon=3, hold_cycles=5, tail_cycles=10).level_cycles(100) == [5, 5, 15]
    assert FimPlanner(horizon=3, hold_cycles=5, tail_cycles=10).level_cycles(12) == [5, 5, 2]
    assert FimPlanner(horizon=3, hold_cycles=5, tail_cycles=10).level_cycles(4) == [4]
    for bad in ({"hold_cycles": 0}, {"tail_cycles": -1}):
        with pytest.raises(BadInput, match=r"planner\.fim\.(hold|tail)_cycles"):
            FimPlanner(**bad)  # type: ignore[arg-type]


def test_the_whole_plan_replans_every_cycle_and_carries_j_forward() -> None:
    problem = _problem(2, 2, steps=5)
    plan = FimPlanner(hold_cycles=1, horizon=2).plan(problem, np.random.default_rng(0))
    poses, js = _start(problem)
    for k in range(problem.steps):
        joint, js = _brute_decision(problem, k, poses, js, 2, "trace", 10.0, None)
        assert tuple(plan[k]) == joint
        for i, a in enumerate(joint):
            x, y, psi = advance_pose(
                poses[i, 0], poses[i, 1], poses[i, 2], 3.0, problem.actions_rps[a], problem.dt_s
            )
            poses[i] = (x, y, psi)
    assert plan.shape == (5, 2) and plan.dtype == np.int64
    assert np.array_equal(plan, FimPlanner(hold_cycles=1, horizon=2).plan(problem, np.random.default_rng(9)))  # no rng used


def test_an_equal_problem_is_planned_once(monkeypatch: pytest.MonkeyPatch) -> None:
    planner = FimPlanner(hold_cycles=1, horizon=1)
    first = planner.plan(_problem(2, 2, steps=4), np.random.default_rng(0))
    calls: list[int] = []
    original = planner._plan

    def counted(problem: PlanningProblem) -> np.ndarray:
        calls.append(1)
        return original(problem)

    monkeypatch.setattr(planner, "_plan", counted)
    again = planner.plan(_problem(2, 2, steps=4), np.random.default_rng(1))  # equal, not the same object
    assert calls == [] and np.array_equal(first, again)
    again[0, 0] += 1  # the caller's copy, not the kept plan
    assert np.array_equal(planner.plan(_problem(2, 2, steps=4), np.random.default_rng(2)), first)
    other = planner.plan(_problem(2, 3, steps=4), np.random.default_rng(0))
    assert calls == [1] and other.shape == (4, 2)


def test_under_a_loss_model_ranges_are_weighted_by_their_delivery_probability() -> None:
    channel = msgspec.convert(
        {"kind": "acoustic", "loss": {"model": "range", "half_range_m": 400.0, "width_m": 100.0}},
        ChannelConfig,
    )
    problem = _problem(2, 2, steps=4, channel=channel)
    delivery = delivery_probability(channel, 2)
    assert delivery is not None
    reach_m = (1.5 - 256 / 1000) * 1500.0  # TDMA slot minus one packet, at the speed of sound
    p = delivery(np.array([0.0, 400.0, 500.0, reach_m - 1.0, reach_m + 1.0]))
    assert np.allclose(
        p[:4], [1 / (1 + math.exp(-4.0)), 0.5, 1 / (1 + math.e), 1 / (1 + math.exp(14.65))], atol=1e-4
    )
    assert p[4] == 0.0  # beyond the slot's reach
    poses, js = _start(problem)
    expected, after = _brute_decision(problem, 0, poses, js, 2, "trace", 10.0, delivery)
    joint, j = _fim_decision(FimPlanner(hold_cycles=1, horizon=2), problem, 0, poses, js)
    assert joint == expected and np.allclose(j, np.stack(after), rtol=1e-10)


def test_delivery_is_certain_on_the_ideal_channel_and_constant_under_bernoulli_loss() -> None:
    assert delivery_probability(ChannelConfig(), 2) is None
    bern = msgspec.convert(
        {"kind": "acoustic", "tdma": {"enabled": False}, "loss": {"model": "bernoulli", "probability": 0.3}},
        ChannelConfig,
    )
    fn = delivery_probability(bern, 2)
    assert fn is not None and np.allclose(fn(np.array([10.0, 5000.0])), 0.7)


def test_the_window_penalty_counts_metres_and_steers_back_into_the_window() -> None:
    """A master 1.2 km from a slow slave, heading away: the penalty is the metres beyond r_fit, and it
    brings the master back inside the window (without it the master is free to stay out)."""
    base = _problem(1, 1, steps=30)
    nodes = np.array([0.0, 0.5])[None, None, :] * np.arange(31)[None, :, None]
    problem = PlanningProblem(
        **{
            **base.__dict__,
            "slave_nodes_m": nodes,
            "master_starts_m": np.array([[1200.0, 0.0]]),
            "master_headings_rad": np.array([0.0]),
            "actions_rps": np.array([-0.08, 0.0, 0.08]),
        }
    )
    levels = Mission.of(problem).levels(0, [1], 1, np.array([1200.0]), np.array([0.0]), np.array([0.0]))
    mid_rad = 0.4 * np.array([-1.0, 0.0, 1.0])  # mid-cycle heading of each turn rate
    ranges = np.hypot(1200.0 + 30.0 * np.cos(mid_rad), 30.0 * np.sin(mid_rad) - 0.5)
    assert np.allclose(levels.penalty[0][0], ranges - 700.0)  # metres beyond r_fit
    excess = {}
    for weight in (0.0, 10.0):
        pos = master_tracks_m(
            problem, FimPlanner(hold_cycles=1, horizon=2, penalty=weight, window="soft").plan(problem, np.random.default_rng(0))
        )[0]
        r = np.hypot(*(pos[0, 1:] - nodes[0, 1:]).T)
        excess[weight] = np.clip(r - 700.0, 0.0, None)
    assert excess[10.0][-1] == 0.0 and excess[10.0].sum() < 0.5 * excess[0.0].sum()


class _BeamRecorder(FimPlanner):
    """``FimPlanner`` noting, at every beam step, how many parents were offered and how many kept."""

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        self.kept: list[tuple[int, int]] = []

    def beam(self, cost: np.ndarray, width: int) -> np.ndarray:
        keep = super().beam(cost, width)
        self.kept.append((len(cost), len(keep)))
        return keep


def test_a_beam_is_used_only_beyond_max_leaves() -> None:
    problem = _problem(3, 2, steps=4)
    exhaustive = FimPlanner(hold_cycles=1, horizon=2).plan(problem, np.random.default_rng(0))
    fits = _BeamRecorder(hold_cycles=1, horizon=2, max_leaves=27**2)
    assert np.array_equal(fits.plan(problem, np.random.default_rng(0)), exhaustive)
    assert fits.kept and all(kept == offered for offered, kept in fits.kept)  # the tree fits: no pruning
    narrow = _BeamRecorder(hold_cycles=1, horizon=3, max_leaves=27 * 5)
    beam = narrow.plan(problem, np.random.default_rng(0))
    assert beam.shape == (4, 3) and beam.min() >= 0 and beam.max() < 3
    assert (27, 5) in narrow.kept  # 27 parents at the first level, 5 kept: a beam was searched


def test_options_sensing_and_registry() -> None:
    assert resolve_planner("fim") is FimPlanner
    problem = _problem(2, 1, steps=2)
    with pytest.raises(BadInput, match="no sensing model"):
        FimPlanner(hold_cycles=1).plan(PlanningProblem(**{**problem.__dict__, "sensing": None}), np.random.default_rng(0))
    for bad, match in (
        ({"horizon": 0}, "planner.fim.horizon"),
        ({"criterion": "volume"}, "planner.fim.criterion"),
        ({"penalty": -1.0}, "planner.fim.penalty"),
        ({"max_leaves": 0}, "planner.fim.max_leaves"),
    ):
        with pytest.raises(BadInput, match=match):
            FimPlanner(**bad)  # type: ignore[arg-type]
    assert isinstance(problem.sensing, SensingModel)


def test_paper_horizon_two_keeps_every_range_in_the_window() -> None:
    from agents.planning.planners import planning_problem
    from eval.scenario import load_scenario

    sc = load_scenario("paper")
    sensing = sensing_model(sc.noise, sc.filter, sc.channel, (sc.cost.r_min_m, sc.cost.r_fit_m))
    problem = planning_problem(sc.mission, sc.masters, sc.slaves, sc.mdp, sensing=sensing)
    pos, _ = master_tracks_m(problem, FimPlanner(hold_cycles=1, horizon=2).plan(problem, np.random.default_rng(0)))
    ranges = np.linalg.norm(pos[:, None, 1:] - problem.slave_nodes_m[None, :, 1:], axis=-1)
    assert ranges.min() >= 100.0 and ranges.max() <= 701.0  # a soft penalty: within a metre of r_fit


def test_the_rank_one_ceiling_bounds_every_extension() -> None:
    """U − g_a u_a u_aᵀ is positive semidefinite for every member of every group (the bound is sound)."""
    from agents.estimation import information as info
    from agents.planning.fim.mission import rank_one_ceiling

    rng = np.random.default_rng(3)
    base = rng.uniform(0.0, 2 * np.pi, (40, 1))
    angle = base + rng.uniform(-0.6, 0.6, (40, 7)) + np.pi * (rng.random((40, 7)) < 0.3)  # some flipped
    r = rng.uniform(0.0, 900.0, (40, 7))
    r[0, 0] = 0.0  # a master on the slave
    dx, dy = r * np.cos(angle), r * np.sin(angle)
    g = rng.uniform(0.0, 1.0 / 64.0, (40, 7))
    ceiling = info.matrix(rank_one_ceiling(dx.reshape(-1), dy.reshape(-1), r.reshape(-1), g.reshape(-1), 7))
    u = np.stack([np.cos(angle), np.sin(angle)], -1) * (r > 0)[..., None]
    gap = ceiling[:, None] - g[..., None, None] * u[..., :, None] * u[..., None, :]
    assert np.linalg.eigvalsh(gap).min() >= -1e-15
    assert np.trace(ceiling, axis1=1, axis2=2).max() <= 2.0 * 1.6 / 64.0  # and not loose: trace ≤ 2·(1+s)·g


def test_the_branch_and_bound_scores_few_of_the_paper_leaves(monkeypatch: pytest.MonkeyPatch) -> None:
    import agents.planning.fim.search as search_module
    from agents.estimation import information as info
    from agents.planning.planners import planning_problem
    from eval.scenario import load_scenario

    sc = load_scenario("paper")
    sensing = sensing_model(sc.noise, sc.filter, sc.channel, (sc.cost.r_min_m, sc.cost.r_fit_m))
    problem = planning_problem(sc.mission, sc.masters, sc.slaves, sc.mdp, sensing=sensing)
    mission = Mission.of(problem)
    scored: list[int] = []
    children = search_module.children

    def counting(
        mission: Mission,
        cycle: int,
        parents: info.Sym2,
        terms: list[info.Sym2],
        seqs: np.ndarray,
        actions: int,
    ) -> list[info.Sym2]:
        out = children(mission, cycle, parents, terms, seqs, actions)
        scored.append(out[-1].a.shape[1])
        return out

    monkeypatch.setattr(search_module, "children", counting)
    x, y = problem.master_starts_m.T.copy()
    FimPlanner(hold_cycles=1, horizon=3).decide(mission, 0, x, y, problem.master_headings_rad.copy(), mission.initial)
    leaves = sum(scored[2:])  # after the 49 + 2401 interior nodes
    assert scored[:2] == [49, 49**2] and 0 < leaves < 0.25 * 49**3


def test_the_planner_table_reaches_fim_and_rejects_bad_values() -> None:
    from eval.methods import make_method
    from eval.scenario import load_scenario, with_override

    paper = load_scenario("paper")
    tuned = paper
    options = (
        ("horizon", 3), ("criterion", "max-eig"), ("hold_cycles", 2), ("tail_cycles", 4), ("range_curvature", 1.5)
    )
    for key, value in options:
        tuned = with_override(tuned, f"planner.fim.{key}", value)
    planner = make_method("fim", tuned).planner
    assert isinstance(planner, FimPlanner)
    assert (planner.options.hold_cycles, planner.options.tail_cycles, planner.options.range_curvature) == (2, 4, 1.5)
    assert make_method("fim", paper).planner.options.range_curvature == 0.0  # type: ignore[attr-defined]
    bad_values = (("hold_cycles", 0), ("tail_cycles", -1), ("criterion", "volume"), ("range_curvature", -1.0))
    for key, bad in bad_values:
        with pytest.raises(BadInput, match=f"planner.fim.{key}"):
            with_override(paper, f"planner.fim.{key}", bad)


def _brute_leaves(
    problem: PlanningProblem,
    step: int,
    poses: np.ndarray,
    information: list[np.ndarray],
    horizon: int,
    then: tuple[tuple[int, ...], ...] = (),
    curvature: float = 0.0,
) -> dict[tuple[tuple[int, ...], ...], tuple[np.ndarray, float]]:
    """Every joint sequence by itertools.product: each slave's Σ trace J⁻¹ over the look-ahead (np.linalg)
    and the metres outside the range window (no delivery model, no hold, no tail).  Each sequence is
    continued by the joint actions ``then``, whose cycles add to each slave's sum but not to the metres."""
    sensing = problem.sensing
    assert sensing is not None
    m, actions = len(problem.master_names), range(len(problem.actions_rps))
    depth = min(horizon, problem.steps - step)
    out: dict[tuple[tuple[int, ...], ...], tuple[np.ndarray, float]] = {}
    for seq in itertools.product(itertools.product(actions, repeat=m), repeat=depth):
        pose, js = poses.copy(), [j.copy() for j in information]
        drift = [np.linalg.inv(j) for j in information]
        per_slave, excess = np.zeros(len(js)), 0.0
        for h, joint in enumerate(seq + then):
            k = step + h
            for i in range(m):
                rate = problem.actions_rps[joint[i]]
                pose[i] = advance_pose(
                    pose[i, 0], pose[i, 1], pose[i, 2], problem.master_speeds_mps[i], rate, problem.dt_s
                )
            for s, nodes in enumerate(problem.slave_nodes_m):
                d = nodes[k + 1] - nodes[k]
                q = odometry_covariance_m2(
                    math.hypot(*d), math.atan2(d[1], d[0]), sensing.distance_std_m, sensing.heading_std_rad
                )
                js[s] = np.linalg.inv(q + np.linalg.inv(js[s]))
                drift[s] = drift[s] + q
                for i in range(m):
                    r = math.hypot(*(nodes[k + 1] - pose[i, :2]))
                    hv = range_jacobian(nodes[k + 1], pose[i, :2])
                    w = 1.0
                    if curvature:
                        w = _curvature_weight(curvature**2 * drift[s], nodes[k + 1], pose[i, :2], sensing.range_std_m)
                    js[s] = js[s] + w * (hv.T @ hv) / sensing.range_std_m**2
                    lo, hi = sensing.range_window_m
                    if h < depth:
                        excess += max(0.0, lo - r) + max(0.0, r - hi)
                per_slave[s] += float(np.trace(np.linalg.inv(js[s])))
        out[seq] = (per_slave, excess)
    return out


@pytest.mark.parametrize(("guard_cycles", "counts"), [(0, (1, 2, 0)), (3, (2, 3, 2))])
def test_the_guarded_replanning_never_predicts_a_slave_worse_than_its_incumbent(
    guard_cycles: int, counts: tuple[int, int, int] | None
) -> None:
    from agents.estimation import information as info

    problem = _problem(2, 3, steps=8)
    planner = FimPlanner(hold_cycles=1, horizon=2, window="soft", penalty=1.0, guard_cycles=guard_cycles)
    tree_only = FimPlanner(hold_cycles=1, horizon=2, window="soft", penalty=1.0, guard_cycles=0)  # the tree's own costs
    mission = planner.prepare(problem)
    assert mission.incumbent is not None
    assert np.array_equal(mission.incumbent, planner.plan(problem, np.random.default_rng(0)))
    offsets_m = np.array([[40.0, -25.0], [-60.0, 10.0], [15.0, 55.0]])  # the belief's shift of each slave
    moved = dataclasses.replace(problem, slave_nodes_m=problem.slave_nodes_m + offsets_m[:, None])
    shifted = dataclasses.replace(mission, slave_nodes_m=mission.slave_nodes_m + offsets_m[:, None])
    poses, js = _start(problem)
    poses = poses + np.array([[30.0, -20.0, 0.3], [-45.0, 35.0, -0.4]])  # masters off their plan
    information = [j * 0.05 for j in js]
    width = 3**2

    def ravel(joint: tuple[int, ...]) -> int:
        return int(np.ravel_multi_index(joint, (3, 3)))

    def incumbent_at(k: int) -> tuple[int, ...]:
        """What the last decision committed to for node k (none before the first), else the plan."""
        assert mission.incumbent is not None
        if k in mission.committed:
            return tuple(int(v) for v in np.unravel_index(mission.committed[k], (3, 3)))
        return tuple(int(v) for v in mission.incumbent[k])

    def guarded(leaves: dict, floor: np.ndarray, tree: dict) -> tuple[tuple[int, ...], ...]:
        """The cheapest leaf by the tree's cost of those no slave finds worse than ``floor``."""
        pareto = [seq for seq, c in leaves.items() if np.all(c[0] <= floor * (1.0 + 1e-12))]
        return min(pareto, key=lambda seq: (round(tree[seq][0].sum() + tree[seq][1], 6), seq[0]))

    deviated = refused = by_continuation = 0
    for step in range(problem.steps - 1):
        x, y, heading = (poses[:, c].copy() for c in range(3))
        j0 = info.sym2(np.stack(information))
        tree = _brute_leaves(moved, step, poses, information, horizon=2)
        after = tuple(incumbent_at(k) for k in range(step + 2, min(problem.steps, step + 2 + guard_cycles)))
        leaves = _brute_leaves(moved, step, poses, information, horizon=2, then=after)
        per_slave, total, roots = tree_only.leaf_costs(shifted, step, x, y, heading, j0)
        guard, guard_total, guard_roots = planner.leaf_costs(shifted, step, x, y, heading, j0)
        assert np.array_equal(guard_total, total) and np.array_equal(guard_roots, roots)
        for (d0, *rest), (costs, excess) in tree.items():  # leaf d0 + d1·Aᴹ (joint actions ravelled)
            leaf = ravel(d0) + (width * ravel(rest[0]) if rest else 0)
            assert np.allclose(per_slave[:, leaf], costs, rtol=1e-10)
            assert np.allclose(guard[:, leaf], leaves[(d0, *rest)][0], rtol=1e-10)
            assert total[leaf] == pytest.approx(costs.sum() + excess, rel=1e-10)
            assert tuple(np.unravel_index(roots[leaf], (3, 3))) == d0
        incumbent = tuple(incumbent_at(k) for k in range(step, min(problem.steps, step + 2)))
        assert planner.incumbent_leaf(mission, step) == sum(ravel(d) * width**i for i, d in enumerate(incumbent))
        floor = leaves[incumbent][0]
        best = guarded(leaves, floor, tree)
        unguarded = min(tree, key=lambda seq: (round(tree[seq][0].sum() + tree[seq][1], 6), seq[0]))
        joint = planner.decide_from_belief(mission, step, x, y, heading, offsets_m, j0)
        assert tuple(int(v) for v in joint) == best[0]  # the cheapest leaf that no slave finds worse
        assert mission.committed == {step + i: ravel(d) for i, d in enumerate(best)}
        assert np.all(leaves[best][0] <= floor * (1.0 + 1e-12))
        deviated += best[0] != incumbent[0]
        refused += unguarded[0] != best[0] and bool(np.any(leaves[unguarded][0] > floor))
        by_continuation += guarded(tree, tree[incumbent][0], tree)[0] != best[0]
    # of the 7 nodes: how often it leaves its incumbent, refuses a cheaper leaf that trades a slave, and
    # decides otherwise than the same guard over the tree alone would (never, with no continuation)
    assert (deviated, refused, by_continuation) == counts
    with pytest.raises(BadInput, match=r"planner\.fim\.guard_cycles"):
        FimPlanner(hold_cycles=1, guard_cycles=-1)


@pytest.mark.parametrize(
    ("masters", "horizon", "hold", "tail", "kappa"),
    [(1, 3, 1, 0, 1.0), (2, 2, 1, 0, 1.0), (1, 2, 2, 3, 1.5), (2, 1, 1, 2, 0.7)],
)
@pytest.mark.parametrize("bounded", [False, True])
def test_range_curvature_decisions_equal_the_exhaustive_search(
    masters: int, horizon: int, hold: int, tail: int, kappa: float, bounded: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With ``range_curvature`` κ every range term weighted by σ_r²/(σ_r² + κ⁴σ⊥⁴/(2r²)) at the slave's
    covariance at the decision plus the odometry since: the brute force's choice and J at every node, from slaves
    uncertain by 60 m, where the weight matters (it changes at least one decision of the plain planner)."""
    if bounded:
        monkeypatch.setattr("agents.planning.fim.search.BOUND_ABOVE_LEAVES", 0)
        monkeypatch.setattr("agents.planning.fim.search.LEAF_CHUNK", 2 * 3**masters)
    problem = _problem(masters, 3, steps=8)
    near = problem.slave_nodes_m[:masters, 0] + np.array([[90.0, -40.0], [-70.0, 60.0]])[:masters]
    problem = dataclasses.replace(problem, master_starts_m=near)  # masters close to uncertain slaves
    plain = FimPlanner(horizon=horizon, window="soft", penalty=1.0, hold_cycles=hold, tail_cycles=tail)
    curved = FimPlanner(horizon=horizon, window="soft", penalty=1.0, hold_cycles=hold, tail_cycles=tail, range_curvature=kappa)
    poses, _ = _start(problem)
    uncertain = [np.eye(2) / 60.0**2 for _ in problem.slave_names]
    changed = 0
    for step in (0, 2, 5, 7):
        expected, after = _brute_decision(
            problem, step, poses, uncertain, horizon, "trace", 1.0, None, hold, tail, curvature=kappa
        )
        joint, j = _fim_decision(curved, problem, step, poses, uncertain)
        assert joint == expected
        assert np.allclose(j, np.stack(after), rtol=1e-10)
        changed += _fim_decision(plain, problem, step, poses, uncertain)[0] != joint
    assert changed >= 1


def test_range_curvature_reaches_the_guarded_costs() -> None:
    """The closed loop's per-slave leaf costs (tree and continuation) carry the curvature weight too."""
    from agents.estimation import information as info

    problem = _problem(2, 3, steps=8)
    planner = FimPlanner(hold_cycles=1, horizon=2, window="soft", penalty=1.0, guard_cycles=3, range_curvature=1.2)
    mission = planner.prepare(problem)
    assert mission.incumbent is not None
    poses, _ = _start(problem)
    information = [np.eye(2) / 50.0**2 for _ in problem.slave_names]
    step = 1
    then = tuple(tuple(int(v) for v in mission.incumbent[k]) for k in range(step + 2, step + 5))
    leaves = _brute_leaves(problem, step, poses, information, horizon=2, then=then, curvature=1.2)
    plain = _brute_leaves(problem, step, poses, information, horizon=2, then=then)
    x, y, heading = (poses[:, c].copy() for c in range(3))
    per_slave, _, _ = planner.leaf_costs(mission, step, x, y, heading, info.sym2(np.stack(information)))
    for (d0, d1), (costs, _) in leaves.items():
        leaf = int(np.ravel_multi_index(d0, (3, 3))) + 9 * int(np.ravel_multi_index(d1, (3, 3)))
        assert np.allclose(per_slave[:, leaf], costs, rtol=1e-10)
    assert any(not np.allclose(leaves[seq][0], plain[seq][0], rtol=1e-6) for seq in leaves)
