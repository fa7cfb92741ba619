"""The compiled CPU rollout (``training.kernel``) against the numpy agent equations and the torch engine."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from agents.models.kinematics import advance_pose
from agents.planning.planners import PlanningProblem, planning_problem
from agents.planning.policy import StateSpec, check_words, encode_features, pair_geometry, state_keys
from agents.planning.state import NO_KEY
from common.errors import BadInput
from eval.scenario import Scenario
from training.config import CostConfig
from training.cost import node_costs
from training.engine import KERNEL, TORCH_CPU, Engine
from training.mdp import TorchEncoder, TorchProblem, torch_problem
from training.policy import TabularPolicy
from training.rollout import Rollouts, node_costs_of, rollout

RUNS, SAMPLES, ACTIONS = 2, 24, 7


def _problem(paper: Scenario, actions: int = ACTIONS) -> PlanningProblem:
    problem = planning_problem(paper.mission, paper.masters, paper.slaves, paper.mdp)
    rates = np.linspace(-0.05, 0.05, actions)
    return replace(problem, actions_rps=rates)


def _visited_policy(problem: PlanningProblem, spec: StateSpec, seed: int) -> TabularPolicy:
    """A policy whose table holds the states a uniform policy visits (so most look-ups hit), Dirichlet rows."""
    tp, enc = torch_problem(problem), TorchEncoder(spec)
    pol = TabularPolicy(spec, RUNS, ACTIONS, ACTIONS // 2)
    g = torch.Generator().manual_seed(seed)
    u = torch.rand((problem.steps, RUNS, SAMPLES, spec.masters), generator=g, dtype=torch.float64)
    batch = rollout(tp, enc, pol, RUNS, SAMPLES, u, engine=TORCH_CPU)
    keys = batch.states.movedim(0, 2).reshape(RUNS, -1)
    pol.insert(keys.contiguous(), torch.ones(RUNS, dtype=torch.bool))
    dirichlet = torch.distributions.Dirichlet(torch.ones(ACTIONS, dtype=torch.float64))
    torch.manual_seed(seed)
    pol.table = dirichlet.sample(pol.table.shape[:3])
    pol.refresh()
    return pol


def _paper_setup(
    paper: Scenario, policy_seed: int, uniform_seed: int, time_bins: int = 1
) -> tuple[TorchProblem, TorchEncoder, TabularPolicy, torch.Tensor]:
    """The paper's problem with 7 actions, a visited-state policy and the uniforms of a sampled rollout."""
    problem = _problem(paper)
    spec = StateSpec(masters=2, slaves=3, time_bins=time_bins, steps=problem.steps)
    pol = _visited_policy(problem, spec, seed=policy_seed)
    g = torch.Generator().manual_seed(uniform_seed)
    u = torch.rand((problem.steps, RUNS, SAMPLES, 2), generator=g, dtype=torch.float64)
    return torch_problem(problem), TorchEncoder(spec), pol, u


def _numpy_rollout(
    problem: PlanningProblem, spec: StateSpec, pol: TabularPolicy, samples: int, u: torch.Tensor | None
) -> dict[str, np.ndarray]:
    """Every trajectory stepped with the agents' numpy equations; rows and CDFs read from the torch table."""
    t, m, n = RUNS * samples, spec.masters, problem.steps
    x = np.tile(problem.master_starts_m[:, 0], (t, 1))
    y = np.tile(problem.master_starts_m[:, 1], (t, 1))
    h = np.tile(problem.master_headings_rad.astype(float), (t, 1))
    sx, sy = problem.slave_nodes_m[:, :, 0], problem.slave_nodes_m[:, :, 1]
    cdf = pol.cdf_flat.numpy().reshape(-1, m, ACTIONS)
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("states", "words", "actions", "x", "y", "h", "ranges", "cos")}
    for k in range(n + 1):
        ranges, cos_abs = pair_geometry(x, y, sx[:, k], sy[:, k], spec)
        out["ranges"].append(ranges)
        out["cos"].append(cos_abs)
        for name, value in (("x", x), ("y", y), ("h", h)):
            out[name].append(value)
        if k == n:
            break
        keys = state_keys(encode_features(x, y, h, sx[:, k], sy[:, k], k, spec), spec)
        words = check_words(encode_features(x, y, h, sx[:, k], sy[:, k], k, spec), spec)
        state_words = torch.as_tensor(words).view(RUNS, samples, spec.stored_words)
        rows = pol.flat_rows(torch.as_tensor(keys).view(RUNS, samples), state_words).numpy()
        if u is None:
            a = pol.greedy_flat.numpy()[rows]
        else:
            a = (cdf[rows] <= u[k].reshape(t, m, 1).numpy()).sum(axis=-1)  # searchsorted(right=True)
        out["states"].append(keys)
        out["words"].append(words)
        out["actions"].append(a)
        x, y, h = advance_pose(x, y, h, problem.master_speeds_mps, problem.actions_rps[a], problem.dt_s)
    return {k: np.stack(v) for k, v in out.items()}


