"""The Table 2 state as pure equations: pair geometry, the bins of every feature and the joint key.

Each function is written once and serves every caller: numpy arrays (the agents, ``training.reference``),
torch tensors (the torch training engine, ``xp=torch``) and scalars in compiled loops (the kernel engine
njit-compiles these very functions, as it does ``agents.models.kinematics.advance_pose``).  ``xp`` is the
array module (numpy by default); every operation is elementwise (sqrt, products, quotients, comparisons;
no transcendental function), so numpy and the compiled scalars are bit-identical.  Torch agrees but for
its CPU sqrt, which is not always correctly rounded: the last bit of ~1 % of the ranges (as its vectorised
cos/sin differ in the last bit).

Geometry of one slave and one pair of masters (i, j), with u, v the vectors from the slave to them:

* range r = sqrt(dx² + dy²), dx = x_master − x_slave;
* |cos θ| = |u·v| / max(|u||v|, floor): the angle θ the slave subtends, folded to min(θ, 180° − θ) (the
  floor keeps a master sitting on the slave finite: the angle is then 90°).

Features (the digits of the key):

* heading bin ⌊ψ·H/2π⌋ mod H of the unwrapped heading;
* range bin: the number of range edges ≤ r;
* angle bin: the number of |cos| thresholds ≥ |cos θ| (the folded angle is at least edge e exactly when
  |cos θ| ≤ cos e);
* phase ⌊k·time_bins/N⌋ (``agents.planning.policy.phase``), when time bins are used.

The joint key is an int64 made of the digits, whatever the number of joint states:

* the digits are cut into consecutive groups whose mixed-radix numbers stay below 2^63 (``word_groups``):
  the state's **words**, exact integers in int64 (every product and partial sum too, in any order);
* a state space of fewer than 2^63 joint states is one word, and the key *is* that word: the mixed-radix
  number Σ_f digit_f · weight_f (``StateSpec.weights``), decodable and collision-free;
* a larger one (e.g. 4 masters and 24 slaves, ~10^120 joint states) has several words, and its key is a
  63-bit hash of them (``hashed_key``: the splitmix64 finaliser chained over the words).  Two distinct
  states may then share a key, so whoever stores a hashed key stores the state's words beside it and
  compares them: a look-up whose words differ is a miss, an insertion whose words differ is a collision
  (reported, never merged).  Nothing is ever allocated per joint state.

A digit below 0 (the heading bin of a NaN heading) gives ``NO_KEY``, a key no table holds.  The hash is
written with int64 operations only (two's-complement products, logical shifts as masked arithmetic
ones), so numpy arrays, torch tensors and compiled scalars give the same bits.

This module imports numpy only (no torch, no numba).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

DISTANCE_FLOOR_M = 1e-9  # guards the angle of a master sitting on a slave (the angle is then 90°)

WORD_LIMIT = 2**63  # every word (a group's mixed-radix number) is below this: exact in int64
PAD_KEY = 2**63 - 1  # pads sorted key arrays: above every key (exact keys < 2^63 − 1, hashed ones too)
NO_KEY = -1  # the key of a state with a digit below 0 (a NaN heading): never stored, never found
_MIX_1 = 0xBF58476D1CE4E5B9 - 2**64  # splitmix64's multipliers and seed, as signed int64
_MIX_2 = 0x94D049BB133111EB - 2**64
_HASH_SEED = 0x9E3779B97F4A7C15 - 2**64


def range_m(dx_m: Any, dy_m: Any, xp: Any = np) -> Any:
    """Master–slave range sqrt(dx² + dy²), metres, from the offsets master − slave."""
    return xp.sqrt(dx_m * dx_m + dy_m * dy_m)


def subtended_cos_abs(
    dx_i_m: Any, dy_i_m: Any, dx_j_m: Any, dy_j_m: Any, range_i_m: Any, range_j_m: Any,
    floor_m: Any = DISTANCE_FLOOR_M, xp: Any = np,
) -> Any:  # fmt: skip
    """|cos θ| = |u·v| / max(|u||v|, floor) of the angle θ a slave subtends between masters i and j.

    Args:
        dx_i_m, dy_i_m, dx_j_m, dy_j_m: Offsets master − slave of the two masters, metres.
        range_i_m, range_j_m: Their ranges (``range_m``), metres.
        floor_m: The norm floor, a scalar of the array module (a 0-d tensor for torch), m².
        xp: The array module.
    """
    return xp.abs(dx_i_m * dx_j_m + dy_i_m * dy_j_m) / xp.maximum(range_i_m * range_j_m, floor_m)


def heading_bin(heading_rad: Any, bins: Any, xp: Any = np) -> Any:
    """⌊ψ·H/2π⌋ mod H of any unwrapped heading, as an exact integer in float64: q − H·⌊q/H⌋, q = ⌊ψ·H/2π⌋.

    Exact for |q| < 2^40 (headings below ~10^11 turns).  ``bins`` is H (an int or a float).  Written with
    floors rather than a remainder, which compiles to a library call in the kernel's inner loop.
    """
    turns = xp.floor(heading_rad * (bins / (2.0 * math.pi)))
    return turns - bins * xp.floor(turns / bins)


def range_bin(range_m: Any, edges_m: Any) -> Any:
    """Range bin: the number of ``edges_m`` (ascending) ≤ ``range_m``; an integer (array) of its shape.

    A NaN range is in bin 0.  ``edges_m`` is a tuple or a 1-d numpy array.
    """
    if len(edges_m) == 0:
        return 0 * (range_m < -math.inf)  # zeros of the argument's shape and kind (a scalar in compiled code)
    count = 1 * (range_m >= edges_m[0])
    for e in range(1, len(edges_m)):
        count = count + (range_m >= edges_m[e])
    return count


def angle_bin(cos_abs: Any, cos_thresholds: Any) -> Any:
    """Angle bin of a folded angle: the number of ``cos_thresholds`` (cos of the edges) ≥ ``cos_abs``."""
    if len(cos_thresholds) == 0:
        return 0 * (cos_abs < -math.inf)
    count = 1 * (cos_abs <= cos_thresholds[0])
    for e in range(1, len(cos_thresholds)):
        count = count + (cos_abs <= cos_thresholds[e])
    return count


def mixed_radix_key(digits: Any, weights: Any) -> Any:
    """The mixed-radix number Σ_f digits[..., f] · weights[f] of digits (..., F) (exact below 2^63).

    The joint key of a one-word state space, and each word of a larger one (``word_groups``).
    """
    key = digits[..., 0] * weights[0]
    for f in range(1, weights.shape[0]):
        key = key + digits[..., f] * weights[f]
    return key


def word_groups(radices: tuple[int, ...]) -> tuple[tuple[int, int], ...]:
    """The digits [lo, hi) of every word: consecutive, each group's product of radices below 2^63.

    One group holds every digit when the joint state count is below 2^63.  Raises ``ValueError`` for a
    radix that alone reaches 2^63.
    """
    groups, lo, place = [], 0, 1
    for f, radix in enumerate(radices):
        if radix >= WORD_LIMIT:
            raise ValueError(f"a feature of {radix} values does not fit a 64-bit word")
        if place * radix >= WORD_LIMIT:
            groups.append((lo, f))
            lo, place = f, 1
        place *= radix
    groups.append((lo, len(radices)))
    return tuple(groups)


def word_weights(radices: tuple[int, ...], groups: tuple[tuple[int, int], ...]) -> tuple[int, ...]:
    """Place value of every digit within its word (the first digit of a word varies fastest)."""
    out = []
    for lo, hi in groups:
        place = 1
        for f in range(lo, hi):
            out.append(place)
            place *= radices[f]
    return tuple(out)


def shift_right(value: Any, bits: int) -> Any:
    """Logical right shift of int64 values by 0 < ``bits`` < 64 (an arithmetic shift, masked)."""
    return (value >> bits) & ((1 << (64 - bits)) - 1)


def mix64(value: Any) -> Any:
    """splitmix64's finaliser on int64 values (two's-complement products): a bijection of 64-bit words."""
    value = (value ^ shift_right(value, 30)) * _MIX_1
    value = (value ^ shift_right(value, 27)) * _MIX_2
    return value ^ shift_right(value, 31)


def hashed_key(words: Any) -> Any:
    """The 63-bit key [0, 2^63 − 1) of a multi-word state: mix64 chained over its words, halved.

    ``words`` is iterable over words: a list of int64 arrays or tensors (one per word, same shape), or a
    1-d int64 array of one state's words (compiled).  States that differ only in their last word never
    share a key (each link is a bijection); others do with probability ~2^-63 per pair.
    """
    h = _HASH_SEED
    for word in words:
        h = mix64(h ^ word)
    return shift_right(h, 1) % PAD_KEY


def pair_rows(values: Any, pairs: tuple[tuple[int, int], ...]) -> tuple[Any, Any]:
    """The rows (..., P, S) of the first and of the second master of every pair of ``values`` (..., M, S).

    Views for a single pair (the paper's two masters), gathers otherwise; numpy arrays or torch tensors.
    """
    if len(pairs) == 1:
        i, j = pairs[0]
        return values[..., i : i + 1, :], values[..., j : j + 1, :]
    return values[..., [a for a, _ in pairs], :], values[..., [b for _, b in pairs], :]


def pair_geometry(
    master_x_m: Any, master_y_m: Any, slave_x_m: Any, slave_y_m: Any, pairs: tuple[tuple[int, int], ...],
    floor_m: Any = DISTANCE_FLOOR_M, xp: Any = np,
) -> tuple[Any, Any]:  # fmt: skip
    """Ranges (..., M, S) and |cos| (..., P, S) of masters (..., M) and slaves (S,) or (..., S).

    ``floor_m`` as in ``subtended_cos_abs`` (a 0-d float64 tensor for torch).
    """
    dx = master_x_m[..., :, None] - slave_x_m[..., None, :]
    dy = master_y_m[..., :, None] - slave_y_m[..., None, :]
    ranges = range_m(dx, dy, xp)
    if not pairs:
        return ranges, ranges[..., :0, :]
    (dxi, dxj), (dyi, dyj), (ri, rj) = pair_rows(dx, pairs), pair_rows(dy, pairs), pair_rows(ranges, pairs)
    return ranges, subtended_cos_abs(dxi, dyi, dxj, dyj, ri, rj, floor_m, xp)
