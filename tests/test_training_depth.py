"""CE training between vehicles at different depths: the costs see slant ranges, alike in every engine.

On ``thermocline`` (surface masters, slaves 200–400 m down) the window and the information of every range
are computed from √(dx² + dy² + dz²); the expected values here are built from the scenario's own depths
with plain numpy, and the kernel, torch and the reference CE must train alike.  A flat scenario carries no
depth at all, so its costs are the horizontal ones bit for bit.
"""

from __future__ import annotations

import dataclasses

import msgspec
import numpy as np
import pytest
import torch

from agents.planning.planners import master_tracks_m
from eval.scenario import Scenario, load_scenario
from training import reference
from training.ce import CETrainer, torch_seed
from training.config import CostConfig
from training.cost import depth_offsets_m, node_costs
from training.cost_information import InformationModel, information_model, trace_costs
from training.engine import KERNEL, TORCH_CPU, Engine
from training.feasibility import window_violation_m
from training.job import training_problem
from training.mdp import torch_problem

SEED, ITERATIONS = 3, 3


@pytest.fixture(scope="module")
def thermocline() -> Scenario:
    """The embedded 3-D scenario, a short mission (every slave at a constant depth)."""
    sc = load_scenario("thermocline")
    return msgspec.structs.replace(sc, mission=msgspec.structs.replace(sc.mission, steps=30))


def _plan(problem: object, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, problem.actions_rps.size, size=(problem.steps, len(problem.master_names)))  # type: ignore[attr-defined]


def _slant_by_hand(sc: Scenario, problem: object, plan: np.ndarray) -> np.ndarray:
    """Slant ranges (N+1, M, S) from the planned tracks and the scenario's depths, in plain numpy."""
    masters, _ = master_tracks_m(problem, plan)  # type: ignore[arg-type]
    slaves = problem.slave_nodes_m  # type: ignore[attr-defined]
    dz = np.array([[s.depth_m - m.depth_m for s in sc.slaves] for m in sc.masters])  # (M, S)
    d = masters[:, None, :, :] - slaves[None, :, :, :]  # (M, S, N+1, 2)
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + dz[:, :, None] ** 2).transpose(2, 0, 1)


def test_flat_scenario_has_no_depth(paper: Scenario) -> None:
    problem, _ = training_problem(paper)
    assert depth_offsets_m(problem) is None
    assert torch_problem(problem).depth_m is None
    assert information_model(problem).depth_at(5) is None


def test_depth_offsets_are_the_scenario_depths(thermocline: Scenario) -> None:
    problem, _ = training_problem(thermocline)
    depth = depth_offsets_m(problem)
    assert depth is not None and depth.shape == (31, 2, 3)
    np.testing.assert_array_equal(depth[7], [[200.0, 300.0, 400.0], [200.0, 300.0, 400.0]])


def test_window_violation_uses_slant_ranges(thermocline: Scenario) -> None:
    problem, _ = training_problem(thermocline)
    plan = _plan(problem)
    cost = thermocline.cost
    slant = _slant_by_hand(thermocline, problem, plan)[1:]
    want = np.maximum(np.maximum(cost.r_min_m - slant, slant - cost.r_fit_m), 0.0)
    np.testing.assert_allclose(window_violation_m(problem, plan, cost), want, rtol=1e-12, atol=1e-9)
    d = master_tracks_m(problem, plan)[0][:, None, 1:] - problem.slave_nodes_m[None, :, 1:]  # (M, S, N, 2)
    flat = np.hypot(d[..., 0], d[..., 1]).transpose(2, 0, 1)
    assert (slant > flat).all()
    flat_violation = np.maximum(np.maximum(cost.r_min_m - flat, flat - cost.r_fit_m), 0.0)
    assert np.abs(want - flat_violation).max() > 10.0  # the depths matter to the verdict


def test_information_of_a_slant_range_by_hand(thermocline: Scenario) -> None:
    """J⁺ = (Q + J⁻¹)⁻¹ + Σ_i (dx, dy)(dx, dy)ᵀ / (σ² (dx² + dy² + dz²)), by 2×2 matrices."""
    problem, _ = training_problem(thermocline)
    model = information_model(problem)
    plan = _plan(problem, 1)
    masters, _ = master_tracks_m(problem, plan)  # (M, N+1, 2)
    mx, my = masters[:, :, 0].T[:, None, :], masters[:, :, 1].T[:, None, :]  # (N+1, 1, M)
    sx, sy = problem.slave_nodes_m[:, :, 0].T, problem.slave_nodes_m[:, :, 1].T
    got = trace_costs(mx, my, sx, sy, model)[:, 0]
    sigma2 = 1.0 / model.weights_per_m2[0]
    dz = np.array([[s.depth_m - m.depth_m for s in thermocline.slaves] for m in thermocline.masters])
    for k in (1, 2, 5, 17):
        total = sum(np.trace(np.linalg.inv(_info_at(model, problem, masters, dz, sigma2, j, k))) for j in range(3))
        assert got[k - 1] == pytest.approx(total, rel=1e-10)
    assert not np.allclose(got, trace_costs(mx, my, sx, sy, _flat(model))[:, 0])


