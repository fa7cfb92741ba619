"""The Cross-Entropy trainer of eqs. (19)–(27), for B independent runs at once.

Per iteration m and run: draw L = ``samples`` trajectories from the policy (one torch generator per run
draws every uniform of the iteration), cost them (18), sort stably (ties keep sample order, NaN counts as
+inf), take the ``elite`` cheapest, η_m = the elite's largest cost (21), then update the policy:

* ``counting`` (eq. 25): for every state the elite visited, p ← μ₁·p + μ₂·N_sa/N_s per master, with
  μ₁ = max(floor, start·decay^m) and μ₂ = 1 − μ₁ (defaults 0.05, 0.4, 0.99); other rows are untouched.
* ``gradient``: ``gradient_steps`` Adam steps maximising the elite's mean log-likelihood, the same
  cross-entropy objective, for any parametrisation (tabular logits or factored).

A run stops when |η_m − η_{m−1}| ≤ ``stop_tolerance`` for ``stop_patience`` consecutive iterations
(converged) or after ``max_iterations``; a stopped run is frozen while the others go on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from agents.planning.planners import PlanningProblem
from agents.planning.policy import Policy, StateSpec
from common.errors import BadInput
from common.seeding import child_seed_sequence
from training.config import CostConfig, TrainingConfig, calm_step
from training.cost import ordered_sum
from training.cost_information import InformationModel, information_model
from training.engine import KERNEL, Engine
from training.mdp import TorchEncoder, TorchProblem, torch_problem
from training.policy import FactoredPolicy, TabularPolicy, TorchPolicy
from training.rollout import RolloutBuffers, Rollouts, kernel_threads, rollout, trajectory_costs, window_costs
from training.table import collision_error

HISTORY_COLUMNS = ("iteration", "eta", "elite_angle_cost", "elite_distance_cost", "best_cost", "seconds")


def smoothing(iteration: int, cfg: TrainingConfig) -> float:
    """μ₁ of eq. (25) at iteration m (0-based): max(floor, start·decay^m)."""
    return max(cfg.smoothing_floor, cfg.smoothing_start * cfg.smoothing_decay**iteration)


def torch_seed(seed: int) -> int:
    """The 64-bit torch seed of training run ``seed`` (derived with ``common.seeding``)."""
    return int(child_seed_sequence(seed, "trainer").generate_state(1, np.uint64)[0])


def check_training_config(cfg: TrainingConfig) -> None:
    """Raise ``BadInput`` for combinations the trainer cannot run."""
    if cfg.policy == "factored" and cfg.update == "counting":
        raise BadInput("training.update: the factored policy trains only with update = 'gradient'")
    if cfg.elite > cfg.samples:
        raise BadInput("training.elite: larger than training.samples")


def elite_indices(costs: torch.Tensor, elite: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices (B, E) of the ``elite`` cheapest per run (stable: ties keep sample order) and η (B,)."""
    clean = torch.nan_to_num(costs, nan=math.inf)
    order = torch.sort(clean, dim=1, stable=True).indices[:, :elite]
    return order, clean.gather(1, order[:, -1:]).squeeze(1)


