"""The MDP of Table 2 in torch: the planning problem as tensors and a batched state encoder.

The encoder computes exactly what ``agents.planning.policy.encode_features`` / ``state_keys`` compute (tested equal),
with the op choices that keep a rollout step cheap: ``bucketize`` for the bins and a float64 dot product
for the mixed-radix key (exact: keys stay below 2^53, which ``StateSpec.check`` enforces).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from agents.planning.planners import PlanningProblem
from agents.planning.policy import DISTANCE_FLOOR_M, StateSpec, phase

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
        """``(ranges (..., M, S), cos_abs (..., P, S))`` as in ``agents.planning.policy.pair_geometry``.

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
        """Feature vectors (..., F), int64, equal to ``agents.planning.policy.encode_features``."""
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
        """Joint state keys (...), float64 holding exact integers, equal to ``agents.planning.policy.state_keys``."""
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

    def workspace(self, trajectories: int) -> StepWorkspace:
        """Preallocated buffers for the rollout step of ``trajectories`` trajectories (see ``StepWorkspace``)."""
        return StepWorkspace(self, trajectories)


class StepWorkspace:
    """One rollout step's geometry and state keys with few tensor operations, into preallocated buffers.

    Master tensors are (T, M, 1) here, so that they broadcast against a node's slave positions (S,)
    without views.  ``geometry`` computes what ``TorchEncoder.geometry`` computes, operation for
    operation; ``keys`` what ``TorchEncoder.keys_of`` computes (both tested bit-identical), but with the
    bins as comparisons instead of ``bucketize`` and the mixed-radix key as one matrix-vector product:
    a range bin is the number of edges ≤ r and an angle bin the number of |cos| thresholds ≥ |cos|
    (``bucketize(…, right=True)`` for finite values — the geometry is finite: the norm is floored), so
    every bin bit is a 0/1 column of one float64 matrix ``z`` whose weight is its feature's radix weight.
    Every product and partial sum is an integer below 2^53 (``StateSpec.check``), so the product is
    exact in any summation order.
    """

    def __init__(self, encoder: TorchEncoder, trajectories: int) -> None:
        spec, t = encoder.spec, trajectories
        dev = encoder.range_edges.device
        m, s, p = spec.masters, spec.slaves, len(spec.pairs)
        er, ea = encoder.range_edges.numel(), encoder.neg_cos_edges.numel()
        self.encoder = encoder
        self.dx = torch.empty((t, m, s), dtype=DTYPE, device=dev)
        self.dy = torch.empty_like(self.dx)
        self.square = torch.empty_like(self.dx)
        self.square_y = torch.empty_like(self.dx)
        self.dot = torch.empty((t, p, s), dtype=DTYPE, device=dev)
        self.dot_y = torch.empty_like(self.dot)
        self.norm = torch.empty_like(self.dot)
        if encoder.single_pair is not None:
            i, j = encoder.single_pair
            self.pair_views: tuple[torch.Tensor, ...] | None = (
                self.dx[:, i : i + 1], self.dx[:, j : j + 1], self.dy[:, i : i + 1], self.dy[:, j : j + 1]
            )
        else:
            self.pair_views = None
        self.z_heading = torch.zeros((t, m, 1), dtype=DTYPE, device=dev)
        self.z_range = torch.zeros((t, m, s, er), dtype=DTYPE, device=dev)
        self.z_angle = torch.zeros((t, p, s, ea), dtype=DTYPE, device=dev)
        self.z_heading_2d, self.z_range_2d = self.z_heading.view(t, m), self.z_range.view(t, -1)
        self.z_angle_2d = self.z_angle.view(t, -1)
        self.scaled = torch.empty((t, m, 1), dtype=DTYPE, device=dev)
        self.turns = torch.empty_like(self.scaled)
        self.range_edges = encoder.range_edges  # a range counts the edges ≤ it
        self.cos_thresholds = -encoder.neg_cos_edges  # an angle counts the thresholds ≥ its |cos| (exact negation)
        self.w_heading = encoder.w_heading.contiguous()
        self.w_range = encoder.w_range.view(m, s, 1).expand(m, s, er).reshape(-1).contiguous()
        self.w_angle = encoder.w_angle.view(p, s, 1).expand(p, s, ea).reshape(-1).contiguous()
        self.heading_bins = float(spec.heading_bins)

    def geometry(
        self, x_m: torch.Tensor, y_m: torch.Tensor, slave_x_m: torch.Tensor, slave_y_m: torch.Tensor,
        ranges: torch.Tensor, cos_abs: torch.Tensor,
    ) -> None:
        """Write ``TorchEncoder.geometry`` of masters (T, M, 1) and slaves (S,) into ``ranges`` (T, M, S), ``cos_abs`` (T, P, S)."""
        enc = self.encoder
        dx, dy, square = self.dx, self.dy, self.square
        torch.sub(x_m, slave_x_m, out=dx)
        torch.sub(y_m, slave_y_m, out=dy)
        torch.mul(dx, dx, out=square)
        torch.mul(dy, dy, out=self.square_y)
        square += self.square_y
        torch.sqrt(square, out=ranges)
        if self.pair_views is not None:
            dxi, dxj, dyi, dyj = self.pair_views
            i, j = enc.single_pair  # type: ignore[misc]
            ri, rj = ranges[:, i : i + 1], ranges[:, j : j + 1]
        else:
            pi, pj = enc.pair_i, enc.pair_j
            dxi, dxj, dyi, dyj = dx[:, pi], dx[:, pj], dy[:, pi], dy[:, pj]
            ri, rj = ranges[:, pi], ranges[:, pj]
        torch.mul(dxi, dxj, out=self.dot)
        torch.mul(dyi, dyj, out=self.dot_y)
        self.dot += self.dot_y
        torch.mul(ri, rj, out=self.norm)
        torch.div(self.dot.abs_(), self.norm.clamp_min_(DISTANCE_FLOOR_M), out=cos_abs)

    def keys(
        self, heading_rad: torch.Tensor, ranges_4d: torch.Tensor, cos_4d: torch.Tensor, offset: torch.Tensor,
        out: torch.Tensor,
    ) -> None:
        """Write the state keys of ``TorchEncoder.keys_of`` into ``out`` (T,).

        Args:
            heading_rad: Master headings (T, M, 1).
            ranges_4d: Ranges (T, M, S, 1) (a view of the geometry).
            cos_4d: |cos| (T, P, S, 1).
            offset: The phase term of the key, a 0-d float64 tensor (``phase_offset``).
            out: Keys (T,), float64.
        """
        q, turns = self.scaled, self.turns
        torch.mul(heading_rad, self.encoder.heading_scale, out=q)
        q.floor_()  # the unwrapped heading bin q, an integer
        torch.div(q, self.heading_bins, out=turns)  # q mod H = q − H·floor(q / H), exact for |q| < 2^40
        turns.floor_()
        torch.add(q, turns, alpha=-self.heading_bins, out=self.z_heading)
        torch.ge(ranges_4d, self.range_edges, out=self.z_range)
        torch.le(cos_4d, self.cos_thresholds, out=self.z_angle)
        torch.addmv(offset, self.z_heading_2d, self.w_heading, out=out)
        torch.addmv(out, self.z_range_2d, self.w_range, out=out)
        if self.w_angle.numel():
            torch.addmv(out, self.z_angle_2d, self.w_angle, out=out)

    def phase_offset(self, step: int) -> torch.Tensor:
        """The key's phase term at ``step`` (0 without time bins), a 0-d float64 tensor."""
        enc = self.encoder
        value = phase(step, enc.spec) * enc.w_time if enc.w_time else 0.0
        return torch.tensor(value, dtype=DTYPE, device=self.scaled.device)
