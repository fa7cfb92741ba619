"""Visited-state index of B independent training runs: state key → parameter row, in torch.

Memory grows with the states the elites visit, never with the joint state space.  Rows are append-only
(row 0 is the shared "never visited" row, rows 1.. are states in the order they were first seen), so the
parameters and any optimiser state never move; a sorted copy of the keys answers look-ups with one
batched ``searchsorted`` per rollout step.
"""

from __future__ import annotations

import torch

INF = float("inf")


class VisitedIndex:
    """Per-run sorted state keys and their rows.

    Attributes:
        sorted_keys: Shape (B, C+1), float64, ascending, padded with +inf (the last column always is).
        sorted_rows: Shape (B, C+1), int64, the row of each sorted key (0 in the padding).
        counts: Shape (B,), visited states per run.
    """

    def __init__(self, runs: int, capacity: int = 256, device: torch.device | str = "cpu") -> None:
        self.sorted_keys = torch.full((runs, capacity + 1), INF, dtype=torch.float64, device=device)
        self.sorted_rows = torch.zeros((runs, capacity + 1), dtype=torch.long, device=device)
        self.counts = torch.zeros(runs, dtype=torch.long, device=device)

    @property
    def capacity(self) -> int:
        """Rows available per run (row 0 excluded)."""
        return int(self.sorted_keys.shape[1]) - 1

    @property
    def runs(self) -> int:
        """Number of runs B."""
        return int(self.sorted_keys.shape[0])

    def lookup(self, keys: torch.Tensor) -> torch.Tensor:
        """Rows of ``keys`` (B, K): the state's row, or 0 where it was never visited (or the key is NaN)."""
        pos = torch.searchsorted(self.sorted_keys, keys).clamp_max_(self.capacity)  # NaN sorts past the end
        hit = self.sorted_keys.gather(1, pos) == keys
        return torch.where(hit, self.sorted_rows.gather(1, pos), 0)

    def insert(self, keys: torch.Tensor, active: torch.Tensor | None = None) -> int:
        """Add the keys (B, K) not yet present (duplicates allowed) for the ``active`` runs.

        Returns:
            The capacity after the insertion (grown by doubling when needed); callers grow their
            parameter tensors to ``capacity + 1`` rows.
        """
        cand, _ = keys.sort(dim=1)
        dup = torch.zeros_like(cand, dtype=torch.bool)
        dup[:, 1:] = cand[:, 1:] == cand[:, :-1]
        pos = torch.searchsorted(self.sorted_keys, cand).clamp_max_(self.capacity)
        known = self.sorted_keys.gather(1, pos) == cand
        drop = dup | known | ~torch.isfinite(cand)
        if active is not None:
            drop |= ~active.unsqueeze(1)
        cand = torch.where(drop, INF, cand).sort(dim=1).values
        fresh = torch.isfinite(cand)
        n_new = fresh.sum(dim=1)
        need = int((self.counts + n_new).max())
        if need > self.capacity:
            self._grow(need)
        new_rows = torch.where(fresh, self.counts.unsqueeze(1) + torch.cumsum(fresh.long(), dim=1), 0)
        keys_now, rows_now = self.sorted_keys[:, :-1], self.sorted_rows[:, :-1]
        merged_keys, merged_rows = merge_sorted(keys_now, rows_now, cand, new_rows)
        keys_now.copy_(merged_keys[:, : self.capacity])
        rows_now.copy_(merged_rows[:, : self.capacity])
        self.counts += n_new
        return self.capacity

    def reserve(self, need: int) -> None:
        """Make room for ``need`` visited keys per run (the capacity doubles until it fits)."""
        if need > self.capacity:
            self._grow(need)

    def _grow(self, need: int) -> None:
        cap = self.capacity
        while cap < need:
            cap *= 2
        extra = cap - self.capacity
        b, dev = self.runs, self.sorted_keys.device
        self.sorted_keys = torch.cat(
            [self.sorted_keys, torch.full((b, extra), INF, dtype=torch.float64, device=dev)], dim=1
        )
        self.sorted_rows = torch.cat([self.sorted_rows, torch.zeros((b, extra), dtype=torch.long, device=dev)], dim=1)

    def keys_of(self, run: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``(keys, rows)`` of one run's visited states, keys ascending."""
        n = int(self.counts[run])
        return self.sorted_keys[run, :n].clone(), self.sorted_rows[run, :n].clone()

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Tensors for a checkpoint."""
        return {"sorted_keys": self.sorted_keys, "sorted_rows": self.sorted_rows, "counts": self.counts}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore from ``state_dict``."""
        dev = self.sorted_keys.device
        self.sorted_keys = state["sorted_keys"].to(dev).clone()
        self.sorted_rows = state["sorted_rows"].to(dev).clone()
        self.counts = state["counts"].to(dev).clone()


def merge_sorted(
    keys: torch.Tensor, rows: torch.Tensor, new_keys: torch.Tensor, new_rows: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Merge two per-row ascending key arrays (B, C) and (B, K) with their rows, without sorting.

    The result is what a stable sort of the concatenation gives (``keys`` first among equal keys): a new
    key lands at its index plus the number of old keys ≤ it, an old key at its index plus the number of
    new keys < it (together a permutation of the slots).
    """
    b, c = keys.shape
    k = new_keys.shape[1]
    old_le = torch.searchsorted(keys.contiguous(), new_keys, right=True)  # old keys ≤ each new key
    at_new = old_le + torch.arange(k, device=keys.device)
    # new keys < old key i  ⇔  (old keys ≤ that new key) ≤ i: a running count of old_le's values
    hist = torch.zeros((b, c + 1), dtype=torch.long, device=keys.device)
    hist.scatter_add_(1, old_le, torch.ones_like(old_le))
    at_old = torch.cumsum(hist[:, :c], dim=1)
    at_old += torch.arange(c, device=keys.device)
    merged_keys = torch.empty((b, c + k), dtype=keys.dtype, device=keys.device)
    merged_rows = torch.empty((b, c + k), dtype=rows.dtype, device=rows.device)
    merged_keys.scatter_(1, at_old, keys)
    merged_keys.scatter_(1, at_new, new_keys)
    merged_rows.scatter_(1, at_old, rows)
    merged_rows.scatter_(1, at_new, new_rows)
    return merged_keys, merged_rows
