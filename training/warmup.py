"""Compiling the CPU training kernels ahead of a training, in processes of their own.

numba compiles a kernel at its first call and keeps it in its disk cache (``cache=True``), so only a first
training on a machine pays for it (about 85 s of CPU on a quiet machine: ``_rollout_tabular`` 41 s, the others 44 s).
``compile_kernels`` compiles a group of kernels for the argument types the tabular training passes
(``SIGNATURES``), without torch and without running anything: two processes compile the two groups of
``GROUPS`` at once, and a training started after them loads every kernel from the cache.  Compiling is all
it changes; the kernels are the ones a training would compile itself, bit for bit.

``cached_kernels`` asks numba's disk cache, without compiling, which kernels it already holds for these
signatures (and loads them), so that a run on a warm cache starts no compiling process at all.
``groups_for`` leaves out of ``GROUPS`` the windowed elite that trainings of given costs never call.

``passive_waits`` makes a training process's OpenMP threads sleep while they wait (set before torch starts).

``SIGNATURES`` is written in ``signature_code``'s notation (``float64[2]``: a C-contiguous 2-D array of
float64); ``tests/test_edges2.py`` checks it against the types a training really passes.  A signature that
no longer fits its kernel is skipped (the training then compiles that kernel itself, as without this module).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from training.config import CostConfig

#: Each kernel's argument types, as the tabular training (``training.rollout``, ``training.ce``) passes them.
SIGNATURES: dict[str, str] = {
    "_rollout_tabular": "float64[2], float64[1], float64[1], float64, float64[2], float64[2], int64[1], int64[1], "
    "float64[1], float64[1], float64, int64[1], float64[1], int64[1], int64[1], float64, int64[2], int64[2], "
    "int64[3], int64, float64[3], int64[2], float64[3], int64, float64[1], bool, float64[2], float64[3], "
    "float64[1], float64[1], float64[3], float64[4], float64[4], int64[2], int64[3], int64[3], float64[4], "
    "float64[2], float64[2]",
    "window_elite": "float64[3], int64, int64[3]",
    "window_elite_hard": "float64[3], float64[3], int64, int64[3]",
    "new_keys": "int64[2], int64[2], int64[3], int64[1], int64[2], int64[3], bool[1], int64[2], int64[3], int64[1], "
    "int64[1]",
    "node_costs": "float64[4], float64[4], int64[1], int64[1], float64[1], bool, float64[2], float64[2], float64[3]",
    "merge_keys": "int64[2], int64[2], int64[3], int64[1], int64[2], int64[3], int64[1]",
    "counting_update": "int64[2], int64[2], int64[1], int64, int64[2], int64[3], bool[1], float64[3], float64[3], "
    "float64",
    "build_hash": "int64[2], int64[2], int64[1], int64[2], int64[2]",
}

#: Two groups of about equal compile time: the rollout alone, and every other kernel.
GROUPS: tuple[tuple[str, ...], ...] = (
    ("_rollout_tabular",),
    ("window_elite", "window_elite_hard", "new_keys", "node_costs", "merge_keys", "counting_update", "build_hash"),
)


def groups_for(costs: Sequence[CostConfig]) -> list[tuple[str, ...]]:
    """``GROUPS`` less the windowed elite no training of ``costs`` calls: ``window_elite_hard`` where every
    cost is soft, ``window_elite`` where every one is hard; a cost whose window the training job decides
    (``CostConfig.window_by_job``, ``training.job.resolved_window``) keeps both."""
    soft = all(not c.window_by_job and not c.hard_window for c in costs)
    hard = all(not c.window_by_job and c.hard_window for c in costs)
    unused = {"window_elite_hard"} if soft else {"window_elite"} if hard else set()
    return [kept for kept in (tuple(n for n in group if n not in unused) for group in GROUPS) if kept]


def signature_code(numba_type: Any) -> str:
    """``float64[2]`` for a C-contiguous 2-D float64 array type, ``int64`` for a scalar (``SIGNATURES``' notation)."""
    from numba.core import types

    if isinstance(numba_type, types.Array):
        if numba_type.layout != "C" or not numba_type.mutable:
            return repr(numba_type)  # a layout this notation cannot write: it never equals an entry
        return f"{numba_type.dtype}[{numba_type.ndim}]"
    return str(numba_type)


def numba_types(codes: str) -> tuple[Any, ...]:
    """The numba argument types of ``SIGNATURES``' notation, e.g. ``"float64[2], int64"``."""
    import numba
    import numpy as np
    from numba.core import types

    out: list[Any] = []
    for code in (c.strip() for c in codes.split(",")):
        name, _, dims = code.partition("[")
        scalar = numba.from_dtype(np.dtype(name))
        out.append(types.Array(scalar, int(dims.rstrip("]")), "C") if dims else scalar)
    return tuple(out)


def passive_waits() -> None:
    """Let this process's OpenMP threads sleep, not spin, while they wait (unless ``OMP_WAIT_POLICY`` is set).

    Read once, when an OpenMP runtime starts (torch's at import, numba's at its first parallel loop): called
    by ``cenav`` before any command runs (its child processes inherit it) and first in reproduce's training
    process (for ``eval.reproduce`` called from Python).  It changes no result, only how idle threads wait: spinning threads took a default
    ``cenav train paper`` 11–14 s of CPU against 7–8 s sleeping, on two cores shared with another job.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def compile_kernels(names: Sequence[str]) -> dict[str, float]:
    """Compile (or load from numba's disk cache) the kernels ``names`` of ``training.kernel``.

    Returns:
        Seconds each kernel took; a kernel whose signature no longer fits is left out.
    """
    from training import kernel

    kernel.configure_threading()
    seconds: dict[str, float] = {}
    for name in names:
        start = time.perf_counter()
        try:
            getattr(kernel, name).compile(numba_types(SIGNATURES[name]))
        except Exception:
            continue
        seconds[name] = time.perf_counter() - start
    return seconds


def cached_kernels(names: Sequence[str]) -> list[str]:
    """The kernels of ``names`` that numba's disk cache holds for their ``SIGNATURES`` (for this numba, this
    machine and the kernels' source as it is), each loaded into this process; nothing is compiled.

    A kernel whose cache cannot be read, or whose signature no longer fits, counts as not cached (its
    compiling is then left to ``compile_kernels``, or to the training).
    """
    from training import kernel

    kernel.configure_threading()
    held: list[str] = []
    for name in names:
        dispatcher = getattr(kernel, name)
        try:
            signature = numba_types(SIGNATURES[name])
            if dispatcher._cache.load_overload(signature, dispatcher.targetctx) is None:
                continue
            dispatcher.compile(signature)  # registers the cached code (loaded again, in milliseconds)
        except Exception:
            continue
        held.append(name)
    return held
