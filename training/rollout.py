"""Batched rollouts: L trajectories of each of B runs at once, on the planned slave positions.

Each step encodes the state of every trajectory (``training.mdp.TorchEncoder``), lets the policy act and
moves the masters with ``agents.kinematics.advance_pose(..., xp=torch)`` — the very equation the agent
cores and ``agents.planners.master_tracks_m`` use.  Costs (eqs. 16–18) are computed afterwards for all
nodes at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.kinematics import advance_pose
from training.config import CostConfig
from training.cost import node_costs, ordered_sum
from training.mdp import TorchEncoder, TorchProblem
from training.policy import TorchPolicy


@dataclass(frozen=True)
class Rollouts:
    """B·L trajectories.

    Attributes:
        states: State keys (N, B, L) float64, or features (N, B, L, F) int64 for a factored policy.
        actions: Action indices (N, B, L, M).
        x_m, y_m: Master positions at nodes 0..N, (N+1, B, L, M).
        heading_rad: Master headings at nodes 0..N, (N+1, B, L, M).
    """

    states: torch.Tensor
    actions: torch.Tensor
    x_m: torch.Tensor
    y_m: torch.Tensor
    heading_rad: torch.Tensor


def rollout(
    problem: TorchProblem,
    encoder: TorchEncoder,
    policy: TorchPolicy,
    runs: int,
    samples: int,
    uniforms: torch.Tensor | None,
) -> Rollouts:
    """Roll out ``samples`` trajectories per run; sampled with ``uniforms`` (N, B, L, M), greedy if None."""
    b, l, m, n = runs, samples, problem.masters, problem.steps
    t = b * l
    x = problem.start_x_m.expand(t, m).clone()
    y = problem.start_y_m.expand(t, m).clone()
    h = problem.heading_rad.expand(t, m).clone()
    xs, ys, hs, states, actions = [x], [y], [h], [], []
    for k in range(n):
        sx, sy = problem.slave_x_m[k], problem.slave_y_m[k]
        if policy.needs == "keys":
            state = encoder.keys(x, y, h, sx, sy, k).view(b, l)
        else:
            state = encoder.features(x, y, h, sx, sy, k).view(b, l, -1)
        u = None if uniforms is None else uniforms[k].view(t, m)
        a = policy.act(state, u)
        x, y, h = advance_pose(x, y, h, problem.speed_mps, problem.actions_rps.take(a), problem.dt_s, xp=torch)
        xs.append(x)
        ys.append(y)
        hs.append(h)
        states.append(state)
        actions.append(a.view(b, l, m))
    shape = (n + 1, b, l, m)
    return Rollouts(
        torch.stack(states),
        torch.stack(actions),
        torch.stack(xs).view(shape),
        torch.stack(ys).view(shape),
        torch.stack(hs).view(shape),
    )


def node_costs_of(
    problem: TorchProblem, encoder: TorchEncoder, batch: Rollouts, cost: CostConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """Angle and distance cost R¹_k, R²_k at nodes k = 1..N of every trajectory, each (N, B, L)."""
    sx = problem.slave_x_m[1:].view(problem.steps, 1, 1, -1)
    sy = problem.slave_y_m[1:].view(problem.steps, 1, 1, -1)
    ranges, cos_abs = encoder.geometry(batch.x_m[1:], batch.y_m[1:], sx, sy)
    r1, r2 = node_costs(ranges, cos_abs, encoder.spec.pairs, cost, xp=torch)
    return r1, r2


def trajectory_costs(
    problem: TorchProblem, encoder: TorchEncoder, batch: Rollouts, cost: CostConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """Angle and distance cost of every trajectory, each (B, L), summed over nodes 1..N."""
    r1, r2 = node_costs_of(problem, encoder, batch, cost)
    return ordered_sum(r1, torch, 0), ordered_sum(r2, torch, 0)


def window_costs(node_cost: torch.Tensor, window: int) -> torch.Tensor:
    """Cost of the ``window`` nodes each action reaches first: out[k] = Σ_{i=k}^{k+W-1} node_cost[i] (N, ...).

    Summed term by term (not as a difference of running sums, which would cancel catastrophically next
    to a clipped distance cost of 1e21), in a fixed order.
    """
    n = node_cost.shape[0]
    padded = torch.cat([node_cost, torch.zeros_like(node_cost[: max(window - 1, 0)])], dim=0)
    out = padded[:n].clone()
    for w in range(1, window):
        out += padded[w : w + n]
    return out


def cost_to_go(node_cost: torch.Tensor) -> torch.Tensor:
    """out[k] = Σ_{i ≥ k} node_cost[i] over the node axis (N, ...), summed from the end in a fixed order."""
    return torch.flip(torch.cumsum(torch.flip(node_cost, [0]), dim=0), [0])
