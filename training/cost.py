"""The per-node planning cost of eqs. (16)–(18), as pure functions of ranges and angles.

``xp`` is the array module (numpy by default, torch in the trainer); this module does not import torch.

* Angle cost (16): R¹_k = Σ_slaves Σ_master pairs K·(1 − D) with
  D = 2ζ|sin Δθ| / (ζ² + 1 + sqrt(ζ⁴ + 2ζ² cos 2Δθ + 1)), ζ = r(slave, master_i) / r(slave, master_j) and Δθ the
  angle the slave subtends between the two masters.  D = 1 for ζ = 1 and Δθ = 90°, D = 0 when the slave is
  collinear with the masters.  With two masters there is one pair, as in the paper; with one master there
  is no pair and R¹ = 0.  D depends on Δθ only through |sin Δθ| and cos 2Δθ, so the folded angle serves.
* Distance cost (17), summed over every master–slave pair: C¹·(e^(r_min − r) − 1) below r_min, 0 in
  [r_min, r_fit), C²·(e^(r − r_fit) − 1) in [r_fit, r_max], and the value at the clip beyond r_max.  The
  exponent is in metres and overflows (e^710 is inf in float64), so it is clipped at ``exponent_clip``
  (default 50: e^50 ≈ 5.2e21, far above any angle cost, so any violation still dominates).  A node whose
  cost is NaN (a broken geometry: a NaN range, a master on a slave) costs +inf.
* Total (18): R_k = R¹_k + R²_k at nodes 1..N (after each move); a trajectory costs Σ_k R_k.

Between vehicles at different depths (``depth_m``, a yo-yo profile; ``docs/ocean.md``) the ranges the costs see
are slant ranges √(r² + dz²), r the horizontal range and dz the slave's depth minus the master's at that node
(``slant_ranges_m``, the same in numpy, torch and the kernel); all depths 0 leave the horizontal ranges
untouched.  The state of Table 2 keeps the horizontal geometry.

``cost.kind = "information"`` replaces R¹ by the slaves' predicted position variance
(``training.cost_information``) and, with ``cost.penalty = "auto"``, R² by C · metres outside the window.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.planning.planners import window_excess_m
from training.config import CostConfig


def ordered_sum(values: Any, xp: Any = np, axis: int = -1) -> Any:
    """Sum over ``axis`` in index order, so the result never depends on the batch layout.

    Short axes (≤ 16) are added slice by slice; longer ones take the last entry of a running sum.
    """
    n = values.shape[axis]
    if n <= 16:
        take = (lambda i: values.select(axis, i)) if xp is not np else (lambda i: np.take(values, i, axis))
        out = take(0)
        for i in range(1, n):
            out = out + take(i)
        return out
    return xp.cumsum(values, axis).select(axis, -1) if xp is not np else np.cumsum(values, axis).take(-1, axis)


def depth_offsets_m(problem: Any) -> np.ndarray | None:
    """Slave depth − master depth of every pair at nodes 0..N, (N+1, M, S), metres, from a planning problem's
    sensing model (``agents.planning.planners.SensingModel.depth_offsets_m``); ``None`` for the flat world."""
    sensing = getattr(problem, "sensing", None)
    if sensing is None or not sensing.depth_offsets_m:
        return None
    return np.ascontiguousarray(np.asarray(sensing.depth_offsets_m, dtype=float).transpose(2, 0, 1))


def slant_ranges_m(ranges_m: Any, depth_m: Any, xp: Any = np) -> Any:
    """√(r² + dz²) of horizontal ranges ``ranges_m`` (..., M, S) and depth offsets ``depth_m`` (broadcast
    against them); ``depth_m`` ``None``: the ranges themselves (the flat world, bit for bit)."""
    if depth_m is None:
        return ranges_m
    return xp.sqrt(ranges_m * ranges_m + depth_m * depth_m)


def angle_quality(ratio: Any, cos_abs: Any, xp: Any = np) -> Any:
    """D of eq. (16) from ζ = r_i/r_j and |cos Δθ| (elementwise, in [0, 1])."""
    cos2 = cos_abs * cos_abs
    sin_abs = xp.sqrt(xp.clip(1.0 - cos2, 0.0, 1.0))
    z2 = ratio * ratio
    root = xp.sqrt(xp.clip(z2 * z2 + 2.0 * z2 * (2.0 * cos2 - 1.0) + 1.0, 0.0, None))
    return 2.0 * ratio * sin_abs / (z2 + 1.0 + root)


def _pair_ranges(ranges_m: Any, pairs: tuple[tuple[int, int], ...]) -> tuple[Any, Any]:
    """Ranges to the first and second master of every pair, (..., P, S) (views for a single pair)."""
    if len(pairs) == 1:
        i, j = pairs[0]
        return ranges_m[..., i : i + 1, :], ranges_m[..., j : j + 1, :]
    return ranges_m[..., [a for a, _ in pairs], :], ranges_m[..., [b for _, b in pairs], :]


def angle_cost(
    ranges_m: Any,
    cos_abs: Any,
    pairs: tuple[tuple[int, int], ...],
    k: float,
    xp: Any = np,
    quality: str = "paper",
) -> Any:
    """R¹ of eq. (16) per node: ``ranges_m`` (..., M, S), ``cos_abs`` (..., P, S) → (...).

    ``quality`` is ``"paper"`` (eq. 16) or ``"sine"`` (D = |sin Δθ|).  A master sitting on a slave (range 0)
    makes ζ infinite or zero and the cost NaN, which ``node_costs`` turns into +inf.
    """
    if not pairs:
        return ranges_m.sum(-1).sum(-1) * 0.0
    if quality == "sine":
        d = xp.sqrt(xp.clip(1.0 - cos_abs * cos_abs, 0.0, 1.0))
    else:
        near, far = _pair_ranges(ranges_m, pairs)
        d = angle_quality(near / far, cos_abs, xp)
    return ordered_sum(ordered_sum(k * (1.0 - d), xp), xp)


def distance_penalty(ranges_m: Any, cost: CostConfig, xp: Any = np) -> Any:
    """R² of eq. (17) for every range, elementwise, with the exponent clipped at ``cost.exponent_clip``.

    The excess beyond the band is ``agents.planning.planners.window_excess_m``; NaN stays NaN.
    With ``cost.linear_penalty`` the penalty is C · excess instead (beyond r_max still the value at the clip).
    """
    excess = window_excess_m(ranges_m, (cost.r_min_m, cost.r_fit_m), xp)
    coef: Any = cost.c1
    if cost.c1 != cost.c2:
        coef = xp.where(ranges_m < cost.r_min_m, xp.full_like(ranges_m, cost.c1), xp.full_like(ranges_m, cost.c2))
    if cost.linear_penalty:  # cost.penalty = "linear": C · metres outside the window, no exponent
        out = coef * excess
    else:
        out = coef * (xp.exp(xp.clip(excess, None, cost.exponent_clip)) - 1.0)
    if math.isfinite(cost.r_max_m):
        beyond = cost.c2 * (math.exp(cost.exponent_clip) - 1.0)
        out = xp.where(ranges_m > cost.r_max_m, xp.full_like(ranges_m, beyond), out)
    return out


def distance_cost(ranges_m: Any, cost: CostConfig, xp: Any = np) -> Any:
    """R² of eq. (17) per node, summed over every master–slave pair: (..., M, S) → (...)."""
    return ordered_sum(ordered_sum(distance_penalty(ranges_m, cost, xp), xp), xp)


def node_costs(
    ranges_m: Any, cos_abs: Any, pairs: tuple[tuple[int, int], ...], cost: CostConfig, xp: Any = np
) -> tuple[Any, Any]:
    """``(R¹, R²)`` per node; NaN (a broken geometry, e.g. a NaN range) becomes +inf so it never enters an elite."""
    r1 = angle_cost(ranges_m, cos_abs, pairs, cost.k, xp, cost.angle_quality)
    r2 = distance_cost(ranges_m, cost, xp)
    inf = float("inf")
    return xp.nan_to_num(r1, nan=inf, posinf=inf), xp.nan_to_num(r2, nan=inf, posinf=inf)