def _as_numpy(batch: Rollouts, samples: int) -> dict[str, np.ndarray]:
    t = RUNS * samples
    n1 = batch.ranges_m.shape[0]
    assert batch.words is not None
    return {
        "states": batch.states.reshape(-1, t).numpy(),
        "words": batch.words.reshape(batch.words.shape[0], t, batch.words.shape[-1]).numpy(),
        "actions": batch.actions.reshape(-1, t, batch.actions.shape[-1]).numpy(),
        "x": batch.x_m.reshape(n1, t, -1).numpy(),
        "y": batch.y_m.reshape(n1, t, -1).numpy(),
        "h": batch.heading_rad.reshape(n1, t, -1).numpy(),
        "ranges": batch.ranges_m.numpy(),
        "cos": batch.cos_abs.numpy(),
    }


@pytest.mark.parametrize("time_bins", [1, 100])
@pytest.mark.parametrize("sampled", [True, False])
def test_kernel_rollout_is_bit_identical_to_the_numpy_agent_equations(
    paper: Scenario, time_bins: int, sampled: bool
) -> None:
    problem = _problem(paper)
    spec = StateSpec(masters=2, slaves=3, time_bins=time_bins, steps=problem.steps)
    pol = _visited_policy(problem, spec, seed=11 + time_bins)
    samples = SAMPLES if sampled else 1
    g = torch.Generator().manual_seed(12)
    u = torch.rand((problem.steps, RUNS, samples, 2), generator=g, dtype=torch.float64) if sampled else None
    got = _as_numpy(rollout(torch_problem(problem), TorchEncoder(spec), pol, RUNS, samples, u, engine=KERNEL), samples)
    ref = _numpy_rollout(problem, spec, pol, samples, u)
    for name in ref:
        assert got[name].shape == ref[name].shape, name
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
    hit = pol.index.lookup(torch.as_tensor(ref["states"]).T.reshape(RUNS, -1).contiguous()) > 0  # exact keys
    assert 0.01 < hit.double().mean() < 0.99  # the table is exercised: hits and misses both


def test_kernel_and_torch_engines_agree(paper: Scenario) -> None:
    """The engines differ only in cos/sin's last bit (torch's vectorised ones): the same states and actions."""
    tp, enc, pol, u = _paper_setup(paper, policy_seed=5, uniform_seed=6, time_bins=10)
    a = rollout(tp, enc, pol, RUNS, SAMPLES, u, engine=KERNEL)
    b = rollout(tp, enc, pol, RUNS, SAMPLES, u, engine=TORCH_CPU)
    assert torch.equal(a.states, b.states) and torch.equal(a.actions, b.actions)
    torch.testing.assert_close(a.x_m, b.x_m, rtol=0, atol=1e-9)
    torch.testing.assert_close(a.ranges_m, b.ranges_m, rtol=0, atol=1e-9)


