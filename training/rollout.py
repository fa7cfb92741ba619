"""Batched rollouts: L trajectories of each of B runs at once, on the planned slave positions.

Each step encodes the state of every trajectory (``training.mdp.TorchEncoder``), lets the policy act and
moves the masters with ``agents.models.kinematics.advance_pose`` — the very equation the agent cores and
``agents.planning.planners.master_tracks_m`` use.  Costs (eqs. 16–18) are computed afterwards for all nodes at once.

Two engines roll out a tabular policy (``training.engine.Engine``, chosen once by the job): ``torch``
(tensor operations step by step; any device) and ``kernel`` (``training.kernel``: one compiled loop per
trajectory, CPU only, several times faster at paper scale because it pays no per-operation dispatch).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import msgspec
import numpy as np
import torch

from agents.models.kinematics import advance_pose
from agents.planning.policy import phase
from agents.planning.state import DISTANCE_FLOOR_M
from training.config import CostConfig
from training.cost import node_costs, ordered_sum, slant_ranges_m
from training.cost_information import InformationModel, trace_costs
from training.engine import Engine
from training.mdp import TorchEncoder, TorchProblem
from training.policy import TabularPolicy, TorchPolicy

if TYPE_CHECKING:
    from training.kernel import KernelProblem

CACHE_ELEMENTS = 1 << 15  # geometry elements costed per pass (256 KiB of float64: stays in cache)


@dataclass(frozen=True)
class Rollouts:
    """B·L trajectories.

    Attributes:
        states: State keys (N, B, L) int64, or features (N, B, L, F) int64 for a factored policy.
        actions: Action indices (N, B, L, M).
        x_m, y_m: Master positions at nodes 0..N, (N+1, B, L, M).
        heading_rad: Master headings at nodes 0..N, (N+1, B, L, M).
        ranges_m: Master–slave ranges at nodes 0..N, (N+1, B·L, M, S) (computed once, for states and costs).
        cos_abs: |cos| of the angle each slave subtends between each master pair, (N+1, B·L, P, S).
        node_costs: R¹_k and R²_k at nodes 1..N, (N, B, L) each, when the rollout was asked to cost.
        words: The stored words of every state (N, B, L, W) (``StateSpec.stored_words``; W = 0 for exact
            keys), None for a factored policy's features.
    """

    states: torch.Tensor
    actions: torch.Tensor
    x_m: torch.Tensor
    y_m: torch.Tensor
    heading_rad: torch.Tensor
    ranges_m: torch.Tensor
    cos_abs: torch.Tensor
    node_costs: tuple[torch.Tensor, torch.Tensor] | None = None
    words: torch.Tensor | None = None


class RolloutBuffers:
    """The per-node buffers of a tabular rollout of T trajectories, reusable from one CE iteration to the next.

    Reusing them spares the page faults of freshly mapped memory (at B = 64 the geometry alone is ~140 MB);
    a ``Rollouts`` built on them is valid only until the next rollout into the same buffers.
    """

    def __init__(self, problem: TorchProblem, encoder: TorchEncoder, runs: int, samples: int) -> None:
        n, t, m, s = problem.steps, runs * samples, problem.masters, problem.slaves
        dev, p = problem.start_x_m.device, len(encoder.spec.pairs)
        self.shape = (runs, samples)
        self.ranges = torch.empty((n + 1, t, m, s), dtype=torch.float64, device=dev)
        self.cosines = torch.empty((n + 1, t, p, s), dtype=torch.float64, device=dev)
        self.states = torch.empty((n, t), dtype=torch.long, device=dev)
        self.words = torch.empty((n, t, encoder.spec.stored_words), dtype=torch.long, device=dev)
        self.actions = torch.empty((n, t, m, 1), dtype=torch.long, device=dev)
        self.workspace = encoder.workspace(t)
        self.ranges_4d = self.ranges.unsqueeze(-1).unbind(0)
        self.cos_4d = self.cosines.unsqueeze(-1).unbind(0)
        self.node_ranges, self.node_cosines = self.ranges.unbind(0), self.cosines.unbind(0)
        self.node_states, self.node_keys = self.states.unbind(0), self.states.view(n, runs, samples).unbind(0)
        self.node_words = self.words.unbind(0)
        self.node_state_words = self.words.view(n, runs, samples, encoder.spec.stored_words).unbind(0)
        self.node_actions = self.actions.unbind(0)
        self.offsets = [self.workspace.phase_offset(k) for k in range(n)]
        self.track = torch.empty((n + 1, t, 3, m), dtype=torch.float64, device=dev)
        self.node_costs = torch.empty((2, n, t), dtype=torch.float64, device=dev)
        self.kernel_problem: KernelProblem | None = None
        self.kernel_source: tuple[int, int] | None = None  # the (problem, encoder) the arguments came from
        self.hash_keys, self.hash_rows = np.zeros((runs, 0), dtype=np.int64), np.zeros((runs, 0), dtype=np.int64)

    def hashed_index(self, policy: TabularPolicy) -> tuple[np.ndarray, np.ndarray]:
        """The policy's visited index as per-run hash tables (``training.kernel.build_hash``), rebuilt each call."""
        from training import kernel

        index = policy.index
        size = kernel.hash_size(int(index.counts.max()))  # sized to the states held, not the capacity
        if self.hash_keys.shape[1] != size:
            self.hash_keys = np.empty((index.runs, size), dtype=np.int64)
            self.hash_rows = np.empty((index.runs, size), dtype=np.int64)
        v = kernel.as_numpy
        kernel.run_build_hash(v(index.sorted_keys), v(index.sorted_rows), v(index.counts), self.hash_keys, self.hash_rows)
        return self.hash_keys, self.hash_rows


