"""The CPU training engine as compiled loops (numba); first of all the rollout of a tabular policy.

On the CPU an eager torch rollout pays a few microseconds of dispatch for each of the ~40 tensor operations
of a step, whatever the batch; at paper scale (L = 300) that overhead is most of a CE iteration.  Here each
trajectory is one thread-parallel iteration that computes, per node and in scalars:

* the geometry and the state key with the functions of ``agents.planning.state`` themselves, compiled
  (ranges sqrt(dx² + dy²), |cos| of every master pair, the bins, the int64 words — mixed-radix sums of
  exact integers, summed in float64 below 2^53 states, where that is exact and faster — and the key: the
  word itself, or the words' 63-bit hash for a state space of 2^63 states or more);
* the row of the key among the run's visited states (``training.table.VisitedIndex.lookup``, row 0 when
  absent, or when a hashed key's stored words are another state's), from an open-addressing hash table
  built from the index before each rollout (one probe or two, where a binary search over 10⁴–10⁵ sorted
  keys misses the cache at every level);
* the action: the inverse-CDF sample of ``training.policy.sample_from_cdf`` (the number of CDF entries
  ≤ u), or the greedy action of the row;
* the move, with ``agents.models.kinematics.advance_pose`` itself, compiled.

Every operation is the IEEE operation its reference performs (no fast-math, no contraction into FMA), and
cos/sin are the C library's, as in numpy: the trajectories are bit-identical to the numpy agent cores'
(``tests/test_training_kernel.py``).  Torch's vectorised cos/sin differ from the C library's in the last
bit for about 0.2 % of arguments, so a CPU rollout here and a torch one (``--device cuda``) agree to the
ulp, not bit for bit; each is deterministic for a seed.

The arrays are numpy views of the trainer's torch tensors (no copies).  The loops run on
``torch.get_num_threads()`` threads of numba's OpenMP layer (``workqueue`` where numba lacks OpenMP: a
parallel launch then costs ~100 µs instead of ~2 µs; the training chooses it, ``configure_threading``);
every trajectory and every run is computed by one thread alone, so the results do not depend on the thread
count (tested).  The compiled code is cached on disk beside this module (``__pycache__``, or numba's cache
directory where that cannot be written): only the first process after installing compiles (its cost:
``training.warmup``, which splits it over two processes); every later one loads the cache.  The small scalar helpers are inlined into the loops (``inline="always"``); the larger
ones (``_penalty``, ``_node_cost``, ``_slant``, the information update) are called: inlining them in numba's
IR made the rollout's compile 55 s instead of 41 s on a quiet machine, for no measurable speed.

Also here:

* the costs of eqs. (16)–(18) per node (``_node_cost``), computed while rolling out or afterwards
  (``node_costs``), the arithmetic of ``training.cost`` (e^x is the C library's);
* the counting update of eq. (25) (``new_keys``, ``merge_keys``, ``counting_update``), the same insertion
  (with the same collision check of hashed keys) and arithmetic as ``training.ce.CountingUpdate`` and
  ``training.table.VisitedIndex.insert``;
* the windowed elite of each node (``window_elite``), the stable order of ``torch.sort(stable=True)``;
* with ``cost.kind = "information"``, R¹ is the slaves' predicted position variance, carried per slave along
  the rollout by ``training.kernel_information.information_update``.
"""

from __future__ import annotations

import inspect
import math
import os
import types
from collections.abc import Callable
from typing import Any, NamedTuple, cast

import numba
import numpy as np

from agents.models.kinematics import advance_pose
from agents.planning import state
from training.kernel_information import information_start, information_update

#: numba's threading layers in the order the training prefers them (``configure_threading``).
THREADING_LAYER_PRIORITY = ("omp", "workqueue", "tbb")


def configure_threading() -> None:
    """Prefer OpenMP for the kernels' parallel loops (a launch costs ~2 µs there, ~100 µs with workqueue).

    Called by the training entry point (``training.session.Session``) before the first kernel runs, not at
    import: importing this module changes no numba setting.  A ``NUMBA_THREADING_LAYER`` set by the user
    wins, and so does a layer numba already started (it is chosen once per process, at the first launch).
    """
    if "NUMBA_THREADING_LAYER" not in os.environ:
        setattr(numba.config, "THREADING_LAYER_PRIORITY", list(THREADING_LAYER_PRIORITY))  # noqa: B010
        setattr(numba.config, "THREADING_LAYER", "default")  # noqa: B010


