"""The torch MDP side against the numpy side: encoder, visited index, batched rollout vs single-agent step."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.planning.planners import master_tracks_m, planning_problem
from agents.planning.policy import (
    StateSpec,
    check_words,
    encode_features,
    pair_geometry,
    policy_rollout,
    state_keys,
)
from eval.scenario import Scenario
from training.config import CostConfig
from training.engine import KERNEL
from training.mdp import TorchEncoder, torch_problem
from training.policy import TabularPolicy, sample_from_cdf
from training.rollout import rollout, trajectory_costs
from training.table import VisitedIndex

SPECS = [
    StateSpec(masters=2, slaves=3),
    StateSpec(masters=3, slaves=2, time_bins=5, steps=20),
    StateSpec(masters=1, slaves=4, heading_bins=8, range_edges_m=(50.0, 300.0, 900.0)),
    StateSpec(masters=3, slaves=4, time_bins=100, steps=100),  # 4.9e16 joint states: exact in int64 only
    StateSpec(masters=4, slaves=24, time_bins=100, steps=100),  # ~1e120: hashed keys of 7 words
]


@pytest.mark.parametrize("spec", SPECS)
def test_torch_encoder_equals_the_numpy_encoder(spec: StateSpec) -> None:
    rng = np.random.default_rng(4)
    n = 4000
    mx, my = rng.uniform(-900, 900, (n, spec.masters)), rng.uniform(-900, 900, (n, spec.masters))
    h = rng.uniform(-20.0, 20.0, (n, spec.masters))
    sx, sy = rng.uniform(-400, 400, spec.slaves), rng.uniform(-400, 400, spec.slaves)
    # boundary cases: a master on a slave, exact range edges
    mx[0, 0], my[0, 0] = sx[0], sy[0]
    mx[1, 0], my[1, 0] = sx[0] + spec.range_edges_m[0], sy[0]
    enc = TorchEncoder(spec)
    tx, ty, th, tsx, tsy = (torch.as_tensor(a) for a in (mx, my, h, sx, sy))
    for step in (0, 7, spec.steps - 1):
        f_np = encode_features(mx, my, h, sx, sy, step, spec)
        np.testing.assert_array_equal(enc.features(tx, ty, th, tsx, tsy, step).numpy(), f_np)
        keys = enc.keys(tx, ty, th, tsx, tsy, step)
        assert keys.dtype == torch.int64
        np.testing.assert_array_equal(keys.numpy(), state_keys(f_np, spec))
        _, words = enc.state_of(th, *enc.geometry(tx, ty, tsx, tsy), step)
        np.testing.assert_array_equal(words.numpy(), check_words(f_np, spec))
    r_np, c_np = pair_geometry(mx, my, sx, sy, spec)
    r_t, c_t = enc.geometry(tx, ty, tsx, tsy)
    np.testing.assert_allclose(r_t.numpy(), r_np, rtol=1e-15)
    np.testing.assert_allclose(c_t.numpy(), c_np, rtol=1e-12, atol=1e-15)


def test_visited_index_inserts_once_and_grows() -> None:
    idx = VisitedIndex(runs=2, capacity=2)
    keys = torch.tensor([[5, 3, 5, 9], [1, 1, 1, 1]])
    idx.insert(keys)
    assert idx.counts.tolist() == [3, 1] and idx.capacity >= 3
    rows = idx.lookup(torch.tensor([[3, 5, 9, 4], [1, 3, 5, 9]]))
    assert rows[0, 3] == 0 and rows[1, 1:].tolist() == [0, 0, 0]
    assert sorted(rows[0, :3].tolist()) == [1, 2, 3] and rows[1, 0] == 1
    before = idx.lookup(torch.tensor([[3, 5, 9]]).expand(2, -1).contiguous()).clone()
    idx.insert(torch.tensor([[7, 3], [2, 2]]), active=torch.tensor([True, False]))
    assert idx.counts.tolist() == [4, 1]
    after = idx.lookup(torch.tensor([[3, 5, 9, 7]]).expand(2, -1).contiguous())
    assert torch.equal(after[0, :3], before[0]) and after[0, 3] == 4  # rows never move
    assert after[1].tolist() == [0, 0, 0, 0]


def test_inverse_cdf_sampling_matches_the_probabilities_chi_square() -> None:
    probs = torch.tensor([[0.1, 0.2, 0.3, 0.4, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5]], dtype=torch.float64)
    cdf = torch.cumsum(probs, -1)
    cdf[:, -1] = 2.0
    n = 40_000
    g = torch.Generator().manual_seed(1)
    u = torch.rand((n, 2), generator=g, dtype=torch.float64)
    a = sample_from_cdf(cdf.expand(n, -1, -1).contiguous(), u)
    for m in range(2):
        counts = torch.bincount(a[:, m], minlength=7).double()
        expected = probs[m] * n
        support = expected > 0
        assert counts[~support].sum() == 0
        chi2 = (((counts - expected) ** 2)[support] / expected[support]).sum().item()
        assert chi2 < 16.27  # 99.9 % quantile of χ² with ≤ 3 degrees of freedom


def _trained_like_policy(spec: StateSpec, runs: int, seed: int) -> TabularPolicy:
    """A tabular policy with many random rows (keys drawn from the joint space)."""
    pol = TabularPolicy(spec, runs, 7, 3)
    g = torch.Generator().manual_seed(seed)
    keys = torch.randint(0, spec.size, (runs, 20_000), generator=g)
    pol.insert(keys, torch.ones(runs, dtype=torch.bool))
    pol.table = torch.distributions.Dirichlet(torch.ones(7, dtype=torch.float64)).sample(pol.table.shape[:3])
    pol.refresh()
    return pol


def test_batched_greedy_rollout_equals_the_single_agent_step(paper: Scenario) -> None:
    problem = planning_problem(paper.mission, paper.masters, paper.slaves, paper.mdp)
    spec = StateSpec(masters=2, slaves=3)
    tp, enc = torch_problem(problem), TorchEncoder(spec)
    pol = _trained_like_policy(spec, runs=3, seed=0)
    batch = rollout(tp, enc, pol, runs=3, samples=1, uniforms=None, engine=KERNEL)
    for run in range(3):
        plan = batch.actions[:, run, 0].numpy()
        pos, head = master_tracks_m(problem, plan)  # the numpy single-agent path (agents.models.kinematics)
        np.testing.assert_allclose(batch.x_m[:, run, 0].numpy(), pos[:, :, 0].T, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.y_m[:, run, 0].numpy(), pos[:, :, 1].T, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.heading_rad[:, run, 0].numpy(), head.T, rtol=0, atol=1e-12)
        exported = pol.export(run, problem.actions_rps, {})
        np.testing.assert_array_equal(policy_rollout(problem, exported).plan, plan)


def test_sampled_rollout_replays_on_the_single_agent_step(paper: Scenario) -> None:
    problem = planning_problem(paper.mission, paper.masters, paper.slaves, paper.mdp)
    spec = StateSpec(masters=2, slaves=3)
    tp, enc = torch_problem(problem), TorchEncoder(spec)
    pol = _trained_like_policy(spec, runs=2, seed=1)
    u = torch.rand((problem.steps, 2, 5, 2), generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    batch = rollout(tp, enc, pol, runs=2, samples=5, uniforms=u, engine=KERNEL)
    r1, r2 = trajectory_costs(tp, enc, batch, CostConfig(kind="paper"), KERNEL)
    for run in range(2):
        for sample in range(5):
            plan = batch.actions[:, run, sample].numpy()
            pos, head = master_tracks_m(problem, plan)
            np.testing.assert_allclose(batch.x_m[:, run, sample].numpy(), pos[:, :, 0].T, atol=1e-9)
            keys = [
                state_keys(
                    encode_features(
                        pos[:, k, 0], pos[:, k, 1], head[:, k], problem.slave_nodes_m[:, k, 0],
                        problem.slave_nodes_m[:, k, 1], k, spec,
                    ),
                    spec,
                )
                for k in range(problem.steps)
            ]
            np.testing.assert_array_equal(batch.states[:, run, sample].numpy(), keys)
    assert r1.shape == r2.shape == (2, 5) and torch.isfinite(r1).all()
