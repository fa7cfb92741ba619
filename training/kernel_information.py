"""The information cost (``training.cost_information``) as compiled loops (numba), for ``training.kernel``.

Each trajectory carries, per slave, the three components (a, b, c) of its information J = [[a, b], [b, c]]
(m⁻²), started at J_0 and updated at every node k = 1..N by the recursion of
``agents.estimation.information``:

    J⁺ = (Q_{k-1} + J⁻¹)⁻¹ + Σ_i w_i · h_i h_iᵀ,    w_i = p_i / σ_r²,

p_i the delivery probability of master i's ping at its range (``delivery_at``, the table of
``training.cost_information.InformationModel.delivery``; 1 where the table is empty),

with the same closed forms in the same order (the inverse [[c, −b], [−b, a]] / (ac − b²), the masters'
range terms summed in index order before they are added to the prediction, the slaves' traces summed in
index order), so the kernel's cost equals the numpy one to rounding (tested to 1e-12 relative).

``information_update`` is what the rollout kernel calls at each node; ``trace_costs`` costs a finished
rollout from its master track.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import numba
import numpy as np

from training.cost_information import DELIVERY_STEP_M


@numba.njit(cache=True, inline="always", error_model="numpy")
def delivery_at(range_m: float, delivery: Any) -> float:
    """``training.cost_information.delivery_at`` of one range: the table interpolated linearly."""
    last = delivery.shape[0] - 1
    u = range_m / DELIVERY_STEP_M
    k = float(math.floor(u))
    if k > last:
        k = float(last)
    if k < 0.0:
        k = 0.0
    fraction = 0.0 if k >= last else u - k
    lo = int(k)
    hi = min(lo + 1, last)
    return delivery[lo] + fraction * (delivery[hi] - delivery[lo])


@numba.njit(cache=True, error_model="numpy")
def information_start(initial: Any, ja: Any, jb: Any, jc: Any) -> None:
    """Set every slave's information to J_0: ``initial`` (S, 3) into ``ja``, ``jb``, ``jc`` (S,)."""
    for j in range(initial.shape[0]):
        ja[j], jb[j], jc[j] = initial[j, 0], initial[j, 1], initial[j, 2]


@numba.njit(cache=True, error_model="numpy")
def information_update(
    ja: Any, jb: Any, jc: Any, process: Any, x: Any, y: Any, slave_x: Any, slave_y: Any, weights: Any,
    delivery: Any = None, depth: Any = None,
) -> float:  # fmt: skip
    """One node of the recursion for every slave, in place; returns Σ_slaves trace(J⁻¹), m².

    Args:
        ja, jb, jc: The slaves' information components (S,), m⁻² (updated).
        process: Q of the cycle that ends at this node, components (S, 3), m².
        x, y: Master positions at this node (M,), metres.
        slave_x, slave_y: Slave positions at this node (S,), metres.
        weights: 1 / σ_r² per master (M,), m⁻².
        delivery: The delivery probability table (G,); omitted or empty: every ping delivered.
        depth: Slave − master depth of every pair (M, S), metres (slant ranges); omitted or empty: flat.
    """
    total = 0.0
    if depth is None:  # noqa: SIM108 (a statement: numba prunes the branch of an omitted argument)
        dz_m = np.zeros((0, 0))
    else:
        dz_m = depth
    deep = dz_m.shape[0] > 0
    if delivery is None:  # noqa: SIM108 (a statement: numba prunes the branch of an omitted argument)
        table = np.zeros(0)
    else:
        table = delivery
    lossy = table.shape[0] > 0
    for j in range(ja.shape[0]):
        a, b, c = ja[j], jb[j], jc[j]
        det = a * c - b * b  # information.inverse, then + Q, then inverse again (information.predict)
        pa, pb, pc = c / det + process[j, 0], -b / det + process[j, 1], a / det + process[j, 2]
        det = pa * pc - pb * pb
        pa, pb, pc = pc / det, -pb / det, pa / det
        ra, rb, rc = 0.0, 0.0, 0.0
        for i in range(x.shape[0]):  # information.range_information, summed over masters in order
            dx, dy = slave_x[j] - x[i], slave_y[j] - y[i]
            norm2 = dx * dx + dy * dy
            if deep:
                norm2 = norm2 + dz_m[i, j] * dz_m[i, j]
            w = weights[i] * delivery_at(math.sqrt(norm2), table) if lossy else weights[i]
            scale = w / norm2 if norm2 > 0.0 else 0.0
            ta, tb, tc = scale * dx * dx, scale * dx * dy, scale * dy * dy
            if i == 0:
                ra, rb, rc = ta, tb, tc
            else:
                ra, rb, rc = ra + ta, rb + tb, rc + tc
        a, b, c = pa + ra, pb + rb, pc + rc
        ja[j], jb[j], jc[j] = a, b, c
        trace = (a + c) / (a * c - b * b)  # information.trace_of_inverse_m2
        total = trace if j == 0 else total + trace
    return math.inf if (total != total or total == math.inf) else total


@numba.njit(cache=True, parallel=True, error_model="numpy")
def trace_costs(
    master_x: Any,
    master_y: Any,
    slave_x: Any,
    slave_y: Any,
    initial: Any,
    process: Any,
    weights: Any,
    out: Any,
    delivery: Any = None,
    depth: Any = None,
) -> None:
    """``training.cost_information.trace_costs`` of T finished trajectories: R¹ at nodes 1..N into ``out`` (N, T).

    Args:
        master_x, master_y: Master positions at nodes 0..N, (N+1, T, M), metres.
        slave_x, slave_y: Planned slave positions at nodes 0..N, (N+1, S), metres.
        initial: J_0 components (S, 3); process: Q components (N, S, 3); weights: 1 / σ_r² (M,).
        out: Σ_slaves trace(J_k⁻¹) (N, T), m².
        delivery: The delivery probability table (G,); omitted or empty: every ping delivered.
        depth: Slave − master depth (N+1, M, S), metres (slant ranges); omitted or empty: the flat world.
    """
    if delivery is None:  # noqa: SIM108 (a statement: numba prunes the branch of an omitted argument)
        table = np.zeros(0)
    else:
        table = delivery
    if depth is None:  # noqa: SIM108
        dz_m = np.zeros((0, 1, 1))
    else:
        dz_m = depth
    deep = dz_m.shape[0] > 0
    n, t_all = out.shape
    s = slave_x.shape[1]
    for t in numba.prange(t_all):
        ja, jb, jc = np.empty(s), np.empty(s), np.empty(s)
        information_start(initial, ja, jb, jc)
        for k in range(1, n + 1):
            out[k - 1, t] = information_update(
                ja, jb, jc, process[k - 1], master_x[k, t], master_y[k, t], slave_x[k], slave_y[k], weights, table,
                dz_m[k] if deep else dz_m[0:0, 0],
            )


run_trace_costs = cast(Callable[..., None], trace_costs)