def elite_indices_hard(r1: torch.Tensor, r2: torch.Tensor, elite: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``elite_indices`` ranked lexicographically: Σ R² first, Σ R¹ second (``cost.window = "hard"``).

    Two stable sorts (by R¹, then by R² of that order) give the lexicographic order, ties in sample order;
    η (B,) is the total cost R¹ + R² of the last elite.
    """
    order = lexicographic_order(r2, r1)[:, :elite]
    clean = torch.nan_to_num(r1 + r2, nan=math.inf)
    return order, clean.gather(1, order[:, -1:]).squeeze(1)


def lexicographic_order(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """Indices sorting the last axis by ``first``, ties by ``second``, ties in index order (NaN after +inf)."""
    a, b = torch.nan_to_num(first, nan=math.inf), torch.nan_to_num(second, nan=math.inf)
    by_second = torch.sort(b, dim=-1, stable=True).indices
    return by_second.gather(-1, torch.sort(a.gather(-1, by_second), dim=-1, stable=True).indices)


def make_policy(
    spec: StateSpec, cfg: TrainingConfig, runs: int, n_actions: int, zero_action: int, device: torch.device
) -> TorchPolicy:
    """The policy ``cfg.policy`` / ``cfg.update`` ask for, in its initial (uniform) state."""
    if cfg.policy == "factored":
        return FactoredPolicy(spec, runs, n_actions, zero_action, device)
    kind = "probs" if cfg.update == "counting" else "logits"
    return TabularPolicy(spec, runs, n_actions, zero_action, kind, device=device)


class CountingUpdate:
    """Eq. (25) over the elite's visited states.

    Args:
        engine: The torch engine updates with tensor operations (any device); the kernel engine updates a
            probability table by ``training.kernel`` (the same insertion, counts and arithmetic, tested
            bit-identical; a non-contiguous table, which the kernel cannot update through views, takes
            the tensor operations).
    """

    def __init__(self, engine: Engine) -> None:
        self.engine = engine

    def __call__(
        self, policy: TabularPolicy, states: torch.Tensor, actions: torch.Tensor, active: torch.Tensor, mu1: float,
        words: torch.Tensor | None = None,
    ) -> None:  # fmt: skip
        """Update ``policy`` in place from elite keys (B, K) and actions (B, K, M) (``words`` (B, K, W) for hashed keys).

        Raises:
            StateKeyCollision: two distinct elite or visited states share a hashed key.
        """
        kernel_ok = policy.table.is_contiguous() and policy.cdf_flat.is_contiguous()  # updated through views
        if self.engine.compiled and policy.parametrisation == "probs" and kernel_ok:
            _counting_update_kernel(policy, states, actions, active, mu1, words)
            return
        policy.insert(states, active, words)
        table = policy.table
        b, rows, m, a = table.shape
        row = policy.index.lookup(states, words)
        keep = active.unsqueeze(1) & (row > 0)
        flat_row = (row + policy.row_offset)[keep]
        acts = actions[keep]
        if flat_row.numel() == 0:
            return
        hits, inverse = torch.unique(flat_row, return_inverse=True)
        n_s = torch.bincount(inverse, minlength=hits.numel()).to(table.dtype)
        cell = (inverse.unsqueeze(1) * m + torch.arange(m, device=table.device)) * a + acts
        n_sa = torch.bincount(cell.reshape(-1), minlength=hits.numel() * m * a).to(table.dtype)
        freq = n_sa.view(-1, m, a) / n_s.view(-1, 1, 1)
        flat = table.view(b * rows, m, a)
        kept = flat[hits].mul_(mu1)  # μ₁·p + μ₂·freq, in place on the gathered rows
        flat[hits] = kept.add_(freq.mul_(1.0 - mu1))
        policy.refresh(hits)

    def state_dict(self) -> dict[str, Any]:
        """No state."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """No state."""


def _counting_update_kernel(
    policy: TabularPolicy, states: torch.Tensor, actions: torch.Tensor, active: torch.Tensor, mu1: float,
    words: torch.Tensor | None,
) -> None:  # fmt: skip
    """``CountingUpdate`` with ``training.kernel``: insert the new states, then count and blend per run."""
    from training import kernel

    index, v = policy.index, kernel.as_numpy
    keys, acts, on = v(states.contiguous()), v(actions.contiguous()), v(active.contiguous())
    w = index.word_count
    if w and words is None:
        raise ValueError("hashed state keys need their words")
    state_words = v(words.contiguous()) if words is not None else np.zeros((*keys.shape, 0), dtype=np.int64)
    kernel_threads()
    fresh, n_new = np.empty(keys.shape, dtype=np.int64), np.zeros(keys.shape[0], dtype=np.int64)
    fresh_words, clash = np.empty((*keys.shape, w), dtype=np.int64), np.empty(keys.shape[0], dtype=np.int64)
    kernel.run_new_keys(
        v(index.sorted_keys), v(index.sorted_rows), v(index.words), v(index.counts), keys, state_words, on, fresh,
        fresh_words, n_new, clash,
    )  # fmt: skip
    if (clash >= 0).any():
        run = int(np.flatnonzero(clash >= 0)[0])
        raise collision_error(int(clash[run]), run)
    index.reserve(int((v(index.counts) + n_new).max()))
    kernel.run_merge_keys(
        v(index.sorted_keys), v(index.sorted_rows), v(index.words), v(index.counts), fresh, fresh_words, n_new
    )
    policy.grow(index.capacity)
    b, rows, m, a = policy.table.shape
    kernel.run_counting_update(
        v(index.sorted_keys), v(index.sorted_rows), v(index.counts), rows, keys, acts, on,
        v(policy.table).reshape(b * rows, m, a), v(policy.cdf_flat).reshape(b * rows, m, a), mu1,
    )  # fmt: skip
    policy.changed()


class GradientUpdate:
    """Adam on the elite's negative mean log-likelihood (tabular logits or factored)."""

    def __init__(self, cfg: TrainingConfig) -> None:
        self.cfg = cfg
        self.optimizer: torch.optim.Adam | None = None
        self._pending: dict[str, Any] | None = None

    def _params(self, policy: TorchPolicy) -> list[torch.Tensor]:
        if isinstance(policy, FactoredPolicy):
            return policy.parameters()
        return [policy.table]

    def _sync(self, policy: TorchPolicy) -> None:
        """(Re)build the optimiser when the tabular table grew, carrying its moments over (zero-padded)."""
        params = self._params(policy)
        for p in params:
            p.requires_grad_(True)
        if self.optimizer is not None and all(
            p is q for p, q in zip(params, self.optimizer.param_groups[0]["params"], strict=True)
        ):
            return
        old = self.optimizer.state_dict() if self.optimizer is not None else self._pending
        self._pending = None
        self.optimizer = torch.optim.Adam(params, lr=self.cfg.learning_rate)
        if old is not None:
            for i, p in enumerate(params):
                for key, value in old["state"].get(i, {}).items():
                    if torch.is_tensor(value) and value.dim() and value.shape != p.shape:
                        pad = torch.zeros_like(p)
                        pad[: value.shape[0], : value.shape[1]] = value
                        old["state"][i][key] = pad
            self.optimizer.load_state_dict(old)

    def __call__(
        self, policy: TorchPolicy, states: torch.Tensor, actions: torch.Tensor, active: torch.Tensor, mu1: float,
        words: torch.Tensor | None = None,
    ) -> None:  # fmt: skip
        """``gradient_steps`` Adam steps on the active runs (stopped runs are restored after each step)."""
        policy.insert(states, active, words)
        self._sync(policy)
        assert self.optimizer is not None
        params = self._params(policy)
        weight = active.to(torch.float64)
        for _ in range(self.cfg.gradient_steps):
            frozen = [p.detach().clone() for p in params]
            self.optimizer.zero_grad(set_to_none=True)
            loss = -(weight * policy.log_likelihood(states, actions, words)).sum()
            loss.backward()
            self.optimizer.step()
            with torch.no_grad():
                for p, f in zip(params, frozen, strict=True):
                    p[~active] = f[~active]
                if isinstance(policy, TabularPolicy):
                    p0 = params[0]
                    p0[:, 0] = 0.0
        policy.refresh()

    def state_dict(self) -> dict[str, Any]:
        """The optimiser state."""
        return {"optimizer": self.optimizer.state_dict() if self.optimizer is not None else None}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the optimiser state (applied when the optimiser is next built)."""
        self.optimizer = None
        self._pending = state.get("optimizer")


@dataclass
class RunStatus:
    """Where one run stands.

    Attributes:
        seed: The run's training seed.
        iterations: CE iterations done.
        calm: Consecutive iterations with |η_m − η_{m−1}| ≤ tolerance.
        last_eta: η of the last iteration.
        stopped: Whether the run stopped.
        converged: Whether it stopped by the stop rule (not the iteration cap).
    """

    seed: int
    iterations: int = 0
    calm: int = 0
    last_eta: float = math.nan
    stopped: bool = False
    converged: bool = False


class CETrainer:
    """CE training of B runs (one per seed) of one planning problem.

    Args:
        problem: The planning problem (planned slave positions, master starts, actions).
        spec: The state encoding.
        cost: Cost parameters (16)–(18).
        cfg: Trainer parameters.
        seeds: One training seed per run.
        engine: Which code runs and on which device (``training.engine``; default: the kernel on the CPU).
            The torch engine on the CPU reproduces a GPU run's trajectories up to cos/sin's last bit.
    """

    def __init__(
        self,
        problem: PlanningProblem,
        spec: StateSpec,
        cost: CostConfig,
        cfg: TrainingConfig,
        seeds: Sequence[int],
        engine: Engine = KERNEL,
    ) -> None:
        check_training_config(cfg)
        if not seeds:
            raise BadInput("training: at least one seed")
        self.engine = engine
        self.device = engine.device
        self.numpy_problem, self.spec, self.cost, self.cfg = problem, spec, cost, cfg
        # cost.kind = "information": the slaves' information model, from the problem's sensing model
        self.information: InformationModel | None = information_model(problem) if cost.kind == "information" else None
        self.problem: TorchProblem = torch_problem(problem, self.device)
        self.encoder = TorchEncoder(spec, self.device)
        self.runs = len(seeds)
        self.policy = make_policy(
            spec, cfg, self.runs, self.problem.n_actions, self.problem.zero_action, self.device
        )
        self.update: CountingUpdate | GradientUpdate = (
            CountingUpdate(engine) if cfg.update == "counting" else GradientUpdate(cfg)
        )
        self.status = [RunStatus(int(s)) for s in seeds]
        self.generators = [torch.Generator(device=self.device).manual_seed(torch_seed(int(s))) for s in seeds]
        self.history: list[list[dict[str, float]]] = [[] for _ in seeds]
        self.iteration = 0
        self._buffers: RolloutBuffers | None = None
        self._uniforms: torch.Tensor | None = None

    # ---- one iteration ------------------------------------------------------------------------------
    @property
    def active(self) -> torch.Tensor:
        """Which runs still train, (B,) bool."""
        return torch.tensor([not s.stopped for s in self.status], device=self.device)

    @property
    def done(self) -> bool:
        """Whether every run stopped."""
        return all(s.stopped for s in self.status)

    def draw_uniforms(self, out: torch.Tensor | None = None) -> torch.Tensor:
        """This iteration's uniforms (N, B, L, M), each run from its own generator (stopped runs: zeros).

        ``out`` (N, B, L, M) receives them when given (the trainer reuses one buffer across iterations).
        """
        n, samples, m = self.problem.steps, self.cfg.samples, self.problem.masters
        shape = (n, self.runs, samples, m)
        u = torch.empty(shape, dtype=torch.float64, device=self.device) if out is None else out
        draw = torch.empty((n, samples, m), dtype=torch.float64, device=self.device)
        for b, g in enumerate(self.generators):
            if self.status[b].stopped:
                u[:, b] = 0.0
            else:
                u[:, b] = torch.rand((n, samples, m), generator=g, dtype=torch.float64, device=self.device, out=draw)
        return u

    def sample(self, reuse: bool = False) -> tuple[Rollouts, torch.Tensor, torch.Tensor]:
        """L trajectories per run and their per-node angle and distance costs (N, B, L).

        ``reuse`` (``step``) rolls out into the trainer's buffers, which the next such call overwrites.
        Everything here runs in ``torch.inference_mode`` (less dispatch per tensor operation); the results
        are inference tensors, read (never modified in place) by the update.
        """
        with torch.inference_mode():
            if reuse and self._buffers is None:
                self._buffers = RolloutBuffers(self.problem, self.encoder, self.runs, self.cfg.samples)
                self._uniforms = torch.empty(
                    (self.problem.steps, self.runs, self.cfg.samples, self.problem.masters),
                    dtype=torch.float64,
                    device=self.device,
                )
            batch = rollout(
                self.problem,
                self.encoder,
                self.policy,
                self.runs,
                self.cfg.samples,
                self.draw_uniforms(self._uniforms if reuse else None),
                engine=self.engine,
                keep_positions=False,
                buffers=self._buffers if reuse else None,
                cost=self.cost,
                keep_geometry=False,
                information=self.information,
            )
            assert batch.node_costs is not None
            n1, n2 = batch.node_costs
        return batch, n1, n2

    def elite_samples(
        self, batch: Rollouts, node_cost: torch.Tensor | tuple[torch.Tensor, torch.Tensor], elite: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """The (state, action) samples the update counts: (B, K) states, (B, K, M) actions, (B, K, W) words.

        ``node_cost`` is R_k (N, B, L), or the pair (R¹_k, R²_k) for a hard window (the windowed elite is
        then ranked by the window's R² first, R¹ second).  The words are None for a factored policy (its
        states are features).
        """
        if self.cfg.elite_window == 0:
            words = None if batch.words is None else _gather_elite(batch.words, elite)
            return _gather_elite(batch.states, elite), _gather_elite(batch.actions, elite), words
        per_step = self._window_elite(node_cost)  # (N, B, E)
        b = self.runs

        def pick(values: torch.Tensor, trailing: int) -> torch.Tensor:
            """(N, B, L, ...) values of the per-node elite → (B, N·E, ...), node-major."""
            idx = per_step.view(*per_step.shape, *([1] * trailing)).expand(-1, -1, -1, *values.shape[3:])
            picked = values.gather(2, idx)
            return picked.movedim(1, 0).reshape(b, per_step.shape[0] * per_step.shape[2], *values.shape[3:])

        words = None if batch.words is None else pick(batch.words, 1)
        return pick(batch.states, batch.states.dim() - 3), pick(batch.actions, 1), words

    def _window_elite(self, node_cost: torch.Tensor | tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """Per node and run, the elite samples by the cost of the next ``elite_window`` nodes (N, B, E)."""
        if isinstance(node_cost, tuple):
            return self._window_elite_hard(*node_cost)
        if self.engine.compiled:
            from training import kernel

            kernel_threads()
            out = torch.empty((*node_cost.shape[:2], self.cfg.elite), dtype=torch.long)
            kernel.run_window_elite(kernel.as_numpy(node_cost.contiguous()), self.cfg.elite_window, kernel.as_numpy(out))
            return out
        windowed = torch.nan_to_num(window_costs(node_cost, self.cfg.elite_window), nan=math.inf)
        return torch.sort(windowed, dim=2, stable=True).indices[:, :, : self.cfg.elite]

    def _window_elite_hard(self, n1: torch.Tensor, n2: torch.Tensor) -> torch.Tensor:
        """``_window_elite`` ranked by the window's Σ R² first and Σ R¹ second (``cost.window = "hard"``)."""
        if self.engine.compiled:
            from training import kernel

            kernel_threads()
            out = torch.empty((*n1.shape[:2], self.cfg.elite), dtype=torch.long)
            v = kernel.as_numpy
            kernel.run_window_elite_hard(v(n2.contiguous()), v(n1.contiguous()), self.cfg.elite_window, v(out))
            return out
        w1, w2 = window_costs(n1, self.cfg.elite_window), window_costs(n2, self.cfg.elite_window)
        return lexicographic_order(w2, w1)[:, :, : self.cfg.elite]

    def step(self) -> list[dict[str, float] | None]:
        """One CE iteration for every active run; returns each run's history row (None if stopped)."""
        start = time.perf_counter()
        active = self.active
        batch, n1, n2 = self.sample(reuse=True)
        r1, r2 = ordered_sum(n1, torch, 0), ordered_sum(n2, torch, 0)
        total = r1 + r2
        hard = self.cost.hard_window
        elite, eta = elite_indices_hard(r1, r2, self.cfg.elite) if hard else elite_indices(total, self.cfg.elite)
        states, actions, words = self.elite_samples(batch, (n1, n2) if hard else n1 + n2, elite)
        self.update(self.policy, states, actions, active, smoothing(self.iteration, self.cfg), words)  # type: ignore[arg-type]
        e_r1 = ordered_sum(r1.gather(1, elite), torch, 1) / self.cfg.elite
        e_r2 = ordered_sum(r2.gather(1, elite), torch, 1) / self.cfg.elite
        best = torch.nan_to_num(total, nan=math.inf).min(dim=1).values
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        seconds = time.perf_counter() - start
        rows: list[dict[str, float] | None] = []
        for b, st in enumerate(self.status):
            if st.stopped:
                rows.append(None)
                continue
            row = {
                "iteration": float(self.iteration),
                "eta": float(eta[b]),
                "elite_angle_cost": float(e_r1[b]),
                "elite_distance_cost": float(e_r2[b]),
                "best_cost": float(best[b]),
                "seconds": seconds,
            }
            self._advance(st, row["eta"])
            self.history[b].append(row)
            rows.append(row)
        self.iteration += 1
        return rows

    def _advance(self, st: RunStatus, eta: float) -> None:
        calm = st.iterations > 0 and calm_step(eta, st.last_eta, self.cfg)
        st.calm = st.calm + 1 if calm else 0
        st.last_eta, st.iterations = eta, st.iterations + 1
        if st.calm >= self.cfg.stop_patience:
            st.stopped, st.converged = True, True
        elif st.iterations >= self.cfg.max_iterations:
            st.stopped = True

    def train(
        self,
        callback: Callable[[CETrainer, list[dict[str, float] | None]], None] | None = None,
        max_iterations: int | None = None,
    ) -> None:
        """Iterate until every run stopped (or ``max_iterations`` more iterations); ``callback`` after each."""
        done = 0
        while not self.done and (max_iterations is None or done < max_iterations):
            rows = self.step()
            done += 1
            if callback is not None:
                callback(self, rows)

    # ---- results ------------------------------------------------------------------------------------
    def greedy(self) -> tuple[Rollouts, torch.Tensor, torch.Tensor]:
        """The greedy trajectory of every run (L = 1) and its angle and distance cost (B, 1)."""
        batch = rollout(self.problem, self.encoder, self.policy, self.runs, 1, None, engine=self.engine)
        r1, r2 = trajectory_costs(self.problem, self.encoder, batch, self.cost, self.engine, self.information)
        return batch, r1, r2

    def export(self, run: int, meta: dict[str, Any] | None = None) -> Policy:
        """The torch-free policy of run ``run``."""
        st = self.status[run]
        info = {"seed": st.seed, "iterations": st.iterations, "converged": st.converged, **(meta or {})}
        return self.policy.export(run, self.numpy_problem.actions_rps, info)

    # ---- checkpoints --------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs to continue exactly."""
        return {
            "iteration": self.iteration,
            "status": [vars(s).copy() for s in self.status],
            "generators": [g.get_state() for g in self.generators],
            "history": [list(h) for h in self.history],
            "policy": self.policy.state_dict(),
            "update": self.update.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from ``state_dict`` (same problem, config and seeds)."""
        seeds = [int(s["seed"]) for s in state["status"]]
        if seeds != [s.seed for s in self.status]:
            raise BadInput(f"--resume: the checkpoint trained seeds {seeds}, not {[s.seed for s in self.status]}")
        self.iteration = int(state["iteration"])
        self.status = [RunStatus(**s) for s in state["status"]]
        for g, s in zip(self.generators, state["generators"], strict=True):
            g.set_state(s.cpu() if self.device.type == "cpu" else s)
        self.history = [list(h) for h in state["history"]]
        self.policy.load_state_dict(state["policy"])
        self.update.load_state_dict(state["update"])


def _gather_elite(values: torch.Tensor, elite: torch.Tensor) -> torch.Tensor:
    """Elite rows of (N, B, L, ...) values → (B, E·N, ...), trajectory-major."""
    moved = values.movedim(0, 2)  # (B, L, N, ...)
    idx = elite.view(*elite.shape, *([1] * (moved.dim() - 2))).expand(-1, -1, *moved.shape[2:])
    picked = moved.gather(1, idx)  # (B, E, N, ...)
    return picked.reshape(picked.shape[0], picked.shape[1] * picked.shape[2], *picked.shape[3:])
