"""A process-local memo of bounded size, for results that every seed of a study shares.

A deterministic plan, a planned path or a bound repeats on every seed of a Monte Carlo study; a worker
keeps the latest few it computed.  The oldest entry leaves first, so memory stays bounded however many
scenarios a process sees.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Generic, TypeVar

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class BoundedMemo(Generic[K, V]):
    """At most ``size`` entries by key; putting one more drops the oldest."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"a memo holds at least one entry, got {size}")
        self._size = size
        self._items: dict[K, V] = {}

    def get(self, key: K) -> V | None:
        """The value kept for ``key``, or None."""
        return self._items.get(key)

    def put(self, key: K, value: V) -> None:
        """Keep ``value`` for ``key``, dropping the oldest entry if the memo is full."""
        if key not in self._items and len(self._items) >= self._size:
            del self._items[next(iter(self._items))]
        self._items[key] = value

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        """Forget every entry."""
        self._items.clear()