_advance = numba.njit(cache=True)(advance_pose)
# the state's equations, compiled from agents.planning.state itself (scalars here)
_range = numba.njit(cache=True, inline="always", error_model="numpy")(state.range_m)
_cos_abs = numba.njit(cache=True, inline="always", error_model="numpy")(state.subtended_cos_abs)
_heading_bin = numba.njit(cache=True, inline="always", error_model="numpy")(state.heading_bin)
_range_bin = numba.njit(cache=True, inline="always", error_model="numpy")(state.range_bin)
_angle_bin = numba.njit(cache=True, inline="always", error_model="numpy")(state.angle_bin)
_key = numba.njit(cache=True, inline="always", error_model="numpy")(state.mixed_radix_key)


def _compiled_with(function: Callable[..., Any], **callees: Any) -> Any:
    """``function`` compiled from its own code, the functions it calls bound to their compiled versions."""
    scope = dict(function.__globals__) | callees
    clone = types.FunctionType(function.__code__, scope, function.__name__, function.__defaults__)
    return numba.njit(cache=True, inline="always", error_model="numpy")(clone)


_shift = numba.njit(cache=True, inline="always", error_model="numpy")(state.shift_right)
_mix = _compiled_with(state.mix64, shift_right=_shift)
_hashed = _compiled_with(state.hashed_key, mix64=_mix, shift_right=_shift)


DOUBLE_MAX = float(np.finfo(np.float64).max)
EMPTY = -1  # an empty slot of a hash table (state keys are ≥ 0)
NO_KEY = state.NO_KEY
GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # Fibonacci hashing: key · ⌊2^64/φ⌋, the high bits pick the slot


def hash_size(states: int) -> int:
    """Slots of a run's hash table for ``states`` visited states: a power of two ≥ 2·(states + 1)."""
    size = 1
    while size < 2 * (states + 1):
        size *= 2
    return size


@numba.njit(cache=True, inline="always", error_model="numpy")
def _slot(key: int, mask: int) -> int:
    return int(np.int64((np.uint64(key) * GOLDEN) >> np.uint64(32)) & mask)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def build_hash(sorted_keys: Any, sorted_rows: Any, counts: Any, hash_keys: Any, hash_rows: Any) -> None:
    """Fill every run's open-addressing table (B, H) with its visited keys and rows (``VisitedIndex``)."""
    mask = hash_keys.shape[1] - 1
    for run in numba.prange(sorted_keys.shape[0]):
        hash_keys[run, :] = EMPTY
        for idx in range(counts[run]):
            key = sorted_keys[run, idx]
            slot = _slot(key, mask)
            while hash_keys[run, slot] != EMPTY:  # linear probing; the load is at most 1/2
                slot = (slot + 1) & mask
            hash_keys[run, slot] = key
            hash_rows[run, slot] = sorted_rows[run, idx]


@numba.njit(cache=True, inline="always", error_model="numpy")
def _same_words(a: Any, b: Any, count: int) -> bool:
    """Whether the first ``count`` words of ``a`` and ``b`` are equal."""
    for w in range(count):  # noqa: SIM110 - compiled (a loop, not all() over a generator)
        if a[w] != b[w]:
            return False
    return True


@numba.njit(cache=True, inline="always", error_model="numpy")
def _row_of(hash_keys: Any, hash_rows: Any, row_words: Any, run: int, key: int, words: Any) -> int:
    """``VisitedIndex.lookup`` of one key: its row, 0 when absent (or ``NO_KEY``).

    ``row_words`` (B, C+1, W) and the state's ``words`` (≥ W): a hashed key found with other words is
    another state (0); W = 0 for exact keys.
    """
    if key < 0:
        return 0
    mask = hash_keys.shape[1] - 1
    slot = _slot(key, mask)
    while True:
        found = hash_keys[run, slot]
        if found == key:
            row = hash_rows[run, slot]
            for w in range(row_words.shape[2]):  # hashed keys: the state's words (none for exact keys)
                if row_words[run, row, w] != words[w]:
                    return 0
            return row
        if found == EMPTY:
            return 0
        slot = (slot + 1) & mask


@numba.njit(cache=True, inline="always", error_model="numpy")
def _clamp(v: float, lo: float, hi: float) -> float:
    """``clip`` of one value, NaN passing through as in numpy and torch."""
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@numba.njit(cache=True, error_model="numpy")
def _penalty(
    r: float, r_min: float, r_fit: float, r_max: float, c1: float, c2: float, clip: float, beyond: float, linear: float
) -> float:
    """``training.cost.distance_penalty`` of one range (eq. 17, or C · excess when ``linear``); 0 inside the band."""
    if r != r:
        return r  # NaN stays NaN (the node then costs +inf)
    excess = max(r_min - r, 0.0) + max(r - r_fit, 0.0)
    out = 0.0
    if excess > 0.0:
        coef = c1 if r < r_min else c2
        out = coef * excess if linear != 0.0 else coef * (math.exp(min(excess, clip)) - 1.0)
    if r > r_max:
        out = beyond
    return out


