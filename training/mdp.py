"""The MDP of Table 2 in torch: the planning problem as tensors and a batched state encoder.

The encoder computes exactly what ``agents.policy.encode_features`` / ``state_keys`` compute (tested equal),
with the op choices that keep a rollout step cheap: ``bucketize`` for the bins and a float64 dot product
for the mixed-radix key (exact: keys stay below 2^53, which ``StateSpec.check`` enforces).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from agents.planners import PlanningProblem
from agents.policy import DISTANCE_FLOOR_M, StateSpec, phase

DTYPE = torch.float64


@dataclass(frozen=True)
class TorchProblem:
    """A ``PlanningProblem`` as tensors on one device.

    Attributes:
        steps: Cycles N.
        dt_s: Cycle length, seconds.
        start_x_m, start_y_m: Master launch positions, shape (M,).
        heading_rad: Initial master headings, shape (M,).
        speed_mps: Master speeds, shape (M,).
        slave_x_m, slave_y_m: Planned slave positions at nodes 0..N, shape (N+1, S).
        actions_rps: Turn rates, shape (A,).
        zero_action: Index of the turn rate nearest zero.
    """

    steps: int
    dt_s: float
    start_x_m: torch.Tensor
    start_y_m: torch.Tensor
    heading_rad: torch.Tensor
    speed_mps: torch.Tensor
    slave_x_m: torch.Tensor
    slave_y_m: torch.Tensor
    actions_rps: torch.Tensor
    zero_action: int

    @property
    def masters(self) -> int:
        """Number of masters M."""
        return int(self.start_x_m.shape[0])

    @property
    def slaves(self) -> int:
        """Number of slaves S."""
        return int(self.slave_x_m.shape[1])

    @property
    def n_actions(self) -> int:
        """Number of actions A."""
        return int(self.actions_rps.shape[0])


def torch_problem(problem: PlanningProblem, device: torch.device | str = "cpu") -> TorchProblem:
    """Move a planning problem to ``device`` (float64)."""

    def t(a: object) -> torch.Tensor:
        return torch.as_tensor(a, dtype=DTYPE, device=device).clone()

    return TorchProblem(
        steps=problem.steps,
        dt_s=float(problem.dt_s),
        start_x_m=t(problem.master_starts_m[:, 0]),
        start_y_m=t(problem.master_starts_m[:, 1]),
        heading_rad=t(problem.master_headings_rad),
        speed_mps=t(problem.master_speeds_mps),
        slave_x_m=t(problem.slave_nodes_m[:, :, 0].T),
        slave_y_m=t(problem.slave_nodes_m[:, :, 1].T),
        actions_rps=t(problem.actions_rps),
        zero_action=int(abs(torch.as_tensor(problem.actions_rps)).argmin()),
    )


class TorchEncoder:
    """Batched Table 2 encoder: master tensors (..., M) and slave positions (S,) or (..., S) of one node."""

    def __init__(self, spec: StateSpec, device: torch.device | str = "cpu") -> None:
        spec.check()
        self.spec = spec
        m, s, p = spec.masters, spec.slaves, len(spec.pairs)
        self.pair_i = torch.tensor([a for a, _ in spec.pairs], dtype=torch.long, device=device)
        self.pair_j = torch.tensor([b for _, b in spec.pairs], dtype=torch.long, device=device)
        self.single_pair = spec.pairs[0] if len(spec.pairs) == 1 else None
        self.range_edges = torch.tensor(spec.range_edges_m, dtype=DTYPE, device=device)
        self.neg_cos_edges = torch.tensor([-c for c in spec.angle_cos_thresholds], dtype=DTYPE, device=device)
        w = torch.tensor(spec.weights, dtype=DTYPE, device=device)
        self.w_heading, self.w_range = w[:m], w[m : m + m * s]
        self.w_angle = w[m + m * s : m + m * s + p * s]
        self.w_time = float(spec.weights[-1]) if spec.time_bins > 1 else 0.0
        self.heading_scale = spec.heading_bins / (2.0 * math.pi)

    def geometry(
        self,
        x_m: torch.Tensor,
        y_m: torch.Tensor,
        slave_x_m: torch.Tensor,
        slave_y_m: torch.Tensor,
        out: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(ranges (..., M, S), cos_abs (..., P, S))`` as in ``agents.policy.pair_geometry``.

        ``out`` receives the two results (preallocated rollout buffers) when given.
        """
        dx = x_m.unsqueeze(-1) - slave_x_m.unsqueeze(-2)
        dy = y_m.unsqueeze(-1) - slave_y_m.unsqueeze(-2)
        square = dx * dx
        square += dy * dy
        ranges = torch.sqrt(square, out=None if out is None else out[0])
        if self.single_pair is not None:  # the common case (two masters): views instead of gathers
            i, j = self.single_pair
            dot = dx[..., i : i + 1, :] * dx[..., j : j + 1, :] + dy[..., i : i + 1, :] * dy[..., j : j + 1, :]
            norm = ranges[..., i : i + 1, :] * ranges[..., j : j + 1, :]
        else:
            pi, pj = self.pair_i, self.pair_j
            dot = dx[..., pi, :] * dx[..., pj, :] + dy[..., pi, :] * dy[..., pj, :]
            norm = ranges[..., pi, :] * ranges[..., pj, :]
        return ranges, torch.div(dot.abs_(), norm.clamp_min_(DISTANCE_FLOOR_M), out=None if out is None else out[1])

    def bins(
        self, x_m: torch.Tensor, y_m: torch.Tensor, heading_rad: torch.Tensor, sx: torch.Tensor, sy: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Heading (..., M), range (..., M·S) and angle (..., P·S) bins, int64."""
        return self.bins_of(heading_rad, *self.geometry(x_m, y_m, sx, sy))

    def bins_of(
        self, heading_rad: torch.Tensor, ranges: torch.Tensor, cos_abs: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The bins of ``bins`` from headings and an already computed geometry."""
        lead = ranges.shape[:-2]
        hb = torch.remainder(torch.floor(heading_rad * self.heading_scale).long(), self.spec.heading_bins)
        rb = torch.bucketize(ranges, self.range_edges, right=True).reshape(*lead, -1)
        ab = torch.bucketize(-cos_abs, self.neg_cos_edges, right=True).reshape(*lead, -1)
        return hb, rb, ab

    def features(
        self,
        x_m: torch.Tensor,
        y_m: torch.Tensor,
        heading_rad: torch.Tensor,
        sx: torch.Tensor,
        sy: torch.Tensor,
        step: int,
    ) -> torch.Tensor:
        """Feature vectors (..., F), int64, equal to ``agents.policy.encode_features``."""
        return self.features_of(heading_rad, *self.geometry(x_m, y_m, sx, sy), step)

    def features_of(
        self, heading_rad: torch.Tensor, ranges: torch.Tensor, cos_abs: torch.Tensor, step: int
    ) -> torch.Tensor:
        """``features`` from headings and an already computed geometry."""
        hb, rb, ab = self.bins_of(heading_rad, ranges, cos_abs)
        parts = [hb, rb, ab]
        if self.spec.time_bins > 1:
            parts.append(torch.full_like(hb[..., :1], phase(step, self.spec)))
        return torch.cat(parts, dim=-1)

    def keys(
        self,
        x_m: torch.Tensor,
        y_m: torch.Tensor,
        heading_rad: torch.Tensor,
        sx: torch.Tensor,
        sy: torch.Tensor,
        step: int,
    ) -> torch.Tensor:
        """Joint state keys (...), float64 holding exact integers, equal to ``agents.policy.state_keys``."""
        return self.keys_of(heading_rad, *self.geometry(x_m, y_m, sx, sy), step)

    def keys_of(self, heading_rad: torch.Tensor, ranges: torch.Tensor, cos_abs: torch.Tensor, step: int) -> torch.Tensor:
        """``keys`` from headings and an already computed geometry."""
        hb, rb, ab = self.bins_of(heading_rad, ranges, cos_abs)
        key = hb.to(DTYPE) @ self.w_heading + rb.to(DTYPE) @ self.w_range
        if ab.shape[-1]:
            key = key + ab.to(DTYPE) @ self.w_angle
        if self.w_time:
            key = key + phase(step, self.spec) * self.w_time
        return key