def rollout(
    problem: TorchProblem,
    encoder: TorchEncoder,
    policy: TorchPolicy,
    runs: int,
    samples: int,
    uniforms: torch.Tensor | None,
    *,
    engine: Engine,
    keep_positions: bool = True,
    buffers: RolloutBuffers | None = None,
    cost: CostConfig | None = None,
    keep_geometry: bool = True,
    information: InformationModel | None = None,
) -> Rollouts:
    """Roll out ``samples`` trajectories per run; sampled with ``uniforms`` (N, B, L, M), greedy if None.

    The geometry of every node is written once into preallocated buffers and serves both the states and
    the costs; ``keep_positions=False`` (training) skips keeping the master tracks (``x_m`` … are empty).
    A tabular policy's rollout writes into ``buffers`` when given (of B·L trajectories; see
    ``RolloutBuffers``), into fresh ones otherwise, with ``engine`` (see the module docstring; a factored
    policy always takes the torch path).  With ``cost``, the result carries the per-node costs
    (``node_costs_of``); the kernel then computes them on the fly, and ``keep_geometry=False`` lets it
    skip storing the geometry (``ranges_m`` and ``cos_abs`` are then empty).  A ``cost.kind = "information"``
    cost needs the slaves' ``information`` model (the torch paths then keep the master tracks to cost them).
    """
    informed = cost is not None and cost.kind == "information"
    if informed and information is None:
        raise ValueError("cost.kind 'information' needs the slaves' InformationModel")
    if policy.runs != runs:
        raise ValueError(f"the policy holds {policy.runs} runs, the rollout asks for {runs}")
    if isinstance(policy, TabularPolicy):
        if buffers is None or buffers.shape != (runs, samples):
            buffers = RolloutBuffers(problem, encoder, runs, samples)
        if engine.compiled:
            return _rollout_kernel(
                problem, encoder, policy, runs, samples, uniforms, keep_positions, buffers, cost, keep_geometry,
                information,
            )
        batch = _rollout_keys(problem, policy, runs, samples, uniforms, keep_positions or informed, buffers)
    else:
        batch = _rollout_features(problem, encoder, policy, runs, samples, uniforms, keep_positions or informed)
    if cost is None:
        return batch
    return replace(batch, node_costs=node_costs_of(problem, encoder, batch, cost, engine, information))