def _info_at(model: object, problem: object, masters: np.ndarray, dz: np.ndarray, sigma2: float, j: int, k: int) -> np.ndarray:
    info = np.diag(model.initial_m2[j, [0, 2]])  # type: ignore[attr-defined]
    for n in range(1, k + 1):
        a, b, c = model.process_m2[n - 1, j]  # type: ignore[attr-defined]
        info = np.linalg.inv(np.linalg.inv(info) + np.array([[a, b], [b, c]]))
        for i in range(masters.shape[0]):
            d = problem.slave_nodes_m[j, n] - masters[i, n]  # type: ignore[attr-defined]
            info = info + np.outer(d, d) / (sigma2 * (d @ d + dz[i, j] ** 2))
    return info


def _flat(model: InformationModel) -> InformationModel:
    """``model`` with its depths dropped (the horizontal information)."""
    return dataclasses.replace(model, depth_m=np.zeros((0, 0, 0)))


@pytest.mark.parametrize(("kind", "window", "elite_window"), [("paper", "auto", 0), ("information", "auto", 0), ("information", "hard", 12), ("information", "soft", 12)])
@pytest.mark.parametrize("engine", [KERNEL, TORCH_CPU], ids=["kernel", "torch"])
def test_engines_train_as_the_reference_in_3d(
    thermocline: Scenario, kind: str, window: str, elite_window: int, engine: Engine
) -> None:
    """Every engine trains as the reference: both costs, both windows, whole-trajectory and windowed elites."""
    cost = msgspec.structs.replace(thermocline.cost, kind=kind, window=window, r_fit_m=600.0)  # violations to rank
    training = msgspec.structs.replace(thermocline.training, elite_window=elite_window)
    sc = msgspec.structs.replace(thermocline, cost=cost, training=training)
    problem, spec = training_problem(sc)
    policy = reference.ReferencePolicy(spec.masters, int(problem.actions_rps.size))
    trainer = CETrainer(problem, spec, sc.cost, sc.training, [SEED], engine)
    g = torch.Generator().manual_seed(torch_seed(SEED))
    shape = (problem.steps, sc.training.samples, len(problem.master_names))
    for m in range(ITERATIONS):
        u = torch.rand(shape, generator=g, dtype=torch.float64).numpy()
        ref = reference.ce_iteration(problem, spec, sc.cost, sc.training, policy, u, m)
        row = trainer.step()[0]
        assert row is not None
        for name, want in ref.history.items():
            assert row[name] == pytest.approx(want, rel=1e-12, abs=1e-12), (m, name)
        keys, probs = policy.sorted()
        got = trainer.export(0)
        np.testing.assert_array_equal(got.keys, keys)  # type: ignore[union-attr]
        np.testing.assert_allclose(got.probs, probs, rtol=1e-12, atol=0.0)  # type: ignore[union-attr]


def test_reference_costs_are_slant(thermocline: Scenario) -> None:
    """The reference's R² of one iteration equals eq. (17) on slant ranges computed by hand."""
    sc = msgspec.structs.replace(thermocline, cost=CostConfig(kind="paper", r_fit_m=500.0))
    problem, spec = training_problem(sc)
    policy = reference.ReferencePolicy(spec.masters, int(problem.actions_rps.size))
    u = np.random.default_rng(0).random((problem.steps, sc.training.samples, 2))
    it = reference.ce_iteration(problem, spec, sc.cost, sc.training, policy, u, 0)
    plan = it.actions[:, 0]  # (N, M): trajectory 0
    slant = _slant_by_hand(sc, problem, plan)
    cos = np.zeros((problem.steps, 1, 3))  # R² does not read the angle
    _, r2 = node_costs(slant[1:], cos, spec.pairs, sc.cost)
    np.testing.assert_allclose(it.distance_cost[:, 0], r2, rtol=1e-12)
    assert r2.sum() > 0.0