@numba.njit(cache=True, error_model="numpy")
def _node_cost(rr: Any, cc: Any, pair_i: Any, pair_j: Any, params: Any, sine: bool) -> tuple[float, float]:
    """``training.cost.node_costs`` of one node: ranges ``rr`` (M, S), |cos| ``cc`` (P, S) → (R¹, R²).

    ``params``: K, r_min, r_fit, r_max, C¹, C², the exponent clip, the cost beyond r_max and 1 for the
    linear penalty (``cost_params``).  Sums run in
    ``training.cost.ordered_sum``'s order (slaves, then pairs or masters); NaN and +inf become +inf.
    """
    k_w, inf = params[0], math.inf
    m, s, p = rr.shape[0], rr.shape[1], pair_i.shape[0]
    r1 = 0.0
    for q in range(p):
        inner = 0.0
        for j in range(s):
            c = cc[q, j]
            cos2 = c * c
            sin_abs = math.sqrt(_clamp(1.0 - cos2, 0.0, 1.0))
            if sine:
                d = sin_abs
            else:
                ratio = rr[pair_i[q], j] / rr[pair_j[q], j]
                z2 = ratio * ratio
                root = math.sqrt(_clamp(z2 * z2 + 2.0 * z2 * (2.0 * cos2 - 1.0) + 1.0, 0.0, inf))
                d = 2.0 * ratio * sin_abs / (z2 + 1.0 + root)
            term = k_w * (1.0 - d)
            inner = term if j == 0 else inner + term
        r1 = inner if q == 0 else r1 + inner
    if p == 0:  # no pair: training.cost.angle_cost's Σ ranges · 0 (NaN, i.e. +inf, for a broken geometry)
        for i in range(m):
            for j in range(s):
                r1 += rr[i, j]
        r1 *= 0.0
    r2 = 0.0
    for i in range(m):
        inner = 0.0
        for j in range(s):
            term = _penalty(
                rr[i, j], params[1], params[2], params[3], params[4], params[5], params[6], params[7], params[8]
            )
            inner = term if j == 0 else inner + term
        r2 = inner if i == 0 else r2 + inner
    return (inf if (r1 != r1 or r1 == inf) else r1), (inf if (r2 != r2 or r2 == inf) else r2)


class KernelProblem(NamedTuple):
    """The rollout's read-only problem and state encoding (numpy views, built once per rollout buffers).

    Attributes:
        start: Master start poses (3, M): x, y, heading.
        speed: Master speeds (M,), m/s.
        rates: Turn rates of the actions (A,), rad/s.
        dt: Cycle length, s.
        slave_x, slave_y: Planned slave positions at nodes 0..N, (N+1, S).
        pair_i, pair_j: The master pairs (P,).
        range_edges, cos_thresholds: Range edges (Er,); |cos| thresholds (Ea,) of the angle bins.
        heading_bins: H (a float).
        weights: The place value of every feature within its word (F,) (``StateSpec.word_weights``, int64).
        float_weights: ``weights`` in float64, for a state space below 2^53 states (its key, a sum of exact
            integers below 2^53, is then computed in float64 and converted: int64 products vectorise into
            emulated 64-bit multiplies, ~7 % of a paper rollout); shape (0,) otherwise.
        word_bounds: The first digit of every word, then F (W+1,) int64 (``StateSpec.word_groups``); one
            word: the key is that word, else its hash.
        phases: The phase digit of nodes 0..N-1 (N,) int64, or shape (0,) without time bins.
        floor_m: The norm floor of the |cos| (``agents.planning.state.DISTANCE_FLOOR_M``).
    """

    start: Any
    speed: Any
    rates: Any
    dt: float
    slave_x: Any
    slave_y: Any
    pair_i: Any
    pair_j: Any
    range_edges: Any
    cos_thresholds: Any
    heading_bins: float
    weights: Any
    float_weights: Any
    word_bounds: Any
    phases: Any
    floor_m: float


