"""The MDP of Table 2 in torch: the planning problem as tensors and a batched state encoder.

The encoder computes what ``agents.planning.policy.encode_features`` / ``state_keys`` compute (tested equal),
with the very equations of ``agents.planning.state`` on tensors (``xp=torch``); the mixed-radix key is a
float64 product (exact: keys stay below 2^53, which ``StateSpec.check`` enforces).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.models.kinematics import zero_turn_action
from agents.planning import state
from agents.planning.planners import PlanningProblem
from agents.planning.policy import StateSpec, phase
from agents.planning.state import DISTANCE_FLOOR_M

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
        zero_action=zero_turn_action(problem.actions_rps),
    )


class TorchEncoder:
    """Batched Table 2 encoder: master tensors (..., M) and slave positions (S,) or (..., S) of one node.

    Every equation is ``agents.planning.state``'s, called with ``xp=torch`` (tested bit-identical to the
    numpy encoder of ``agents.planning.policy``).
    """

    def __init__(self, spec: StateSpec, device: torch.device | str = "cpu") -> None:
        spec.check()
        self.spec = spec
        m, s, p = spec.masters, spec.slaves, len(spec.pairs)
        self.pair_i = torch.tensor([a for a, _ in spec.pairs], dtype=torch.long, device=device)
        self.pair_j = torch.tensor([b for _, b in spec.pairs], dtype=torch.long, device=device)
        self.range_edges = torch.tensor(spec.range_edges_m, dtype=DTYPE, device=device)
        self.cos_thresholds = torch.tensor(spec.angle_cos_thresholds, dtype=DTYPE, device=device)
        self.floor_m = torch.tensor(DISTANCE_FLOOR_M, dtype=DTYPE, device=device)
        self.weights = torch.tensor(spec.weights, dtype=DTYPE, device=device)
        self.w_heading, self.w_range = self.weights[:m], self.weights[m : m + m * s]
        self.w_angle = self.weights[m + m * s : m + m * s + p * s]
        self.w_time = float(spec.weights[-1]) if spec.time_bins > 1 else 0.0

    def geometry(
        self,
        x_m: torch.Tensor,
        y_m: torch.Tensor,
        slave_x_m: torch.Tensor,
        slave_y_m: torch.Tensor,
        out: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(ranges (..., M, S), cos_abs (..., P, S))``: ``agents.planning.state.pair_geometry``.

        ``out`` receives the two results (preallocated rollout buffers) when given.
        """
        ranges, cos_abs = state.pair_geometry(x_m, y_m, slave_x_m, slave_y_m, self.spec.pairs, self.floor_m, torch)
        if out is None:
            return ranges, cos_abs
        out[0].copy_(ranges)
        out[1].copy_(cos_abs)
        return out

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
        spec = self.spec
        hb = state.heading_bin(heading_rad, spec.heading_bins, torch).long()
        rb = state.range_bin(ranges, spec.range_edges_m).reshape(*lead, -1)
        ab = state.angle_bin(cos_abs, spec.angle_cos_thresholds).reshape(*lead, -1)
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
        """``keys`` from headings and an already computed geometry (``agents.planning.state.mixed_radix_key``)."""
        return state.mixed_radix_key(self.features_of(heading_rad, ranges, cos_abs, step).to(DTYPE), self.weights)

    def workspace(self, trajectories: int) -> StepWorkspace:
        """Preallocated buffers for the rollout step of ``trajectories`` trajectories (see ``StepWorkspace``)."""
        return StepWorkspace(self, trajectories)


class StepWorkspace:
    """One rollout step's geometry and state keys into preallocated buffers, for the tabular torch rollout.

    Master tensors are (T, M, 1) here (they broadcast against a node's slave positions (S,)).  The
    equations are ``agents.planning.state``'s, as in ``TorchEncoder`` (tested bit-identical); the key's
    digits go into one float64 matrix (T, F) whose product with the radix weights is the mixed-radix sum
    (every product and partial sum is an integer below 2^53, ``StateSpec.check``, so it is exact in any
    summation order).
    """

    def __init__(self, encoder: TorchEncoder, trajectories: int) -> None:
        spec, t = encoder.spec, trajectories
        dev = encoder.range_edges.device
        m, s, p = spec.masters, spec.slaves, len(spec.pairs)
        self.encoder = encoder
        self.dx = torch.empty((t, m, s), dtype=DTYPE, device=dev)  # offsets master − slave
        self.dy = torch.empty_like(self.dx)
        # one pair (two masters): views into the offset buffers, valid at every step; gathers otherwise
        self.pair_views = (state.pair_rows(self.dx, spec.pairs), state.pair_rows(self.dy, spec.pairs)) if len(spec.pairs) == 1 else None
        self.digits = torch.zeros((t, m + m * s + p * s), dtype=DTYPE, device=dev)  # headings, ranges, angles
        self.weights = encoder.weights[: m + m * s + p * s].contiguous()  # the phase enters as an offset
        self.range_edges = encoder.range_edges  # views of the encoding for the kernel engine
        self.cos_thresholds = encoder.cos_thresholds

    def geometry(
        self, x_m: torch.Tensor, y_m: torch.Tensor, slave_x_m: torch.Tensor, slave_y_m: torch.Tensor,
        ranges: torch.Tensor, cos_abs: torch.Tensor,
    ) -> None:
        """Write ``TorchEncoder.geometry`` of masters (T, M, 1) and slaves (S,) into ``ranges`` (T, M, S), ``cos_abs`` (T, P, S).

        The same ``agents.planning.state`` equations on persistent offset buffers (fewer tensor operations).
        """
        torch.sub(x_m, slave_x_m, out=self.dx)
        torch.sub(y_m, slave_y_m, out=self.dy)
        ranges.copy_(state.range_m(self.dx, self.dy, torch))
        if not self.encoder.spec.pairs:
            return
        pairs = self.encoder.spec.pairs
        (dxi, dxj), (dyi, dyj) = self.pair_views or (state.pair_rows(self.dx, pairs), state.pair_rows(self.dy, pairs))
        ri, rj = state.pair_rows(ranges, pairs)
        cos_abs.copy_(state.subtended_cos_abs(dxi, dyi, dxj, dyj, ri, rj, self.encoder.floor_m, torch))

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
        spec, t = self.encoder.spec, heading_rad.shape[0]
        digits = (
            state.heading_bin(heading_rad, spec.heading_bins, torch).view(t, -1),
            state.range_bin(ranges_4d, spec.range_edges_m).view(t, -1),
            state.angle_bin(cos_4d, spec.angle_cos_thresholds).view(t, -1),
        )
        torch.cat(digits, dim=1, out=self.digits)  # float64: the integer bins are exact
        torch.addmv(offset, self.digits, self.weights, out=out)

    def phase_offset(self, step: int) -> torch.Tensor:
        """The key's phase term at ``step`` (0 without time bins), a 0-d float64 tensor."""
        enc = self.encoder
        value = phase(step, enc.spec) * enc.w_time if enc.w_time else 0.0
        return torch.tensor(value, dtype=DTYPE, device=self.digits.device)