def _rollout_features(
    problem: TorchProblem,
    encoder: TorchEncoder,
    policy: TorchPolicy,
    runs: int,
    samples: int,
    uniforms: torch.Tensor | None,
    keep_positions: bool,
) -> Rollouts:
    """``rollout`` step by step with the plain encoder (any policy; the factored one needs features)."""
    b, m, n = runs, problem.masters, problem.steps
    t = b * samples
    dev, s, p = problem.start_x_m.device, problem.slaves, len(encoder.spec.pairs)
    ranges = torch.empty((n + 1, t, m, s), dtype=torch.float64, device=dev)
    cosines = torch.empty((n + 1, t, p, s), dtype=torch.float64, device=dev)
    x = problem.start_x_m.expand(t, m).clone()
    y = problem.start_y_m.expand(t, m).clone()
    h = problem.heading_rad.expand(t, m).clone()
    xs, ys, hs, states, actions = [x], [y], [h], [], []
    state_words: list[torch.Tensor] = []
    for k in range(n):
        r, c = encoder.geometry(x, y, problem.slave_x_m[k], problem.slave_y_m[k], out=(ranges[k], cosines[k]))
        words = None
        if policy.needs == "keys":
            keys, words = encoder.state_of(h, r, c, k)
            state, words = keys.view(b, samples), words.view(b, samples, words.shape[-1])
            state_words.append(words)
        else:
            state = encoder.features_of(h, r, c, k).view(b, samples, -1)
        u = None if uniforms is None else uniforms[k].view(t, m)
        a = policy.act(state, u, words)
        x, y, h = advance_pose(x, y, h, problem.speed_mps, problem.actions_rps.take(a), problem.dt_s, xp=torch)
        if keep_positions:
            xs.append(x)
            ys.append(y)
            hs.append(h)
        states.append(state)
        actions.append(a.view(b, samples, m))
    encoder.geometry(x, y, problem.slave_x_m[n], problem.slave_y_m[n], out=(ranges[n], cosines[n]))
    shape = (n + 1, b, samples, m) if keep_positions else (0, b, samples, m)
    if not keep_positions:
        xs = ys = hs = [torch.empty(shape, dtype=torch.float64, device=dev)]
    return Rollouts(
        torch.stack(states),
        torch.stack(actions),
        torch.stack(xs).view(shape),
        torch.stack(ys).view(shape),
        torch.stack(hs).view(shape),
        ranges,
        cosines,
        words=torch.stack(state_words) if state_words else None,
    )


def _rollout_keys(
    problem: TorchProblem,
    policy: TabularPolicy,
    runs: int,
    samples: int,
    uniforms: torch.Tensor | None,
    keep_positions: bool,
    buf: RolloutBuffers,
) -> Rollouts:
    """``rollout`` of a tabular policy: the same trajectories with fewer tensor operations per step.

    Master tensors are kept as (T, M, 1) and every per-node quantity goes into preallocated buffers
    (``training.mdp.StepWorkspace``: geometry and keys tested bit-identical to ``TorchEncoder``); the move
    is still ``advance_pose(..., xp=torch)``.
    """
    b, m, n = runs, problem.masters, problem.steps
    t = b * samples
    dev, ws = problem.start_x_m.device, buf.workspace
    ranges, cosines, states, actions = buf.ranges, buf.cosines, buf.states, buf.actions
    ranges_4d, cos_4d, offsets = buf.ranges_4d, buf.cos_4d, buf.offsets
    node_ranges, node_cosines, node_states, node_words = buf.node_ranges, buf.node_cosines, buf.node_states, buf.node_words
    x = problem.start_x_m.view(m, 1).expand(t, m, 1).clone()
    y = problem.start_y_m.view(m, 1).expand(t, m, 1).clone()
    h = problem.heading_rad.view(m, 1).expand(t, m, 1).clone()
    speed = problem.speed_mps.view(m, 1)
    rates, dt = problem.actions_rps, problem.dt_s
    slave_x, slave_y = problem.slave_x_m.unbind(0), problem.slave_y_m.unbind(0)
    u_steps = None if uniforms is None else uniforms.view(n, t, m, 1).unbind(0)
    xs, ys, hs = [x], [y], [h]
    for k in range(n):
        ws.geometry(x, y, slave_x[k], slave_y[k], node_ranges[k], node_cosines[k])
        ws.keys(h, ranges_4d[k], cos_4d[k], offsets[k], node_states[k], node_words[k])
        a = buf.node_actions[k]
        policy.act_into(buf.node_keys[k], None if u_steps is None else u_steps[k], a, buf.node_state_words[k])
        x, y, h = advance_pose(x, y, h, speed, rates.take(a), dt, xp=torch)
        if keep_positions:
            xs.append(x)
            ys.append(y)
            hs.append(h)
    ws.geometry(x, y, slave_x[n], slave_y[n], node_ranges[n], node_cosines[n])
    shape = (n + 1, b, samples, m) if keep_positions else (0, b, samples, m)
    if not keep_positions:
        xs = ys = hs = [torch.empty(shape, dtype=torch.float64, device=dev)]
    return Rollouts(
        states.view(n, b, samples),
        actions.view(n, b, samples, m),
        torch.stack(xs).view(shape),
        torch.stack(ys).view(shape),
        torch.stack(hs).view(shape),
        ranges,
        cosines,
        words=buf.words.view(n, b, samples, buf.words.shape[2]),
    )


