"""The MDP of Table 2 in torch: the planning problem as tensors and a batched state encoder.

The encoder computes what ``agents.planning.policy.encode_features`` / ``state_keys`` / ``check_words``
compute (tested equal), with the very equations of ``agents.planning.state`` on tensors (``xp=torch``):
int64 digits, int64 words (exact mixed-radix numbers below 2^63) and int64 keys — the word itself for a
state space below 2^63 states, its 63-bit hash otherwise (elementwise integer operations only, so the
same on a GPU).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.models.kinematics import zero_turn_action
from agents.planning import state
from agents.planning.planners import PlanningProblem
from agents.planning.policy import StateSpec, phase
from agents.planning.state import DISTANCE_FLOOR_M, NO_KEY
from training.cost import depth_offsets_m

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
        depth_m: Slave − master depth of every pair at nodes 0..N, (N+1, M, S), metres (the costs' slant
            ranges, ``training.cost.slant_ranges_m``); ``None`` in the flat world.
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
    depth_m: torch.Tensor | None = None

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
        depth_m=None if (depth := depth_offsets_m(problem)) is None else t(depth),
    )


class TorchEncoder:
    """Batched Table 2 encoder: master tensors (..., M) and slave positions (S,) or (..., S) of one node.

    Every equation is ``agents.planning.state``'s, called with ``xp=torch`` (tested bit-identical to the
    numpy encoder of ``agents.planning.policy``).
    """

    def __init__(self, spec: StateSpec, device: torch.device | str = "cpu") -> None:
        spec.check()
        self.spec = spec
        self.pair_i = torch.tensor([a for a, _ in spec.pairs], dtype=torch.long, device=device)
        self.pair_j = torch.tensor([b for _, b in spec.pairs], dtype=torch.long, device=device)
        self.range_edges = torch.tensor(spec.range_edges_m, dtype=DTYPE, device=device)
        self.cos_thresholds = torch.tensor(spec.angle_cos_thresholds, dtype=DTYPE, device=device)
        self.floor_m = torch.tensor(DISTANCE_FLOOR_M, dtype=DTYPE, device=device)
        self.weights = torch.tensor(spec.word_weights, dtype=torch.long, device=device)  # within each word
        self.groups = spec.word_groups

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
        hb = torch.nan_to_num(state.heading_bin(heading_rad, spec.heading_bins, torch), nan=-1.0).long()  # NaN: −1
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
        """Joint state keys (...), int64, equal to ``agents.planning.policy.state_keys``."""
        return self.keys_of(heading_rad, *self.geometry(x_m, y_m, sx, sy), step)

    def keys_of(self, heading_rad: torch.Tensor, ranges: torch.Tensor, cos_abs: torch.Tensor, step: int) -> torch.Tensor:
        """``keys`` from headings and an already computed geometry."""
        return self.state_of(heading_rad, ranges, cos_abs, step)[0]

    def state_of(
        self, heading_rad: torch.Tensor, ranges: torch.Tensor, cos_abs: torch.Tensor, step: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(keys (...), words (..., spec.stored_words))``: ``state_keys`` and ``check_words`` of the features."""
        return self.keys_of_features(self.features_of(heading_rad, ranges, cos_abs, step))

    def keys_of_features(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(keys, stored words)`` of feature vectors (..., F), int64 (``agents.planning.state``)."""
        words = [state.mixed_radix_key(features[..., lo:hi], self.weights[lo:hi]) for lo, hi in self.groups]
        keys = words[0] if self.spec.exact else state.hashed_key(words)
        keys = torch.where((features >= 0).all(dim=-1), keys, NO_KEY)
        return keys, torch.stack(words, dim=-1)[..., : self.spec.stored_words]

    def workspace(self, trajectories: int) -> StepWorkspace:
        """Preallocated buffers for the rollout step of ``trajectories`` trajectories (see ``StepWorkspace``)."""
        return StepWorkspace(self, trajectories)


class StepWorkspace:
    """One rollout step's geometry and state keys into preallocated buffers, for the tabular torch rollout.

    Master tensors are (T, M, 1) here (they broadcast against a node's slave positions (S,)).  The
    equations are ``agents.planning.state``'s, as in ``TorchEncoder`` (tested bit-identical); the key's
    digits go into one int64 matrix (T, F) whose products with the radix weights, summed per word, are
    the words (exact integers below 2^63, in any summation order); the phase digit enters as an offset.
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
        f = m + m * s + p * s
        self.digits = torch.zeros((t, f), dtype=torch.long, device=dev)  # headings, ranges, angles
        self.weighted = torch.zeros_like(self.digits)
        self.weights = encoder.weights[:f].contiguous()  # the phase enters as an offset
        self.spans = tuple((lo, min(hi, f)) for lo, hi in encoder.groups)  # each word's digits in ``digits``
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
        out: torch.Tensor, words_out: torch.Tensor,
    ) -> None:  # fmt: skip
        """Write the state keys and stored words of ``TorchEncoder.state_of`` into ``out`` (T,) and ``words_out``.

        Args:
            heading_rad: Master headings (T, M, 1).
            ranges_4d: Ranges (T, M, S, 1) (a view of the geometry).
            cos_4d: |cos| (T, P, S, 1).
            offset: The phase term of every word, (W,) int64 (``phase_offset``).
            out: Keys (T,), int64.
            words_out: Stored words (T, ``spec.stored_words``), int64 (no column for exact keys).
        """
        spec, t = self.encoder.spec, heading_rad.shape[0]
        headings = torch.nan_to_num(state.heading_bin(heading_rad, spec.heading_bins, torch), nan=-1.0).view(t, -1)
        digits = (
            headings.long(),  # a NaN heading: −1, and the key NO_KEY
            state.range_bin(ranges_4d, spec.range_edges_m).view(t, -1),
            state.angle_bin(cos_4d, spec.angle_cos_thresholds).view(t, -1),
        )
        torch.cat(digits, dim=1, out=self.digits)
        torch.mul(self.digits, self.weights, out=self.weighted)
        if spec.exact:
            torch.sum(self.weighted, dim=1, out=out)
            out += offset[0]
        else:
            words = [self.weighted[:, lo:hi].sum(dim=1) + offset[g] for g, (lo, hi) in enumerate(self.spans)]
            torch.stack(words, dim=1, out=words_out)
            out.copy_(state.hashed_key(words))
        out.masked_fill_((headings < 0).any(dim=1), NO_KEY)

    def phase_offset(self, step: int) -> torch.Tensor:
        """Every word's phase term at ``step`` (zeros without time bins), (W,) int64."""
        spec = self.encoder.spec
        offset = [0] * len(spec.word_groups)
        if spec.time_bins > 1:
            offset[-1] = phase(step, spec) * spec.word_weights[-1]  # the phase is the last digit
        return torch.tensor(offset, dtype=torch.long, device=self.digits.device)
