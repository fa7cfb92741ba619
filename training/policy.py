"""Torch softmax policies of B independent runs: action distributions per state and master.

* ``TabularPolicy``: one row per visited state (``training.table.VisitedIndex``), holding probabilities
  for the counting update of eq. (25) or logits for the gradient update.  Row 0 is the never-visited state:
  uniform when sampled, the zero-turn action when greedy.
* ``FactoredPolicy``: logits summed over the state's features (a table per feature value), trained by the
  gradient update; it generalises to states no elite visited.

Both sample by inverse CDF from pre-drawn uniforms (one generator per run draws them), so a run's
samples never depend on the other runs in the batch.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from agents.planning.policy import FactoredPolicy as NumpyFactored
from agents.planning.policy import PolicyTable, StateSpec, feature_offsets
from training.table import VisitedIndex

DTYPE = torch.float64


def _cdf(probs: torch.Tensor) -> torch.Tensor:
    """Cumulative distribution over the last axis with its last entry set above any uniform draw."""
    cdf = torch.cumsum(probs, dim=-1)
    cdf[..., -1] = 2.0
    return cdf


def sample_from_cdf(cdf_rows: torch.Tensor, uniforms: torch.Tensor) -> torch.Tensor:
    """Inverse-CDF samples: ``cdf_rows`` (T, M, A), ``uniforms`` (T, M) in [0, 1) → actions (T, M)."""
    return torch.searchsorted(cdf_rows, uniforms.unsqueeze(-1), right=True).squeeze(-1)


class TabularPolicy:
    """Visited-state table of B runs, M masters and A actions."""

    needs = "keys"

    def __init__(
        self,
        spec: StateSpec,
        runs: int,
        n_actions: int,
        zero_action: int,
        parametrisation: str = "probs",
        capacity: int = 256,
        device: torch.device | str = "cpu",
    ) -> None:
        self.spec, self.runs, self.n_actions, self.zero_action = spec, runs, n_actions, zero_action
        self.masters = spec.masters
        self.parametrisation = parametrisation
        self.device = torch.device(device)
        self.index = VisitedIndex(runs, capacity, self.device, words=spec.stored_words)
        fill = 1.0 / n_actions if parametrisation == "probs" else 0.0
        self.table = torch.full((runs, capacity + 1, self.masters, n_actions), fill, dtype=DTYPE, device=self.device)
        self.cdf_flat = torch.empty(0, dtype=DTYPE, device=self.device)
        self.row_offset = torch.zeros((runs, 1), dtype=torch.long, device=self.device)
        self._greedy: torch.Tensor | None = None
        self.refresh()

    # ---- parameters -----------------------------------------------------------------------------------
    def probs(self) -> torch.Tensor:
        """Probabilities (B, C+1, M, A)."""
        return self.table if self.parametrisation == "probs" else torch.softmax(self.table, dim=-1)

    def refresh(self, flat_rows: torch.Tensor | None = None) -> None:
        """Recompute the sampling CDF after the parameters changed (all rows, or only ``flat_rows``)."""
        b, rows = self.table.shape[:2]
        if flat_rows is None or self.cdf_flat.shape[0] != b * rows:
            self.cdf_flat = _cdf(self.probs().detach()).reshape(b * rows, -1)
            self.row_offset = (torch.arange(b, device=self.device) * rows).unsqueeze(1)
        else:
            probs = self.table.detach().reshape(b * rows, self.masters, self.n_actions)[flat_rows]
            if self.parametrisation != "probs":
                probs = torch.softmax(probs, dim=-1)
            self.cdf_flat[flat_rows] = _cdf(probs).reshape(flat_rows.shape[0], -1)
        self._greedy = None

    def changed(self) -> None:
        """Forget what was derived from the parameters (the greedy actions) after an in-place update."""
        self._greedy = None

    @property
    def greedy_flat(self) -> torch.Tensor:
        """Greedy action per flattened row (B·(C+1), M); the never-visited row takes the zero turn."""
        if self._greedy is None:
            greedy = self.probs().detach().argmax(dim=-1)
            greedy[:, 0] = self.zero_action
            self._greedy = greedy.reshape(-1, self.masters)
        return self._greedy

    def grow(self, capacity: int) -> None:
        """Make room for ``capacity`` visited rows per run (new rows hold the initial distribution)."""
        extra = capacity + 1 - self.table.shape[1]
        if extra <= 0:
            return
        fill = 1.0 / self.n_actions if self.parametrisation == "probs" else 0.0
        pad = torch.full((self.runs, extra, self.masters, self.n_actions), fill, dtype=DTYPE, device=self.device)
        self.table = torch.cat([self.table.detach(), pad], dim=1)
        self.refresh()

    def insert(self, keys: torch.Tensor, active: torch.Tensor, words: torch.Tensor | None = None) -> None:
        """Give every new state in ``keys`` (B, K) of the active runs a row (``words`` (B, K, W) for hashed keys)."""
        self.grow(self.index.insert(keys, active, words))

    # ---- acting ---------------------------------------------------------------------------------------
    # ``words`` (B, L, W) or (B, K, W): the states' words, which hashed keys need (``VisitedIndex.lookup``)
    def flat_rows(self, keys: torch.Tensor, words: torch.Tensor | None = None) -> torch.Tensor:
        """Row indices into the flattened (B·(C+1)) tables for keys (B, L) → (B·L,)."""
        return (self.index.lookup(keys, words) + self.row_offset).reshape(-1)

    def act(self, state: torch.Tensor, uniforms: torch.Tensor | None, words: torch.Tensor | None = None) -> torch.Tensor:
        """Actions (B·L, M) for state keys (B, L): sampled with ``uniforms`` (B·L, M), greedy if None."""
        rows = self.flat_rows(state, words)
        if uniforms is None:
            return self.greedy_flat.index_select(0, rows)
        cdf = self.cdf_flat.index_select(0, rows).view(rows.shape[0], self.masters, self.n_actions)
        return sample_from_cdf(cdf, uniforms)

    def act_into(
        self, state: torch.Tensor, uniforms: torch.Tensor | None, out: torch.Tensor, words: torch.Tensor | None = None
    ) -> None:
        """``act`` written into ``out`` (B·L, M, 1); ``uniforms`` (B·L, M, 1) or None (greedy)."""
        rows = self.flat_rows(state, words)
        if uniforms is None:
            out.copy_(self.greedy_flat.index_select(0, rows).unsqueeze(-1))
            return
        cdf = self.cdf_flat.index_select(0, rows).view(rows.shape[0], self.masters, self.n_actions)
        torch.searchsorted(cdf, uniforms, right=True, out=out)

    def probabilities(self, state: torch.Tensor, words: torch.Tensor | None = None) -> torch.Tensor:
        """Action distributions (B, L, M, A) of state keys (B, L)."""
        rows = self.index.lookup(state, words)
        probs = self.probs().detach()
        return probs.gather(1, rows[..., None, None].expand(-1, -1, self.masters, self.n_actions))

    def log_likelihood(
        self, state: torch.Tensor, actions: torch.Tensor, words: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Mean log π(a | s) per run over (B, K) keys and (B, K, M) actions (differentiable) → (B,)."""
        rows = self.index.lookup(state, words)
        logits = self.table.gather(1, rows[..., None, None].expand(-1, -1, self.masters, self.n_actions))
        logp = torch.log_softmax(logits, dim=-1).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        return logp.sum(dim=-1).mean(dim=-1)

    # ---- export ---------------------------------------------------------------------------------------
    def export(self, run: int, actions_rps: np.ndarray, meta: dict[str, Any]) -> PolicyTable:
        """The numpy policy of one run (visited rows only)."""
        keys, rows = self.index.keys_of(run)
        probs = self.probs().detach()[run].index_select(0, rows)
        words = self.index.words[run].index_select(0, rows)
        return PolicyTable(
            self.spec,
            np.asarray(actions_rps, dtype=float),
            keys.cpu().numpy().astype(np.int64),
            probs.cpu().numpy().astype(float),
            meta,
            words.cpu().numpy().astype(np.int64),
        )

    def state_dict(self) -> dict[str, Any]:
        """Tensors for a checkpoint."""
        return {"table": self.table.detach(), "index": self.index.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from ``state_dict``."""
        self.table = state["table"].to(self.device).clone()
        self.index.load_state_dict(state["index"])
        self.refresh()


class FactoredPolicy:
    """logit(s, m, a) = bias[m, a] + Σ_f W_f[value_f(s), m, a], for B runs."""

    needs = "features"

    def __init__(
        self, spec: StateSpec, runs: int, n_actions: int, zero_action: int, device: torch.device | str = "cpu"
    ) -> None:
        self.spec, self.runs, self.n_actions, self.zero_action = spec, runs, n_actions, zero_action
        self.masters = spec.masters
        self.device = torch.device(device)
        self.offsets = torch.as_tensor(feature_offsets(spec), device=self.device)
        total = int(sum(spec.radices))
        self.table = torch.zeros((runs, total, self.masters, n_actions), dtype=DTYPE, device=self.device)
        self.bias = torch.zeros((runs, self.masters, n_actions), dtype=DTYPE, device=self.device)
        self.row_offset = (torch.arange(runs, device=self.device) * total).view(runs, 1, 1)

    def parameters(self) -> list[torch.Tensor]:
        """The trainable tensors."""
        return [self.table, self.bias]

    def refresh(self) -> None:
        """Nothing is cached."""

    def insert(self, keys: torch.Tensor, active: torch.Tensor, words: torch.Tensor | None = None) -> None:
        """No index to maintain."""

    def logits(self, features: torch.Tensor) -> torch.Tensor:
        """Logits (B, L, M, A) of features (B, L, F)."""
        b, samples, f = features.shape
        idx = (features + self.offsets + self.row_offset).reshape(-1)
        flat = self.table.reshape(-1, self.masters * self.n_actions).index_select(0, idx)
        summed = flat.view(b, samples, f, self.masters, self.n_actions).sum(dim=2)
        return summed + self.bias.unsqueeze(1)

    def act(self, state: torch.Tensor, uniforms: torch.Tensor | None, words: torch.Tensor | None = None) -> torch.Tensor:
        """Actions (B·L, M) for features (B, L, F) (``words`` unused: features are the state)."""
        with torch.no_grad():
            logits = self.logits(state)
        flat = logits.reshape(-1, self.masters, self.n_actions)
        if uniforms is None:
            return flat.argmax(dim=-1)
        return sample_from_cdf(_cdf(torch.softmax(flat, dim=-1)), uniforms)

    def probabilities(self, state: torch.Tensor, words: torch.Tensor | None = None) -> torch.Tensor:
        """Action distributions (B, L, M, A) of features (B, L, F)."""
        with torch.no_grad():
            return torch.softmax(self.logits(state), dim=-1)

    def log_likelihood(
        self, state: torch.Tensor, actions: torch.Tensor, words: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Mean log π(a | s) per run over features (B, K, F) and actions (B, K, M) → (B,)."""
        logp = torch.log_softmax(self.logits(state), dim=-1).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        return logp.sum(dim=-1).mean(dim=-1)

    def export(self, run: int, actions_rps: np.ndarray, meta: dict[str, Any]) -> NumpyFactored:
        """The numpy policy of one run."""
        return NumpyFactored(
            self.spec,
            np.asarray(actions_rps, dtype=float),
            self.offsets.cpu().numpy(),
            self.table.detach()[run].cpu().numpy(),
            self.bias.detach()[run].cpu().numpy(),
            meta,
        )

    def state_dict(self) -> dict[str, Any]:
        """Tensors for a checkpoint."""
        return {"table": self.table.detach(), "bias": self.bias.detach()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from ``state_dict``."""
        self.table = state["table"].to(self.device).clone()
        self.bias = state["bias"].to(self.device).clone()


TorchPolicy = TabularPolicy | FactoredPolicy