def kernel_threads() -> None:
    """Give the compiled loops torch's thread count, keeping torch's (numba's OpenMP start-up resets it)."""
    from training import kernel

    threads = torch.get_num_threads()
    if kernel.start_pool() and torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
    kernel.set_threads(threads)


def _kernel_problem(problem: TorchProblem, encoder: TorchEncoder, buf: RolloutBuffers) -> KernelProblem:
    """The kernel's read-only problem and encoding (numpy views, built once per buffers)."""
    from training import kernel

    if buf.kernel_problem is None or buf.kernel_source != (id(problem), id(encoder)):
        buf.kernel_source = (id(problem), id(encoder))
        v = kernel.as_numpy
        start, spec = torch.stack([problem.start_x_m, problem.start_y_m, problem.heading_rad]), encoder.spec
        buf.kernel_problem = kernel.KernelProblem(
            start=v(start),
            speed=v(problem.speed_mps),
            rates=v(problem.actions_rps),
            dt=problem.dt_s,
            slave_x=v(problem.slave_x_m.contiguous()),
            slave_y=v(problem.slave_y_m.contiguous()),
            pair_i=v(encoder.pair_i),
            pair_j=v(encoder.pair_j),
            range_edges=v(encoder.range_edges),
            cos_thresholds=v(encoder.cos_thresholds),
            heading_bins=float(encoder.spec.heading_bins),
            weights=v(encoder.weights),
            float_weights=v(encoder.weights).astype(np.float64) if spec.size < 2**53 else np.zeros(0),
            word_bounds=np.array([lo for lo, _ in spec.word_groups] + [len(spec.radices)], dtype=np.int64),
            phases=np.array([phase(k, spec) for k in range(problem.steps)] if spec.time_bins > 1 else [], dtype=np.int64),
            floor_m=DISTANCE_FLOOR_M,
        )
    return buf.kernel_problem