class KernelPolicy(NamedTuple):
    """The policy the rollout samples from, and how.

    Attributes:
        hash_keys, hash_rows: The visited index as hash tables (B, H) (``build_hash``).
        row_words: The stored words of every row (B, C+1, W) (``VisitedIndex.words``; W = 0 for exact keys).
        rows_per_run: C+1, the rows of a run in ``cdf`` and ``greedy``.
        cdf: Sampling CDF per flattened row (B·(C+1), M, A).
        greedy: Greedy action per flattened row (B·(C+1), M), used when ``uniforms`` is empty.
        uniforms: (N, T, M) in [0, 1), or shape (0, T, M) for greedy.
        samples: L (trajectory t belongs to run t // L).
    """

    hash_keys: Any
    hash_rows: Any
    row_words: Any
    rows_per_run: int
    cdf: Any
    greedy: Any
    uniforms: Any
    samples: int


class KernelCost(NamedTuple):
    """The cost computed on the fly (read only when ``KernelOutputs.r1`` has nodes).

    Attributes:
        params: ``cost_params`` (K, r_min, r_fit, r_max, C¹, C², the clip, the cost beyond r_max, linear).
        sine: D = |sin Δθ| instead of eq. (16)'s D.
        info_initial, info_process, info_weights: With ``cost.kind = "information"``: J_0 (S, 3), Q (N, S, 3)
            and p_i / σ_r² (M,) (``training.cost_information.InformationModel``), and R¹ is
            Σ_slaves trace(J⁻¹); ``info_initial`` of shape (0, 3) for the angle cost.
        info_delivery: The delivery probability table of the information cost (G,), empty: every ping.
        depth: Slave − master depth of every pair at nodes 0..N (N+1, M, S), metres: the costs see slant
            ranges √(r² + dz²) (``training.cost.slant_ranges_m``); shape (0, 1, 1): the flat world.
    """

    params: Any
    sine: bool
    info_initial: Any
    info_process: Any
    info_weights: Any
    info_delivery: Any
    depth: Any


class KernelOutputs(NamedTuple):
    """Where the rollout writes (a first dimension 0 keeps nothing of that output).

    Attributes:
        ranges, cosines: Geometry at nodes 0..N, (N+1, T, M, S) and (N+1, T, P, S).
        states: Keys (N, T), int64.
        words: The stored words of every state (N, T, W) (W = 0 for exact keys).
        actions: Actions (N, T, M).
        track: Master poses at nodes 0..N (N+1, T, 3, M).
        r1, r2: Angle and distance cost at nodes 1..N (N, T) each.
    """

    ranges: Any
    cosines: Any
    states: Any
    words: Any
    actions: Any
    track: Any
    r1: Any
    r2: Any


