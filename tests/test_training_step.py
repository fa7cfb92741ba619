"""The fast torch rollout step (``StepWorkspace``, ``RolloutBuffers``) against the plain torch encoder path."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.models.kinematics import advance_pose
from agents.planning.planners import planning_problem
from agents.planning.policy import StateSpec
from agents.planning.state import NO_KEY
from eval.scenario import Scenario
from training.engine import KERNEL, TORCH_CPU, Engine
from training.mdp import TorchEncoder, TorchProblem, torch_problem
from training.policy import TabularPolicy
from training.rollout import RolloutBuffers, Rollouts, rollout

SPECS = [
    StateSpec(masters=2, slaves=3),
    StateSpec(masters=2, slaves=3, time_bins=100, steps=100),
    StateSpec(masters=3, slaves=2, time_bins=5, steps=20),
    StateSpec(masters=1, slaves=4, heading_bins=8, range_edges_m=(50.0, 300.0, 900.0)),
    StateSpec(masters=3, slaves=4, time_bins=100, steps=100),  # 4.9e16 joint states: exact in int64 only
    StateSpec(masters=2, slaves=12, time_bins=100, steps=100),  # 2.2e21: hashed keys of 2 words
    StateSpec(masters=4, slaves=24, time_bins=100, steps=100),  # ~1e120: 7 words
]


def _masters(spec: StateSpec, n: int, seed: int) -> tuple[torch.Tensor, ...]:
    rng = np.random.default_rng(seed)
    mx, my = rng.uniform(-900, 900, (n, spec.masters)), rng.uniform(-900, 900, (n, spec.masters))
    h = rng.uniform(-40.0, 40.0, (n, spec.masters))
    h[:40] = (np.arange(40) - 20)[:, None] * (2.0 * math.pi / spec.heading_bins)  # on bin edges, negative too
    h[40] = -0.0
    sx, sy = rng.uniform(-400, 400, spec.slaves), rng.uniform(-400, 400, spec.slaves)
    mx[0, 0], my[0, 0] = sx[0], sy[0]  # a master on a slave
    mx[1, 0], my[1, 0] = sx[0] + spec.range_edges_m[0], sy[0]  # exactly on a range edge
    return tuple(torch.as_tensor(a) for a in (mx, my, h, sx, sy))


@pytest.mark.parametrize("spec", SPECS)
def test_workspace_geometry_and_keys_are_bit_identical_to_the_encoder(spec: StateSpec) -> None:
    n = 3000
    mx, my, h, sx, sy = _masters(spec, n, 5)
    enc = TorchEncoder(spec)
    ws = enc.workspace(n)
    r_ref, c_ref = enc.geometry(mx, my, sx, sy)
    ranges = torch.empty_like(r_ref)
    cos_abs = torch.empty_like(c_ref)
    ws.geometry(mx.unsqueeze(-1), my.unsqueeze(-1), sx, sy, ranges, cos_abs)
    assert torch.equal(ranges, r_ref) and torch.equal(cos_abs, c_ref)
    # exact bin edges in the geometry itself: every range edge and every |cos| threshold
    edges = torch.tensor(spec.range_edges_m, dtype=torch.float64)
    thresholds = enc.cos_thresholds
    ranges[: edges.numel(), 0, 0] = edges
    ranges[edges.numel() : 2 * edges.numel(), 0, 0] = torch.nextafter(edges, torch.zeros_like(edges))
    if cos_abs.shape[1]:
        cos_abs[: thresholds.numel(), 0, 0] = thresholds
        cos_abs[thresholds.numel() : 2 * thresholds.numel(), 0, 0] = torch.nextafter(thresholds, torch.ones_like(thresholds))
        cos_abs[-1, 0, 0], cos_abs[-2, 0, 0] = 0.0, 1.0
    ranges[-1, 0, 0] = 0.0
    h[-1, 0] = torch.nan  # a NaN heading: NO_KEY in both
    keys = torch.empty(n, dtype=torch.long)
    words = torch.empty((n, spec.stored_words), dtype=torch.long)
    for step in (0, 3, spec.steps - 1):
        ref, ref_words = enc.state_of(h, ranges, cos_abs, step)
        ws.keys(h.unsqueeze(-1), ranges.unsqueeze(-1), cos_abs.unsqueeze(-1), ws.phase_offset(step), keys, words)
        assert torch.equal(keys, ref) and torch.equal(words, ref_words)
        assert (keys[:-1] >= 0).all() and keys[-1] == NO_KEY


def _reference_rollout(
    problem: TorchProblem, encoder: TorchEncoder, policy: TabularPolicy, runs: int, samples: int, u: torch.Tensor | None
) -> tuple[torch.Tensor, ...]:
    """The plain per-step path: ``TorchEncoder.geometry`` / ``keys_of``, ``policy.act``, ``advance_pose``."""
    t, m, n = runs * samples, problem.masters, problem.steps
    x = problem.start_x_m.expand(t, m).clone()
    y = problem.start_y_m.expand(t, m).clone()
    h = problem.heading_rad.expand(t, m).clone()
    xs, ys, hs, states, actions = [x], [y], [h], [], []
    rs: list[torch.Tensor] = []
    cs: list[torch.Tensor] = []
    for k in range(n):
        r, c = encoder.geometry(x, y, problem.slave_x_m[k], problem.slave_y_m[k])
        state = encoder.keys_of(h, r, c, k).view(runs, samples)
        a = policy.act(state, None if u is None else u[k].reshape(t, m))
        x, y, h = advance_pose(x, y, h, problem.speed_mps, problem.actions_rps.take(a), problem.dt_s, xp=torch)
        xs.append(x)
        ys.append(y)
        hs.append(h)
        states.append(state)
        actions.append(a.view(runs, samples, m))
        rs.append(r)
        cs.append(c)
    r, c = encoder.geometry(x, y, problem.slave_x_m[n], problem.slave_y_m[n])
    rs.append(r)
    cs.append(c)
    shape = (n + 1, runs, samples, m)
    return (
        torch.stack(states),
        torch.stack(actions),
        torch.stack(xs).view(shape),
        torch.stack(ys).view(shape),
        torch.stack(hs).view(shape),
        torch.stack(rs),
        torch.stack(cs),
    )


def _policy(spec: StateSpec, runs: int, seed: int) -> TabularPolicy:
    pol = TabularPolicy(spec, runs, 7, 3)
    g = torch.Generator().manual_seed(seed)
    keys = torch.randint(0, spec.size, (runs, 20_000), generator=g)
    pol.insert(keys, torch.ones(runs, dtype=torch.bool))
    pol.table = torch.distributions.Dirichlet(torch.ones(7, dtype=torch.float64)).sample(pol.table.shape[:3])
    pol.refresh()
    return pol


def _equal(batch: Rollouts, ref: tuple[torch.Tensor, ...]) -> None:
    got = (batch.states, batch.actions, batch.x_m, batch.y_m, batch.heading_rad, batch.ranges_m, batch.cos_abs)
    for name, a, b in zip(("states", "actions", "x", "y", "heading", "ranges", "cos"), got, ref, strict=True):
        assert a.shape == b.shape and torch.equal(a, b), name


@pytest.mark.parametrize("time_bins", [1, 100])
def test_tabular_rollout_is_bit_identical_to_the_plain_step(paper: Scenario, time_bins: int) -> None:
    problem = planning_problem(paper.mission, paper.masters, paper.slaves, paper.mdp)
    spec = StateSpec(masters=2, slaves=3, time_bins=time_bins, steps=problem.steps)
    tp, enc = torch_problem(problem), TorchEncoder(spec)
    pol = _policy(spec, runs=2, seed=3)
    u = torch.rand((problem.steps, 2, 6, 2), generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    _equal(rollout(tp, enc, pol, 2, 6, u, engine=TORCH_CPU), _reference_rollout(tp, enc, pol, 2, 6, u))
    _equal(rollout(tp, enc, pol, 2, 1, None, engine=TORCH_CPU), _reference_rollout(tp, enc, pol, 2, 1, None))


@pytest.mark.parametrize("engine", [TORCH_CPU, KERNEL], ids=["torch", "kernel"])
def test_reused_buffers_give_the_same_rollouts_as_fresh_ones(paper: Scenario, engine: Engine) -> None:
    problem = planning_problem(paper.mission, paper.masters, paper.slaves, paper.mdp)
    spec = StateSpec(masters=2, slaves=3)
    tp, enc = torch_problem(problem), TorchEncoder(spec)
    buffers = RolloutBuffers(tp, enc, 2, 4)
    for seed in (5, 6):
        pol = _policy(spec, runs=2, seed=seed)
        u = torch.rand((problem.steps, 2, 4, 2), generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
        reused = rollout(tp, enc, pol, 2, 4, u, keep_positions=False, buffers=buffers, engine=engine)
        fresh = rollout(tp, enc, pol, 2, 4, u, keep_positions=True, engine=engine)
        assert reused.ranges_m.data_ptr() == buffers.ranges.data_ptr()
        for a, b in ((reused.states, fresh.states), (reused.actions, fresh.actions)):
            assert torch.equal(a, b)
        assert torch.equal(reused.ranges_m, fresh.ranges_m) and torch.equal(reused.cos_abs, fresh.cos_abs)
    other = rollout(tp, enc, _policy(spec, 1, 7), 1, 3, u[:, :1, :3], buffers=buffers, engine=engine)  # fresh buffers
    assert other.ranges_m.data_ptr() != buffers.ranges.data_ptr()


def test_uniforms_drawn_into_a_reused_buffer_equal_fresh_draws(paper: Scenario) -> None:
    from agents.planning.policy import state_spec
    from training.ce import CETrainer

    problem = planning_problem(paper.mission, paper.masters, paper.slaves, paper.mdp)
    spec = state_spec(paper.mdp, len(paper.masters), len(paper.slaves), paper.mission.steps)
    a, b = (CETrainer(problem, spec, paper.cost, paper.training, [3, 4]) for _ in range(2))
    a.status[1].stopped = b.status[1].stopped = True
    buffer = torch.full((problem.steps, 2, paper.training.samples, 2), 7.0, dtype=torch.float64)
    for _ in range(2):
        fresh, reused = a.draw_uniforms(), b.draw_uniforms(buffer)
        assert reused.data_ptr() == buffer.data_ptr() and torch.equal(fresh, reused)
        assert torch.equal(fresh[:, 1], torch.zeros_like(fresh[:, 1]))


def test_merge_sorted_equals_a_stable_sort_of_the_concatenation() -> None:
    from training.table import merge_sorted

    g = torch.Generator().manual_seed(8)
    for c, k in ((1, 1), (16, 5), (300, 40), (64, 200)):
        pool = torch.randperm(4 * (c + k), generator=g)[: 2 * (c + k)].double().view(2, -1)
        old = torch.sort(pool[:, :c], dim=1).values
        new = torch.sort(pool[:, c:], dim=1).values
        old[:, c - c // 3 :] = torch.inf  # padding, as in the visited index
        new[0, k - k // 2 :] = torch.inf
        rows_old = torch.where(torch.isfinite(old), torch.randint(1, 99, old.shape, generator=g), 0)
        rows_new = torch.where(torch.isfinite(new), torch.randint(1, 99, new.shape, generator=g), 0)
        keys_cat, rows_cat = torch.cat([old, new], 1), torch.cat([rows_old, rows_new], 1)
        order = torch.sort(keys_cat, dim=1, stable=True).indices
        keys, rows = merge_sorted(old, rows_old, new, rows_new)
        assert torch.equal(keys, keys_cat.gather(1, order)) and torch.equal(rows, rows_cat.gather(1, order))