def _rollout_kernel(
    problem: TorchProblem,
    encoder: TorchEncoder,
    policy: TabularPolicy,
    runs: int,
    samples: int,
    uniforms: torch.Tensor | None,
    keep_positions: bool,
    buf: RolloutBuffers,
    cost: CostConfig | None,
    keep_geometry: bool,
    information: InformationModel | None = None,
) -> Rollouts:
    """``rollout`` of a tabular policy with the compiled CPU loop of ``training.kernel`` (costs on the fly)."""
    from training import kernel

    b, m, n = runs, problem.masters, problem.steps
    t = b * samples
    v = kernel.as_numpy
    kernel_threads()
    rows = policy.cdf_flat.shape[0]
    greedy = policy.greedy_flat if uniforms is None else policy.row_offset.new_zeros((0, m))  # unread when sampling
    u = np.zeros((0, t, m)) if uniforms is None else v(uniforms.contiguous()).reshape(n, t, m)
    track = buf.track if keep_positions else buf.track[:0]
    ranges, cosines = (buf.ranges, buf.cosines) if keep_geometry or cost is None else (buf.ranges[:0], buf.cosines[:0])
    costs = buf.node_costs if cost is not None else buf.node_costs[:, :0]
    params = kernel.cost_params(cost) if cost is not None else np.zeros(9)
    hash_keys, hash_rows = buf.hashed_index(policy)
    info_initial, info_process, info_weights = _kernel_information(cost, information, problem.slaves)
    kernel.run_rollout(
        _kernel_problem(problem, encoder, buf),
        kernel.KernelPolicy(
            hash_keys=hash_keys,
            hash_rows=hash_rows,
            row_words=v(policy.index.words),
            rows_per_run=rows // b,
            cdf=v(policy.cdf_flat).reshape(rows, m, problem.n_actions),
            greedy=v(greedy),
            uniforms=u,
            samples=samples,
        ),
        kernel.KernelCost(
            params=params,
            sine=cost is not None and cost.angle_quality == "sine",
            info_initial=info_initial,
            info_process=info_process,
            info_weights=info_weights,
            info_delivery=np.zeros(0) if information is None else np.ascontiguousarray(information.delivery),
            depth=_kernel_depth(problem),
        ),
        kernel.KernelOutputs(
            ranges=v(ranges),
            cosines=v(cosines),
            states=v(buf.states),
            words=v(buf.words),
            actions=v(buf.actions).reshape(n, t, m),
            track=v(track),
            r1=v(costs[0]),
            r2=v(costs[1]),
        ),
    )
    shape = (n + 1, b, samples, m) if keep_positions else (0, b, samples, m)
    node_costs = None if cost is None else (costs[0].view(n, b, samples), costs[1].view(n, b, samples))
    return Rollouts(
        buf.states.view(n, b, samples),
        buf.actions.view(n, b, samples, m),
        track[:, :, 0].reshape(shape),
        track[:, :, 1].reshape(shape),
        track[:, :, 2].reshape(shape),
        ranges,
        cosines,
        node_costs,
        buf.words.view(n, b, samples, buf.words.shape[2]),
    )


def _kernel_depth(problem: TorchProblem) -> np.ndarray:
    """The kernel's depth offsets (N+1, M, S), or shape (0, 1, 1) in the flat world."""
    if problem.depth_m is None:
        return np.zeros((0, 1, 1))
    return np.ascontiguousarray(problem.depth_m.cpu().numpy())