def rollout_tabular(problem: KernelProblem, policy: KernelPolicy, cost: KernelCost, out: KernelOutputs) -> None:
    """Roll out T = B·L trajectories of N nodes (see the module docstring), from four named tuples.

    The compiled loop receives their fields in field order (``_rollout_tabular``; its parameter names are
    checked against the fields at import), so no array can be swapped by position; numba types a named
    tuple of 17 fields in ~90 µs per call, plain arguments in ~1 µs each, hence the splat here.
    """
    _rollout_tabular(*problem, *policy, *cost, *out)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _rollout_tabular(
    start: Any, speed: Any, rates: Any, dt: float, slave_x: Any, slave_y: Any, pair_i: Any, pair_j: Any,
    range_edges: Any, cos_thresholds: Any, heading_bins: float, weights: Any, float_weights: Any, word_bounds: Any, phases: Any,
    floor_m: float, hash_keys: Any, hash_rows: Any, row_words: Any, rows_per_run: int, cdf: Any, greedy: Any,
    uniforms: Any, samples: int, params: Any, sine: bool, info_initial: Any, info_process: Any, info_weights: Any,
    info_delivery: Any, depth: Any, ranges: Any, cosines: Any, states: Any, words: Any, actions: Any, track: Any, r1: Any, r2: Any,
) -> None:  # fmt: skip
    """``rollout_tabular``'s loop; the parameters are the fields of its named tuples, in order."""
    cost_params = params
    ranges_out, cos_out, states_out, actions_out, track_out, r1_out, r2_out = ranges, cosines, states, actions, track, r1, r2
    n, t_all, m = actions_out.shape
    s, p, a_n = slave_x.shape[1], pair_i.shape[0], rates.shape[0]
    n_words, n_stored, float_key = word_bounds.shape[0] - 1, words.shape[2], float_weights.shape[0] > 0
    sampled = uniforms.shape[0] > 0
    keep, keep_geometry, costed = track_out.shape[0] > 0, ranges_out.shape[0] > 0, r1_out.shape[0] > 0
    informed = costed and info_initial.shape[0] > 0
    timed = phases.shape[0] > 0
    deep = depth.shape[0] > 0
    for t in numba.prange(t_all):
        run = t // samples
        x, y, h = start[0].copy(), start[1].copy(), start[2].copy()
        dx, dy, rr, cc = np.empty((m, s)), np.empty((m, s)), np.empty((m, s)), np.empty((p, s))
        slant = np.empty((m, s)) if deep else rr  # the costs' ranges: slant between depths
        digits = np.empty(weights.shape[0])  # the state's features, in key order (agents.planning.state): small integers
        int_digits = np.empty(0 if float_key else weights.shape[0], dtype=np.int64)
        state_words = np.empty(n_words, dtype=np.int64)
        ja, jb, jc = np.empty(s), np.empty(s), np.empty(s)  # the slaves' information (cost.kind = "information")
        if informed:
            information_start(info_initial, ja, jb, jc)
        for k in range(n + 1):
            for i in range(m):  # geometry of node k
                for j in range(s):
                    ddx, ddy = x[i] - slave_x[k, j], y[i] - slave_y[k, j]
                    dx[i, j], dy[i, j] = ddx, ddy
                    rr[i, j] = _range(ddx, ddy)
            for q in range(p):
                i1, i2 = pair_i[q], pair_j[q]
                for j in range(s):
                    cc[q, j] = _cos_abs(dx[i1, j], dy[i1, j], dx[i2, j], dy[i2, j], rr[i1, j], rr[i2, j], floor_m)
            if keep_geometry:
                ranges_out[k, t] = rr
                cos_out[k, t] = cc
            if costed and k > 0:
                if deep:
                    _slant(rr, depth[k], slant)
                r1_out[k - 1, t], r2_out[k - 1, t] = _node_cost(slant, cc, pair_i, pair_j, cost_params, sine)
                if informed:
                    r1_out[k - 1, t] = information_update(
                        ja, jb, jc, info_process[k - 1], x, y, slave_x[k], slave_y[k], info_weights, info_delivery,
                        depth[k] if deep else depth[:0, 0],
                    )
            if keep:
                for i in range(m):
                    track_out[k, t, 0, i], track_out[k, t, 1, i], track_out[k, t, 2, i] = x[i], y[i], h[i]
            if k == n:
                break
            valid = True
            for i in range(m):  # the digits: headings, ranges, angles, phase (StateSpec.radices' order)
                hb = _heading_bin(h[i], heading_bins)
                valid = valid and hb == hb  # a NaN heading: NO_KEY
                digits[i] = hb if hb == hb else -1.0
                for j in range(s):
                    digits[m + i * s + j] = _range_bin(rr[i, j], range_edges)
            for q in range(p):
                for j in range(s):
                    digits[m + m * s + q * s + j] = _angle_bin(cc[q, j], cos_thresholds)
            if timed:
                digits[m + m * s + p * s] = phases[k]
            if float_key:  # below 2^53 states: the one word, exact in float64
                key = int(_key(digits, float_weights))
            else:  # int64 words, the key the one word or their hash
                for f in range(int_digits.shape[0]):
                    int_digits[f] = np.int64(digits[f])
                for g in range(n_words):
                    lo, hi = word_bounds[g], word_bounds[g + 1]
                    state_words[g] = _key(int_digits[lo:hi], weights[lo:hi])
                key = state_words[0] if n_words == 1 else _hashed(state_words)
            if not valid:
                key = NO_KEY
            states_out[k, t] = key
            for w in range(n_stored):
                words[k, t, w] = state_words[w]
            row = run * rows_per_run + _row_of(hash_keys, hash_rows, row_words, run, key, state_words)
            for i in range(m):
                if sampled:
                    u, act = uniforms[k, t, i], 0
                    while act < a_n - 1 and cdf[row, i, act] <= u:
                        act += 1
                else:
                    act = greedy[row, i]
                actions_out[k, t, i] = act
                x[i], y[i], h[i] = _advance(x[i], y[i], h[i], speed[i], rates[act], dt)


@numba.njit(cache=True, error_model="numpy")
def _slant(rr: Any, dz: Any, out: Any) -> None:
    """``training.cost.slant_ranges_m`` of one node: √(r² + dz²) of ranges ``rr`` (M, S) into ``out``."""
    for i in range(rr.shape[0]):
        for j in range(rr.shape[1]):
            out[i, j] = math.sqrt(rr[i, j] * rr[i, j] + dz[i, j] * dz[i, j])