@pytest.mark.parametrize("masters, slaves", [(3, 1), (1, 2)])
def test_kernel_handles_other_agent_counts_and_bins(paper: Scenario, masters: int, slaves: int) -> None:
    """Three masters (three pairs) or one (no pair), other slave counts and bins: the spec's sizes, not the paper's."""
    problem = _problem(paper)
    base = problem.master_starts_m
    extra = np.array([[150.0, -80.0]])
    problem = replace(
        problem,
        master_names=tuple(f"m{i}" for i in range(masters)),
        master_starts_m=np.vstack([base, base[:1] + extra])[:masters],
        master_headings_rad=np.append(problem.master_headings_rad, 1.0)[:masters],
        master_speeds_mps=np.append(problem.master_speeds_mps, 2.0)[:masters],
        slave_names=problem.slave_names[:slaves],
        slave_nodes_m=problem.slave_nodes_m[:slaves],
    )
    spec = StateSpec(
        masters=masters, slaves=slaves, heading_bins=8, range_edges_m=(50.0, 300.0, 900.0), time_bins=4, steps=problem.steps
    )
    pol = _visited_policy(problem, spec, seed=9)
    u = torch.rand((problem.steps, RUNS, SAMPLES, masters), generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    tp, enc = torch_problem(problem), TorchEncoder(spec)
    batch = rollout(tp, enc, pol, RUNS, SAMPLES, u, engine=KERNEL, cost=paper.cost)
    got = _as_numpy(batch, SAMPLES)
    ref = _numpy_rollout(problem, spec, pol, SAMPLES, u)
    for name in ref:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
    assert batch.node_costs is not None
    for a, b in zip(batch.node_costs, node_costs_of(tp, enc, batch, paper.cost, TORCH_CPU), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-14, atol=0.0)


def test_engine_is_chosen_and_checked_once() -> None:
    assert Engine.choose() == KERNEL and Engine.choose("auto", "cpu").compiled
    assert Engine.choose("torch") == TORCH_CPU and not TORCH_CPU.compiled
    with pytest.raises(BadInput, match="engine: 'numba'"):
        Engine.choose("numba")
    with pytest.raises(BadInput, match="CPU only"):
        Engine("kernel", torch.device("meta"))


@pytest.mark.parametrize(
    "cost",
    [
        CostConfig(kind="paper"),
        CostConfig(kind="paper", c1=20.0, c2=70.0, r_max_m=1500.0, exponent_clip=30.0),
        CostConfig(kind="paper", angle_quality="sine", k=3.0),
    ],
)
def test_kernel_costs_equal_the_cost_equations(cost: CostConfig) -> None:
    """Eqs. (16)–(18) compiled against ``training.cost.node_costs`` (numpy), edge cases included."""
    spec = StateSpec(masters=3, slaves=2)
    rng = np.random.default_rng(3)
    n, t = 40, 50
    ranges = rng.uniform(0.0, 2200.0, (n + 1, t, 3, 2))
    ranges[:, :5] = rng.choice([0.0, 99.9, 100.0, 700.0, 700.1, 1500.0, 1500.1, 5000.0], (n + 1, 5, 3, 2))
    ranges[:, 10:20] = rng.uniform(100.0, 700.0, (n + 1, 10, 3, 2))  # inside the band: no distance cost
    ranges[3, 7, 1, 0] = np.nan  # a broken geometry costs +inf
    cos_abs = rng.uniform(0.0, 1.0, (n + 1, t, 3, 2))
    cos_abs[:, :4] = rng.choice([0.0, 0.5, 1.0], (n + 1, 4, 3, 2))
    batch = Rollouts(
        torch.zeros((n, 1, t), dtype=torch.long), torch.zeros((n, 1, t, 3), dtype=torch.long), *(torch.zeros(0),) * 3,
        torch.as_tensor(ranges), torch.as_tensor(cos_abs),
    )  # fmt: skip
    r1, r2 = node_costs_of(SimpleNamespace(steps=n, depth_m=None), TorchEncoder(spec), batch, cost, engine=KERNEL)  # type: ignore[arg-type]
    with np.errstate(invalid="ignore", divide="ignore"):
        ref1, ref2 = node_costs(ranges[1:], cos_abs[1:], spec.pairs, cost)
    for got_t, ref in ((r1, ref1), (r2, ref2)):
        got = got_t.view(n, t).numpy()
        np.testing.assert_array_equal(np.isinf(got), np.isinf(ref))
        np.testing.assert_allclose(got, ref, rtol=1e-14, atol=0.0)  # e^x: the C library's last bit
    assert bool(torch.isinf(r2.view(n, t)[2, 7])) and bool((r2 > 0).any()) and bool((r2 == 0).any())


def test_engines_give_the_same_costs_on_a_rollout(paper: Scenario) -> None:
    tp, enc, pol, u = _paper_setup(paper, policy_seed=4, uniform_seed=3)
    batch = rollout(tp, enc, pol, RUNS, SAMPLES, u, engine=KERNEL)
    for a, b in zip(node_costs_of(tp, enc, batch, paper.cost, KERNEL), node_costs_of(tp, enc, batch, paper.cost, TORCH_CPU), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-14, atol=0.0)


def test_the_hashed_index_finds_what_the_visited_index_finds() -> None:
    from training import kernel
    from training.table import VisitedIndex

    g = torch.Generator().manual_seed(21)
    index = VisitedIndex(3, capacity=16)
    for _ in range(4):  # grows past its capacity; duplicates and known keys among the candidates
        index.insert(torch.randint(0, 5000, (3, 700), generator=g), torch.tensor([True, True, False]))
    size = kernel.hash_size(int(index.counts.max()))
    assert size & (size - 1) == 0 and size >= 2 * (int(index.counts.max()) + 1)
    keys, rows = np.empty((3, size), dtype=np.int64), np.empty((3, size), dtype=np.int64)
    kernel.build_hash(index.sorted_keys.numpy(), index.sorted_rows.numpy(), index.counts.numpy(), keys, rows)
    query = torch.cat([torch.arange(0, 6000), torch.tensor([2**62, 2**63 - 2, NO_KEY])]).expand(3, -1)
    want = index.lookup(query.contiguous()).numpy()
    no_words = np.zeros(0, dtype=np.int64)
    got = np.array(
        [[kernel._row_of(keys, rows, index.words.numpy(), run, int(q), no_words) for q in query[run]] for run in range(3)]
    )
    np.testing.assert_array_equal(got, want)
    assert (want[:2] > 0).sum() > 1000 and (want[2] == 0).all()  # hits in the active runs, none in the frozen one
    assert (want[:, -3:] == 0).all()  # large keys never inserted; NO_KEY (a NaN heading): never visited


@pytest.mark.parametrize("engine", [KERNEL, TORCH_CPU], ids=["kernel", "torch"])
def test_a_costed_rollout_carries_the_node_costs(paper: Scenario, engine: Engine) -> None:
    """Costs computed on the fly (the kernel) or after the rollout (torch) equal ``node_costs_of``."""
    tp, enc, pol, u = _paper_setup(paper, policy_seed=8, uniform_seed=9)
    full = rollout(tp, enc, pol, RUNS, SAMPLES, u, engine=engine)
    lean = rollout(tp, enc, pol, RUNS, SAMPLES, u, keep_positions=False, engine=engine, cost=paper.cost, keep_geometry=False)
    assert full.node_costs is None and lean.node_costs is not None
    for got, want in zip(lean.node_costs, node_costs_of(tp, enc, full, paper.cost, engine), strict=True):
        assert got.shape == (tp.steps, RUNS, SAMPLES) and torch.equal(got, want)
    assert torch.equal(lean.states, full.states) and torch.equal(lean.actions, full.actions)
    if engine.compiled:
        assert lean.ranges_m.numel() == 0 and lean.cos_abs.numel() == 0


def test_the_kernel_counting_update_is_bit_identical_to_torch() -> None:
    """Insertion (new rows in key order, growth), counts and the blend of eq. (25), and the CDF rows."""
    from training.ce import CountingUpdate

    spec = StateSpec(masters=2, slaves=3)
    g = torch.Generator().manual_seed(31)
    pols = [TabularPolicy(spec, 3, 5, 2, capacity=8) for _ in range(2)]
    active = torch.tensor([True, False, True])
    for step, mu1 in enumerate((0.4, 0.3, 0.2, 0.05)):
        keys = torch.randint(0, 900, (3, 600), generator=g)  # repeats, known keys, growth past 8
        keys[0, :6] = torch.tensor([NO_KEY, NO_KEY, -7, 3, 3, 0])  # never inserted: NO_KEY (any negative key)
        actions = torch.randint(0, 5, (3, 600, 2), generator=g)
        for pol, engine in zip(pols, (KERNEL, TORCH_CPU), strict=True):
            CountingUpdate(engine)(pol, keys, actions, active, mu1)
        kern, ref = pols
        assert kern.index.capacity == ref.index.capacity, step
        for a, b in (
            (kern.index.sorted_keys, ref.index.sorted_keys),
            (kern.index.sorted_rows, ref.index.sorted_rows),
            (kern.index.counts, ref.index.counts),
            (kern.table, ref.table),
            (kern.cdf_flat, ref.cdf_flat),
            (kern.greedy_flat, ref.greedy_flat),
        ):
            assert torch.equal(a, b), step
    assert int(ref.index.counts[1]) == 0 and int(ref.index.counts[0]) > 8


def test_kernel_results_do_not_depend_on_the_thread_count(paper: Scenario) -> None:
    from training import kernel

    tp, enc, pol, u = _paper_setup(paper, policy_seed=14, uniform_seed=15, time_bins=10)
    threads = torch.get_num_threads()
    results = []
    try:
        for n in (1, 2):
            torch.set_num_threads(n)
            batch = rollout(tp, enc, pol, RUNS, SAMPLES, u, engine=KERNEL, cost=paper.cost)
            assert batch.node_costs is not None
            results.append([t.clone() for t in (batch.states, batch.actions, batch.x_m, *batch.node_costs)])
    finally:
        torch.set_num_threads(threads)
        kernel.set_threads(threads)
    for a, b in zip(*results, strict=True):
        assert torch.equal(a, b)


def test_the_kernel_window_elite_equals_torchs() -> None:
    from training import kernel
    from training.rollout import window_costs

    g = torch.Generator().manual_seed(40)
    cost = torch.randint(0, 4, (30, 3, 50), generator=g).double()  # many ties
    cost[5, 1, 7], cost[9, 2, :10], cost[9, 2, 3] = torch.nan, torch.inf, torch.nan  # NaN sorts after +inf
    for window, elite in ((1, 5), (4, 8), (12, 50), (45, 7)):  # 45: longer than the 30 nodes
        want = torch.sort(torch.nan_to_num(window_costs(cost, window), nan=torch.inf), dim=2, stable=True).indices[:, :, :elite]
        got = torch.empty_like(want)
        kernel.window_elite(cost.numpy(), window, got.numpy())
        assert torch.equal(got, want), window


def test_kernel_samples_match_the_policy_chi_square(paper: Scenario) -> None:
    """Every state unvisited: each action is drawn from row 0, set to a known distribution per master."""
    problem = _problem(paper)
    spec = StateSpec(masters=2, slaves=3)
    pol = TabularPolicy(spec, 1, ACTIONS, 3)
    probs = torch.tensor(
        [[0.1, 0.2, 0.3, 0.4, 0.0, 0.0, 0.0], [0.0, 0.0, 0.05, 0.0, 0.0, 0.45, 0.5]], dtype=torch.float64
    )
    pol.table[0, 0] = probs
    pol.refresh()
    samples = 400
    u = torch.rand((problem.steps, 1, samples, 2), generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    batch = rollout(torch_problem(problem), TorchEncoder(spec), pol, 1, samples, u, engine=KERNEL)
    n = problem.steps * samples
    for m in range(2):
        counts = torch.bincount(batch.actions[..., m].reshape(-1), minlength=ACTIONS).double()
        expected = probs[m] * n
        support = expected > 0
        assert counts[~support].sum() == 0
        chi2 = (((counts - expected) ** 2)[support] / expected[support]).sum().item()
        assert chi2 < 16.27  # 99.9 % quantile of χ² with ≤ 3 degrees of freedom


def test_the_kernel_keeps_torchs_thread_count() -> None:
    """numba's OpenMP start-up resets the process's OpenMP thread count; ``--threads 1`` must stay 1 thread."""
    import subprocess
    import sys

    code = (
        "import torch, numba\n"
        "torch.set_num_threads(1)\n"
        "from eval.scenario import load_scenario\n"
        "from agents.planning.planners import planning_problem\n"
        "from agents.planning.policy import StateSpec\n"
        "from training.mdp import TorchEncoder, TorchProblem, torch_problem\n"
        "from training.policy import TabularPolicy\n"
        "from training.rollout import rollout\n"
        "from training.engine import KERNEL\n"
        "sc = load_scenario('paper')\n"
        "problem = torch_problem(planning_problem(sc.mission, sc.masters, sc.slaves, sc.mdp))\n"
        "spec = StateSpec(masters=2, slaves=3)\n"
        "rollout(problem, TorchEncoder(spec), TabularPolicy(spec, 1, 7, 3), 1, 4, None, engine=KERNEL)\n"
        "print(torch.get_num_threads(), numba.get_num_threads())\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "1"]


def test_one_master_with_a_broken_range_costs_inf_in_both_engines() -> None:
    spec = StateSpec(masters=1, slaves=2)
    ranges = torch.tensor([[[[300.0, 400.0]]], [[[torch.inf, 200.0]]], [[[250.0, 350.0]]]], dtype=torch.float64)
    ranges = ranges.view(3, 1, 1, 2)
    batch = Rollouts(
        torch.zeros((2, 1, 1), dtype=torch.long), torch.zeros((2, 1, 1, 1), dtype=torch.long), *(torch.zeros(0),) * 3,
        ranges, torch.zeros((3, 1, 0, 2), dtype=torch.float64),
    )  # fmt: skip
    problem = SimpleNamespace(steps=2, depth_m=None)
    kern = node_costs_of(problem, TorchEncoder(spec), batch, CostConfig(kind="paper"), KERNEL)  # type: ignore[arg-type]
    ref = node_costs_of(problem, TorchEncoder(spec), batch, CostConfig(kind="paper"), TORCH_CPU)  # type: ignore[arg-type]
    assert torch.equal(kern[0], ref[0]) and kern[0].view(-1).tolist() == [float("inf"), 0.0]


def test_a_rollout_with_the_wrong_run_count_is_refused(paper: Scenario) -> None:
    problem = _problem(paper)
    spec = StateSpec(masters=2, slaves=3)
    pol = TabularPolicy(spec, 1, ACTIONS, 3)
    for engine in (KERNEL, TORCH_CPU):
        with pytest.raises(ValueError, match="1 runs"):
            rollout(torch_problem(problem), TorchEncoder(spec), pol, 4, 2, None, engine=engine)