def _kernel_information(
    cost: CostConfig | None, information: InformationModel | None, slaves: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's information arguments (J_0, Q, p_i / σ_r²) for ``cost.kind = "information"``, empty otherwise."""
    if cost is None or cost.kind != "information" or information is None:
        return np.zeros((0, 3)), np.zeros((0, slaves, 3)), np.zeros(0)
    return _model_arrays(information)


def _model_arrays(information: InformationModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """J_0 (S, 3), Q (N, S, 3) and p_i / σ_r² (M,) of ``information``, C-contiguous float64 (for the kernel)."""
    c = np.ascontiguousarray
    return c(information.initial_m2), c(information.process_m2), c(information.weights_per_m2)


def _information_traces(
    problem: TorchProblem, batch: Rollouts, information: InformationModel | None, compiled: bool
) -> torch.Tensor:
    """R¹ = Σ_slaves trace(J_k⁻¹) at nodes 1..N of a rollout's master track, (N, T) (``training.cost_information``)."""
    if information is None:
        raise ValueError("cost.kind 'information' needs the slaves' InformationModel")
    if batch.x_m.shape[0] == 0:
        raise ValueError("cost.kind 'information' costs a rollout from its master track (keep_positions=True)")
    n1, m = batch.x_m.shape[0], batch.x_m.shape[-1]
    x, y = batch.x_m.reshape(n1, -1, m), batch.y_m.reshape(n1, -1, m)
    if not compiled:
        return trace_costs(x, y, problem.slave_x_m, problem.slave_y_m, information, xp=torch)
    from training import kernel, kernel_information

    kernel_threads()
    out = torch.empty((n1 - 1, x.shape[1]), dtype=torch.float64)
    v = kernel.as_numpy
    kernel_information.run_trace_costs(
        v(x.contiguous()), v(y.contiguous()), v(problem.slave_x_m.contiguous()), v(problem.slave_y_m.contiguous()),
        *_model_arrays(information), v(out), np.ascontiguousarray(information.delivery),
        np.ascontiguousarray(information.depth_m) if information.depth_m.shape[0] else np.zeros((0, 1, 1)),
    )  # fmt: skip
    return out


def node_costs_of(
    problem: TorchProblem,
    encoder: TorchEncoder,
    batch: Rollouts,
    cost: CostConfig,
    engine: Engine,
    information: InformationModel | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Angle and distance cost R¹_k, R²_k at nodes k = 1..N of every trajectory, each (N, B, L).

    With ``cost.kind = "information"``, R¹ is the slaves' predicted position variance along the master
    track (``information`` the slaves' model) and R² the distance penalty of ``cost``.

    ``engine`` as in ``rollout``: ``training.cost.node_costs`` in torch, or its compiled loop
    (``training.kernel.node_costs``) on the CPU.
    """
    n, shape = problem.steps, batch.actions.shape[:3]
    if cost.kind == "information":
        paper = msgspec.structs.replace(cost, kind="paper", penalty="linear" if cost.linear_penalty else "exponential")
        _, r2 = node_costs_of(problem, encoder, batch, paper, engine)
        return _information_traces(problem, batch, information, engine.compiled).view(shape), r2
    if engine.compiled:
        return _node_costs_kernel(encoder, batch, cost, shape, _kernel_depth(problem))
    per_node = batch.ranges_m[0].numel()
    chunk = max(1, CACHE_ELEMENTS // max(per_node, 1))  # nodes per pass, so each pass stays in cache
    r1 = torch.empty((n, shape[1] * shape[2]), dtype=torch.float64, device=batch.ranges_m.device)
    r2 = torch.empty_like(r1)
    for lo in range(1, n + 1, chunk):
        hi = min(lo + chunk, n + 1)
        depth = None if problem.depth_m is None else problem.depth_m[lo:hi, None]  # (chunk, 1, M, S)
        ranges = slant_ranges_m(batch.ranges_m[lo:hi], depth, torch)  # slant between depths
        a, d = node_costs(ranges, batch.cos_abs[lo:hi], encoder.spec.pairs, cost, xp=torch)
        r1[lo - 1 : hi - 1], r2[lo - 1 : hi - 1] = a, d
    return r1.view(shape), r2.view(shape)


def _node_costs_kernel(
    encoder: TorchEncoder, batch: Rollouts, cost: CostConfig, shape: torch.Size, depth: np.ndarray
) -> tuple[torch.Tensor, torch.Tensor]:
    """``node_costs_of`` with ``training.kernel.node_costs``."""
    from training import kernel

    kernel_threads()
    params = kernel.cost_params(cost)
    n, t = batch.ranges_m.shape[0] - 1, batch.ranges_m.shape[1]
    r1 = torch.empty((n, t), dtype=torch.float64)
    r2 = torch.empty_like(r1)
    v = kernel.as_numpy
    kernel.run_node_costs(
        v(batch.ranges_m.contiguous()), v(batch.cos_abs.contiguous()), v(encoder.pair_i), v(encoder.pair_j), params,
        cost.angle_quality == "sine", v(r1), v(r2), depth,
    )  # fmt: skip
    return r1.view(shape), r2.view(shape)


def trajectory_costs(
    problem: TorchProblem,
    encoder: TorchEncoder,
    batch: Rollouts,
    cost: CostConfig,
    engine: Engine,
    information: InformationModel | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Angle and distance cost of every trajectory, each (B, L), summed over nodes 1..N (``node_costs_of``)."""
    r1, r2 = node_costs_of(problem, encoder, batch, cost, engine, information)
    return ordered_sum(r1, torch, 0), ordered_sum(r2, torch, 0)


def window_costs(node_cost: torch.Tensor, window: int) -> torch.Tensor:
    """Cost of the ``window`` nodes each action reaches first: out[k] = Σ_{i=k}^{k+W-1} node_cost[i] (N, ...).

    Summed term by term (not as a difference of running sums, which would cancel catastrophically next
    to a clipped distance cost of 1e21), in a fixed order.
    """
    n = node_cost.shape[0]
    padded = torch.cat([node_cost, node_cost.new_zeros((max(window - 1, 0), *node_cost.shape[1:]))], dim=0)
    out = padded[:n].clone()
    for w in range(1, window):
        out += padded[w : w + n]
    return out