@numba.njit(cache=True, parallel=True, error_model="numpy")
def node_costs(
    ranges: Any, cos_abs: Any, pair_i: Any, pair_j: Any, params: Any, sine: bool, r1_out: Any, r2_out: Any,
    depth: Any,
) -> None:  # fmt: skip
    """``training.cost.node_costs`` at nodes 1..N of T trajectories: R¹ and R² into (N, T) each.

    Args:
        ranges, cos_abs: A rollout's geometry (N+1, T, M, S) and (N+1, T, P, S).
        pair_i, pair_j: The master pairs (P,).
        params: K, r_min, r_fit, r_max, C¹, C², the exponent clip, the cost beyond r_max and the linear
            flag (9,) (``cost_params``).
        sine: D = |sin Δθ| instead of eq. (16)'s D.
        r1_out, r2_out: Angle and distance cost (N, T).
        depth: Slave − master depth (N+1, M, S) (slant ranges), or shape (0, 1, 1) in the flat world.

    The one difference from the torch/numpy functions: e^x is the C library's, which can differ from
    theirs in the last bit.
    """
    n, t_all = r1_out.shape
    for t in numba.prange(t_all):
        rr, cc = np.empty(ranges.shape[2:]), np.empty(cos_abs.shape[2:])
        for node in range(1, n + 1):
            rr[:, :], cc[:, :] = ranges[node, t], cos_abs[node, t]
            if depth.shape[0] > 0:
                _slant(ranges[node, t], depth[node], rr)
            r1_out[node - 1, t], r2_out[node - 1, t] = _node_cost(rr, cc, pair_i, pair_j, params, sine)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _find(sorted_keys: Any, run: int, count: int, key: int) -> int:
    """Index of ``key`` among the run's first ``count`` sorted keys, −1 when absent."""
    lo, hi = 0, count
    while lo < hi:
        mid = (lo + hi) >> 1
        if sorted_keys[run, mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo if lo < count and sorted_keys[run, lo] == key else -1


@numba.njit(cache=True, parallel=True, error_model="numpy")
def new_keys(
    sorted_keys: Any, sorted_rows: Any, row_words: Any, counts: Any, keys: Any, words: Any, active: Any,
    out: Any, out_words: Any, n_new: Any, clash: Any,
) -> None:  # fmt: skip
    """The distinct valid keys of (B, K) ``keys`` not in the index, ascending, into ``out`` (B, K); how many.

    ``training.table.VisitedIndex.insert``'s candidates (nothing for an inactive run), with their words
    (B, K, W) into ``out_words`` (W = 0 for exact keys).  ``clash`` (B,): a hashed key that two distinct
    states share (among the candidates, or with a visited state), −1 where none does.
    """
    n_stored = row_words.shape[2]
    for run in numba.prange(keys.shape[0]):
        n_new[run], clash[run] = 0, -1
        if not active[run]:
            continue
        order = np.argsort(keys[run]) if n_stored else np.empty(0, dtype=np.int64)  # exact keys: no words to carry
        cand = keys[run][order] if n_stored else np.sort(keys[run])
        last, last_at = NO_KEY, 0
        for c in range(cand.shape[0]):
            key, at = cand[c], (order[c] if n_stored else 0)
            if key < 0:  # as torch: NO_KEY never enters the index
                continue
            if key == last:
                if n_stored and not _same_words(words[run, at], words[run, last_at], n_stored):
                    clash[run] = key
                continue
            last, last_at = key, at
            found = _find(sorted_keys, run, counts[run], key)
            if found >= 0:
                if n_stored and not _same_words(row_words[run, sorted_rows[run, found]], words[run, at], n_stored):
                    clash[run] = key
                continue
            out[run, n_new[run]] = key
            for w in range(n_stored):
                out_words[run, n_new[run], w] = words[run, at, w]
            n_new[run] += 1


@numba.njit(cache=True, parallel=True, error_model="numpy")
def merge_keys(
    sorted_keys: Any, sorted_rows: Any, row_words: Any, counts: Any, fresh: Any, fresh_words: Any, n_new: Any
) -> None:
    """Merge the ``n_new`` ascending ``fresh`` keys of every run into its sorted keys, in place.

    The new keys take rows counts+1, counts+2, … in ascending key order, as in ``VisitedIndex.insert``,
    and those rows their ``fresh_words`` (B, K, W).
    """
    for run in numba.prange(sorted_keys.shape[0]):
        old, add = counts[run], n_new[run]
        i, j, w = old - 1, add - 1, old + add - 1
        while j >= 0:
            if i >= 0 and sorted_keys[run, i] > fresh[run, j]:
                sorted_keys[run, w], sorted_rows[run, w] = sorted_keys[run, i], sorted_rows[run, i]
                i -= 1
            else:
                sorted_keys[run, w], sorted_rows[run, w] = fresh[run, j], old + j + 1
                row_words[run, old + j + 1, :] = fresh_words[run, j, :]
                j -= 1
            w -= 1
        counts[run] = old + add


@numba.njit(cache=True, parallel=True, error_model="numpy")
def counting_update(
    sorted_keys: Any, sorted_rows: Any, counts: Any, rows_per_run: int, keys: Any, actions: Any, active: Any,
    table: Any, cdf: Any, mu1: float,
) -> None:
    """Eq. (25) on every active run's elite samples, in place: p ← μ₁·p + (1 − μ₁)·N_sa/N_s, and its CDF rows.

    Args:
        sorted_keys, sorted_rows, counts: The visited index, every key already inserted.
        rows_per_run: C+1.
        keys, actions: Elite samples (B, K) and their actions (B, K, M).
        active: Which runs update (B,).
        table: Probabilities per flattened row (B·(C+1), M, A); ``cdf`` (B·(C+1), M, A) their sampling CDF
            (``training.policy._cdf``: the running sum, the last entry 2).
        mu1: μ₁.

    The arithmetic is ``training.ce.CountingUpdate``'s, operation for operation.
    """
    k_n, m, a_n = keys.shape[1], table.shape[1], table.shape[2]
    mu2 = 1.0 - mu1
    for run in numba.prange(keys.shape[0]):
        if not active[run]:
            continue
        rows = np.empty(k_n, dtype=np.int64)
        for k in range(k_n):
            at = _find(sorted_keys, run, counts[run], keys[run, k])
            rows[k] = sorted_rows[run, at] if at >= 0 else 0
        order = np.argsort(rows)
        n_sa = np.zeros((m, a_n))
        lo = 0
        while lo < k_n:
            row = rows[order[lo]]
            hi = lo
            n_sa[:, :] = 0.0
            while hi < k_n and rows[order[hi]] == row:
                for i in range(m):
                    n_sa[i, actions[run, order[hi], i]] += 1.0
                hi += 1
            if row > 0:
                flat, n_s = run * rows_per_run + row, float(hi - lo)
                for i in range(m):
                    total = 0.0
                    for a in range(a_n):
                        p = table[flat, i, a] * mu1 + (n_sa[i, a] / n_s) * mu2
                        table[flat, i, a] = p
                        total = p if a == 0 else total + p
                        cdf[flat, i, a] = total
                    cdf[flat, i, a_n - 1] = 2.0
            lo = hi


@numba.njit(cache=True, parallel=True, error_model="numpy")
def window_elite(node_cost: Any, window: int, out: Any) -> None:
    """Per node and run, the E samples whose next ``window`` node costs are cheapest: ``out`` (N, B, E).

    ``training.rollout.window_costs`` (the sum Σ_{i=k}^{k+W-1} in that order), NaN as +inf, then a stable
    sort (ties keep sample order), as ``training.ce.CETrainer.elite_samples`` does in torch.
    """
    n, b_n, l_n = node_cost.shape
    for job in numba.prange(n * b_n):
        k, b = job // b_n, job % b_n
        values = np.empty(l_n)
        for sample in range(l_n):
            acc = node_cost[k, b, sample]
            for w in range(1, window):
                if k + w < n:
                    acc += node_cost[k + w, b, sample]
            # torch.nan_to_num(nan=inf): NaN → +inf, and +inf → the largest double (NaN sorts after +inf)
            values[sample] = math.inf if acc != acc else (DOUBLE_MAX if acc == math.inf else acc)
        _stable_smallest(values, out[k, b])


@numba.njit(cache=True, parallel=True, error_model="numpy")
def window_elite_hard(first: Any, second: Any, window: int, out: Any) -> None:
    """``window_elite`` ranked lexicographically: the window's sum of ``first`` (R²), ties by ``second`` (R¹).

    Each window sum as in ``window_elite`` (NaN → +inf), then a stable sort by the second key and a stable
    sort of that order by the first (``training.ce.lexicographic_order``).
    """
    n, b_n, l_n = first.shape
    e_n = out.shape[2]
    for job in numba.prange(n * b_n):
        k, b = job // b_n, job % b_n
        v1, v2 = np.empty(l_n), np.empty(l_n)
        for sample in range(l_n):
            a1, a2 = first[k, b, sample], second[k, b, sample]
            for w in range(1, window):
                if k + w < n:
                    a1 += first[k + w, b, sample]
                    a2 += second[k + w, b, sample]
            # as torch.nan_to_num(nan=inf): NaN → +inf, +inf → the largest double
            v1[sample] = math.inf if a1 != a1 else (DOUBLE_MAX if a1 == math.inf else a1)
            v2[sample] = math.inf if a2 != a2 else (DOUBLE_MAX if a2 == math.inf else a2)
        by_second = np.argsort(v2, kind="mergesort")
        order = by_second[np.argsort(v1[by_second], kind="mergesort")]
        for e in range(e_n):
            out[k, b, e] = order[e]


@numba.njit(cache=True, error_model="numpy")
def _stable_smallest(values: Any, out: Any) -> None:
    """The indices of the E = len(out) smallest ``values`` (no NaN), in the order of a stable sort.

    A selection instead of a whole sort: the E-th smallest value, the indices below it and the first
    ones equal to it (in index order), then an insertion sort of those E by value (stable).
    """
    e_n = out.shape[0]
    if e_n == 0:
        return
    cut = np.partition(values, e_n - 1)[e_n - 1]
    n_out = 0
    for i in range(values.shape[0]):
        if values[i] < cut:
            out[n_out] = i
            n_out += 1
    for i in range(values.shape[0]):
        if n_out == e_n:
            break
        if values[i] == cut:
            out[n_out] = i
            n_out += 1
    for i in range(1, e_n):  # stable insertion sort by value (the indices are ascending within a value)
        item = out[i]
        j = i - 1
        while j >= 0 and values[out[j]] > values[item]:
            out[j + 1] = out[j]
            j -= 1
        out[j + 1] = item


def cost_params(cost: Any) -> np.ndarray:
    """The ``params`` of ``node_costs`` from a ``training.config.CostConfig``."""
    beyond = cost.c2 * (math.exp(cost.exponent_clip) - 1.0)  # eq. (17) at the clip (training.cost)
    return np.array(
        [
            cost.k, cost.r_min_m, cost.r_fit_m, cost.r_max_m, cost.c1, cost.c2, cost.exponent_clip, beyond,
            1.0 if cost.linear_penalty else 0.0,
        ],
        dtype=float,
    )  # fmt: skip


def empty_merge() -> tuple[np.ndarray, ...]:
    """Arguments of a ``merge_keys`` that changes nothing (to start the thread pool, e.g. in a benchmark)."""
    keys, words = np.zeros((1, 1), dtype=np.int64), np.zeros((1, 1, 0), dtype=np.int64)
    return keys, keys.copy(), words, np.zeros(1, dtype=np.int64), keys.copy(), words.copy(), np.zeros(1, dtype=np.int64)


_FIELDS = KernelProblem._fields + KernelPolicy._fields + KernelCost._fields + KernelOutputs._fields
if tuple(inspect.signature(_rollout_tabular.py_func).parameters) != _FIELDS:  # the splat's order is the fields'
    raise RuntimeError("training.kernel: _rollout_tabular's parameters must be the named tuples' fields, in order")

# The compiled functions with a plain callable type for the (typed) callers: a numba dispatcher's own
# signature is its Python function's, which mypy would check against numpy views and scalars.
run_rollout = cast(Callable[..., None], rollout_tabular)
run_node_costs = cast(Callable[..., None], node_costs)
run_build_hash = cast(Callable[..., None], build_hash)
run_new_keys = cast(Callable[..., None], new_keys)
run_merge_keys = cast(Callable[..., None], merge_keys)
run_counting_update = cast(Callable[..., None], counting_update)
run_window_elite = cast(Callable[..., None], window_elite)
run_window_elite_hard = cast(Callable[..., None], window_elite_hard)


def set_threads(threads: int) -> None:
    """Run the kernel on ``threads`` threads (at most numba's pool)."""
    pool = int(getattr(numba.config, "NUMBA_NUM_THREADS"))  # noqa: B009 - numba.config is dynamic
    numba.set_num_threads(max(1, min(int(threads), pool)))


_POOL_STARTED = False


def start_pool() -> bool:
    """Start numba's thread pool with a parallel launch that does nothing; True the first time.

    The OpenMP runtime is shared with torch (one ``libgomp.so.1`` in the process), and its start-up sets
    the OpenMP thread count to numba's pool size: callers restore torch's count afterwards
    (``training.rollout.kernel_threads``).
    """
    global _POOL_STARTED
    if _POOL_STARTED:
        return False
    merge_keys(*empty_merge())
    _POOL_STARTED = True
    return True


def as_numpy(tensor: Any) -> np.ndarray:
    """A CPU tensor's numpy view (no copy)."""
    return tensor.detach().numpy()
