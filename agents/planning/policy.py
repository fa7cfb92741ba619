"""The trained masters' policy on the agent side: MDP state encoding (Table 2), policy files, the ``ce`` planner.

Torch-free: an agent process loads the numpy export (``policy.npz``) that the trainer writes beside its
checkpoint ``policy.pt``.  The batched torch encoder of ``training.mdp`` is tested equal to this one.

State (Table 2, generalised to M masters and S slaves), computed from *planned* (noise-free) positions:

* the heading of every master, in ``heading_bins`` equal bins over [0, 2π);
* the range of every master–slave pair, binned at ``range_edges_m`` (``[0,100), [100,700), [700,∞)``);
* for every slave and every pair of masters (i < j), the angle the slave subtends between them, folded
  into [0°, 90°] (θ and 180° − θ give the same geometry) and binned at ``angle_edges_deg``;
* optionally (``time_bins`` > 1, not in the paper) the mission phase ⌊k·time_bins/N⌋ of node k.

The joint state is the mixed-radix number of these features (2,834,352 states for the paper); a state
space of 2^63 joint states or more (4 masters, or 2 masters and 12 slaves) is keyed by a 63-bit hash of
its words, verified against the words the table stores (``agents.planning.state``).  Only visited states
are stored: a policy table is a sorted array of state keys and one probability row per key and master
(and, for hashed keys, the words of each).  A state that is not in the table takes the zero-turn action
when run greedily, and the initial (uniform) distribution when sampled.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from dataclasses import dataclass, field
from functools import cached_property
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import MdpConfig
from agents.estimation import information as info
from agents.models.kinematics import advance_pose
from agents.planning import state
from agents.planning.planners import PlanningProblem
from agents.planning.state import DISTANCE_FLOOR_M
from common.atomic import atomic_write, deflated_zip, open_sealed_zip, seal_zip
from common.errors import BadInput
from common.seeding import child_rng

FORMAT_VERSION = 2  # 2: a table of hashed keys carries their words; tables of exact keys are written as 1
EXACT_FORMAT = 1  # the format of a table whose keys are the states themselves (every policy before 2)
READABLE_FORMATS = (1, 2)


@dataclass(frozen=True)
class StateSpec:
    """How states are encoded: agent counts and the bins of every feature.

    Attributes:
        masters: Number of masters M.
        slaves: Number of slaves S.
        heading_bins: Equal heading bins over [0, 2π).
        range_edges_m: Inner edges of the range bins, metres, increasing.
        angle_edges_deg: Inner edges of the folded-angle bins over [0°, 90°], degrees, increasing.
        time_bins: Mission phases (1: no time feature, the paper's Table 2).
        steps: Mission cycles N (the phase of node k is ⌊k·time_bins/N⌋).
    """

    masters: int
    slaves: int
    heading_bins: int = 12
    range_edges_m: tuple[float, ...] = (100.0, 700.0)
    angle_edges_deg: tuple[float, ...] = (30.0, 60.0)
    time_bins: int = 1
    steps: int = 100
    pairs: tuple[tuple[int, int], ...] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pairs", tuple(combinations(range(self.masters), 2)))

    @cached_property
    def angle_cos_thresholds(self) -> tuple[float, ...]:
        """cos of each angle edge: a folded angle θ is at least edge e exactly when |cos θ| ≤ cos e."""
        return tuple(math.cos(math.radians(e)) for e in self.angle_edges_deg)

    @cached_property
    def radices(self) -> tuple[int, ...]:
        """Number of values of every feature, in key order: headings, ranges, angles, phase."""
        m, s, p = self.masters, self.slaves, len(self.pairs)
        out = [self.heading_bins] * m + [len(self.range_edges_m) + 1] * (m * s)
        out += [len(self.angle_edges_deg) + 1] * (p * s)
        return tuple(out + ([self.time_bins] if self.time_bins > 1 else []))

    @cached_property
    def weights(self) -> tuple[int, ...]:
        """Mixed-radix place value of every feature (the first feature varies fastest)."""
        out, place = [], 1
        for r in self.radices:
            out.append(place)
            place *= r
        return tuple(out)

    @cached_property
    def size(self) -> int:
        """Number of joint states (never allocated)."""
        return math.prod(self.radices)

    @cached_property
    def word_groups(self) -> tuple[tuple[int, int], ...]:
        """The digits [lo, hi) of every word of the key (``agents.planning.state.word_groups``)."""
        return state.word_groups(self.radices)

    @cached_property
    def word_weights(self) -> tuple[int, ...]:
        """Place value of every digit within its word (equal to ``weights`` for a one-word state space)."""
        return state.word_weights(self.radices, self.word_groups)

    @cached_property
    def exact(self) -> bool:
        """Whether the key is the state itself (fewer than 2^63 joint states: one word); else it is hashed."""
        return len(self.word_groups) == 1

    @cached_property
    def stored_words(self) -> int:
        """Words stored beside every visited key to verify it: 0 for exact keys, else the word count."""
        return 0 if self.exact else len(self.word_groups)

    def check(self) -> None:
        """Raise ``BadInput`` for an encoding no key can hold: a feature without values, or too many."""
        if min(self.radices, default=1) < 1 or max(self.radices, default=1) >= state.WORD_LIMIT:
            raise BadInput(f"mdp: every state feature needs 1 to 2^63 − 1 values, not {self.radices}")

    def to_dict(self) -> dict[str, Any]:
        """Plain builtins (for the policy file)."""
        return {
            "masters": self.masters,
            "slaves": self.slaves,
            "heading_bins": self.heading_bins,
            "range_edges_m": list(self.range_edges_m),
            "angle_edges_deg": list(self.angle_edges_deg),
            "time_bins": self.time_bins,
            "steps": self.steps,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StateSpec:
        """Inverse of ``to_dict``."""
        return cls(
            masters=int(data["masters"]),
            slaves=int(data["slaves"]),
            heading_bins=int(data["heading_bins"]),
            range_edges_m=tuple(float(v) for v in data["range_edges_m"]),
            angle_edges_deg=tuple(float(v) for v in data["angle_edges_deg"]),
            time_bins=int(data["time_bins"]),
            steps=int(data["steps"]),
        )


def state_spec(mdp: MdpConfig, masters: int, slaves: int, steps: int) -> StateSpec:
    """The encoding of a scenario's ``[mdp]`` table for M masters, S slaves and N cycles."""
    return StateSpec(
        masters=masters,
        slaves=slaves,
        heading_bins=mdp.heading_bins,
        range_edges_m=tuple(mdp.range_edges_m),
        angle_edges_deg=tuple(mdp.angle_edges_deg),
        time_bins=mdp.time_bins,
        steps=steps,
    )


def pair_geometry(
    master_x_m: np.ndarray, master_y_m: np.ndarray, slave_x_m: np.ndarray, slave_y_m: np.ndarray, spec: StateSpec
) -> tuple[np.ndarray, np.ndarray]:
    """Master–slave ranges and |cos| of the angle each slave subtends between each pair of masters.

    Args:
        master_x_m, master_y_m: Master positions, shape (..., M), metres.
        slave_x_m, slave_y_m: Slave positions, shape (S,) or (..., S), metres.
        spec: The encoding (for the master pairs).

    Returns:
        ``(ranges_m, cos_abs)`` of shapes (..., M, S) and (..., P, S): ``agents.planning.state.pair_geometry``,
        the equations every training engine uses too.
    """
    return state.pair_geometry(master_x_m, master_y_m, slave_x_m, slave_y_m, spec.pairs)


def pair_geometry_signed(
    master_x_m: np.ndarray, master_y_m: np.ndarray, slave_x_m: np.ndarray, slave_y_m: np.ndarray, spec: StateSpec
) -> tuple[np.ndarray, np.ndarray]:
    """``pair_geometry`` with the signed cos u·v / (|u||v|) of the angle in [0°, 180°] (for figures; the state folds it)."""
    dx = master_x_m[..., :, None] - slave_x_m[..., None, :]
    dy = master_y_m[..., :, None] - slave_y_m[..., None, :]
    ranges = state.range_m(dx, dy)
    (dxi, dxj), (dyi, dyj), (ri, rj) = (state.pair_rows(a, spec.pairs) for a in (dx, dy, ranges))
    return ranges, (dxi * dxj + dyi * dyj) / np.maximum(ri * rj, DISTANCE_FLOOR_M)


def heading_bin(heading_rad: np.ndarray, bins: int) -> np.ndarray:
    """Heading bin ⌊ψ·bins/2π⌋ mod bins (any unwrapped heading), int64 (``agents.planning.state.heading_bin``).

    A NaN or infinite heading has bin −1 (its state's key is ``agents.planning.state.NO_KEY``).
    """
    hb = np.asarray(state.heading_bin(heading_rad, bins))
    return np.where(np.isnan(hb), -1.0, hb).astype(np.int64)


def encode_features(
    master_x_m: np.ndarray,
    master_y_m: np.ndarray,
    heading_rad: np.ndarray,
    slave_x_m: np.ndarray,
    slave_y_m: np.ndarray,
    step: int,
    spec: StateSpec,
) -> np.ndarray:
    """The feature vector of Table 2 (plus phase), shape (..., F), integer; see ``agents.planning.state``."""
    ranges, cos_abs = pair_geometry(master_x_m, master_y_m, slave_x_m, slave_y_m, spec)
    lead = ranges.shape[:-2]
    parts = [
        heading_bin(heading_rad, spec.heading_bins),
        np.asarray(state.range_bin(ranges, spec.range_edges_m), dtype=np.int64).reshape(*lead, -1),
        np.asarray(state.angle_bin(cos_abs, spec.angle_cos_thresholds), dtype=np.int64).reshape(*lead, -1),
    ]
    if spec.time_bins > 1:
        parts.append(np.full((*lead, 1), phase(step, spec), dtype=np.int64))
    return np.concatenate(parts, axis=-1)


def phase(step: int, spec: StateSpec) -> int:
    """Mission phase of node ``step``: ⌊k·time_bins/N⌋, clipped to the last phase."""
    return min(step * spec.time_bins // max(spec.steps, 1), spec.time_bins - 1)


def state_words(features: np.ndarray, spec: StateSpec) -> np.ndarray:
    """The words (..., W) of feature vectors (..., F): each group's mixed-radix number, int64.

    Every word, also for an exact key (whose single word is the key itself); see ``agents.planning.state``.
    """
    digits = np.asarray(features, dtype=np.int64)
    weights = np.asarray(spec.word_weights, dtype=np.int64)
    flat = digits.reshape(-1, digits.shape[-1])  # ≥ 1-d words: numpy scalars warn on the hash's wrapping products
    words = [state.mixed_radix_key(flat[:, lo:hi], weights[lo:hi]) for lo, hi in spec.word_groups]
    return np.stack(words, axis=-1).reshape(*digits.shape[:-1], len(words))


def keys_of_words(words: np.ndarray, valid: np.ndarray, spec: StateSpec) -> np.ndarray:
    """Joint keys of words (..., W): the word of an exact key, else ``agents.planning.state.hashed_key``.

    ``valid`` (...): False where a digit was below 0 (the key is then ``NO_KEY``).
    """
    flat = words.reshape(-1, words.shape[-1])
    keys = flat[:, 0] if spec.exact else state.hashed_key([flat[:, w] for w in range(flat.shape[1])])
    return np.where(valid.reshape(-1), keys, state.NO_KEY).reshape(words.shape[:-1])


def encode_state(features: np.ndarray, spec: StateSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(state_keys, check_words)`` of feature vectors (..., F), the words computed once."""
    digits = np.asarray(features, dtype=np.int64)
    valid = (digits >= 0).all(axis=-1)
    if spec.exact:  # the one word is the key (no hash: no wrapping products, any shape)
        key = state.mixed_radix_key(digits, np.asarray(spec.word_weights, dtype=np.int64))
        return np.where(valid, key, state.NO_KEY), np.zeros((*digits.shape[:-1], 0), dtype=np.int64)
    words = state_words(digits, spec)
    return keys_of_words(words, np.asarray(valid), spec), words


def state_keys(features: np.ndarray, spec: StateSpec) -> np.ndarray:
    """Joint state key of feature vectors (..., F), int64 (``agents.planning.state``: exact, or hashed).

    A feature vector with a digit below 0 (a NaN heading) has ``NO_KEY``, which no table holds.
    """
    return encode_state(features, spec)[0]


def check_words(features: np.ndarray, spec: StateSpec) -> np.ndarray:
    """What a table stores beside each key to verify it, (..., ``spec.stored_words``): no column for exact keys."""
    return state_words(features, spec)[..., : spec.stored_words]


def decode_words(words: np.ndarray, spec: StateSpec) -> np.ndarray:
    """Feature vectors (..., F) of state words (..., W) (the inverse of ``state_words``)."""
    words = np.asarray(words, dtype=np.int64)
    out = []
    for w, (lo, hi) in enumerate(spec.word_groups):
        rest = words[..., w]
        for f in range(lo, hi):
            out.append(rest % spec.radices[f])
            rest = rest // spec.radices[f]
    return np.stack(out, axis=-1)


def decode_keys(keys: np.ndarray, spec: StateSpec) -> np.ndarray:
    """Feature vectors (..., F) of exact joint state keys (the inverse of ``state_keys``).

    Raises:
        ValueError: the keys are hashed (``spec.exact`` is False); decode their words instead.
    """
    if not spec.exact:
        raise ValueError("hashed state keys cannot be decoded; decode the stored words (decode_words)")
    return decode_words(np.asarray(keys, dtype=np.int64)[..., None], spec)


@dataclass(frozen=True)
class PolicyTable:
    """A tabular policy over visited states.

    Attributes:
        spec: The state encoding it was trained with.
        actions_rps: Turn rates of the action set, shape (A,), rad/s.
        keys: Visited state keys, sorted, shape (R,), int64.
        probs: Action probabilities per key and master, shape (R, M, A).
        meta: Free-form provenance (scenario, seed, iterations, versions).
        words: The words of every key, (R, ``spec.stored_words``): none for exact keys, which are the
            states; for hashed keys, what a look-up compares (a key whose words differ is another state).
    """

    spec: StateSpec
    actions_rps: np.ndarray
    keys: np.ndarray
    probs: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    words: np.ndarray | None = None

    kind = "tabular"

    def __post_init__(self) -> None:
        if self.words is None:
            if not self.spec.exact:
                raise ValueError("a table of hashed state keys needs the words of its keys")
            object.__setattr__(self, "words", np.zeros((len(self.keys), 0), dtype=np.int64))

    @property
    def key_words(self) -> np.ndarray:
        """``words`` (R, W), never None."""
        assert self.words is not None
        return self.words

    @property
    def zero_action(self) -> int:
        """The action with the turn rate nearest zero (taken greedily in unvisited states)."""
        return int(np.argmin(np.abs(self.actions_rps)))

    def rows(self, keys: np.ndarray, words: np.ndarray | None = None) -> np.ndarray:
        """Row of each key in the table, −1 where the state was never visited.

        ``words`` (..., W): the states' ``check_words``, required for hashed keys (a key found with other
        words is another state: −1).
        """
        keys = np.asarray(keys, dtype=np.int64)
        if self.keys.size == 0:
            return np.full(keys.shape, -1, dtype=np.int64)
        pos = np.minimum(np.searchsorted(self.keys, keys), self.keys.size - 1)
        hit = self.keys[pos] == keys
        if self.spec.stored_words:
            if words is None:
                raise ValueError("hashed state keys are looked up with their words")
            hit &= (self.key_words[pos] == np.asarray(words, dtype=np.int64)).all(axis=-1)
        return np.where(hit, pos, -1)

    def rows_of(self, features: np.ndarray) -> np.ndarray:
        """``rows`` of feature vectors (..., F)."""
        return self.rows(*encode_state(features, self.spec))

    def probabilities(self, keys: np.ndarray, words: np.ndarray | None = None) -> np.ndarray:
        """Action distribution per key and master, shape (..., M, A); uniform for unvisited states."""
        return self.probabilities_of_rows(self.rows(keys, words))

    def probabilities_of_rows(self, rows: np.ndarray) -> np.ndarray:
        """``probabilities`` of table rows (``rows``: −1 for unvisited states)."""
        m, a = self.spec.masters, len(self.actions_rps)
        out = np.full((*rows.shape, m, a), 1.0 / a)
        hit = rows >= 0
        out[hit] = self.probs[rows[hit]]
        return out

    def greedy(self, keys: np.ndarray, words: np.ndarray | None = None) -> np.ndarray:
        """Most probable action (first on ties) per key and master, (..., M); zero turn when unvisited."""
        return self.greedy_of_rows(self.rows(keys, words))

    def greedy_of_rows(self, rows: np.ndarray) -> np.ndarray:
        """``greedy`` of table rows (``rows``: −1 for unvisited states)."""
        out = np.full((*rows.shape, self.spec.masters), self.zero_action, dtype=np.int64)
        hit = rows >= 0
        out[hit] = np.argmax(self.probs[rows[hit]], axis=-1)
        return out


@dataclass(frozen=True)
class FactoredPolicy:
    """Factored logits: logit(s, m, a) = bias[m, a] + Σ_f table_f[value_f(s), m, a] (generalises).

    Attributes:
        spec: The state encoding.
        actions_rps: Turn rates, shape (A,), rad/s.
        offsets: Start row of every feature's values in ``weights``, shape (F,).
        weights: Stacked per-feature logit tables, shape (Σ radices, M, A).
        bias: Shape (M, A).
        meta: Provenance.
    """

    spec: StateSpec
    actions_rps: np.ndarray
    offsets: np.ndarray
    weights: np.ndarray
    bias: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    kind = "factored"

    @property
    def zero_action(self) -> int:
        """The action with the turn rate nearest zero."""
        return int(np.argmin(np.abs(self.actions_rps)))

    def logits(self, features: np.ndarray) -> np.ndarray:
        """Logits per feature vector and master, shape (..., M, A)."""
        return self.bias + self.weights[features + self.offsets].sum(axis=-3)

    def probabilities_from_features(self, features: np.ndarray) -> np.ndarray:
        """Softmax of the logits, (..., M, A)."""
        z = self.logits(features)
        z = np.exp(z - z.max(axis=-1, keepdims=True))
        return z / z.sum(axis=-1, keepdims=True)


Policy = PolicyTable | FactoredPolicy


def feature_offsets(spec: StateSpec) -> np.ndarray:
    """Start row of every feature in a stacked per-feature table."""
    return np.concatenate([[0], np.cumsum(spec.radices)[:-1]]).astype(np.int64)


def write_policy_npz(policy: Policy, path: Path) -> None:
    """Write a policy as ``.npz`` (numpy only, no pickle), atomically.

    Format 2 for a table of hashed keys (it adds the ``words`` array); every other policy is written in
    format 1, as before there were hashed keys.
    """
    hashed = isinstance(policy, PolicyTable) and policy.spec.stored_words > 0
    header = {
        "format": FORMAT_VERSION if hashed else EXACT_FORMAT,
        "kind": policy.kind,
        "spec": policy.spec.to_dict(),
        "meta": policy.meta,
    }
    arrays: dict[str, np.ndarray] = {
        "header": np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8),
        "actions_rps": np.asarray(policy.actions_rps, dtype=float),
    }
    if isinstance(policy, PolicyTable):
        arrays |= {"keys": policy.keys.astype(np.int64), "probs": policy.probs.astype(float)}
        if hashed:
            arrays["words"] = policy.key_words.astype(np.int64)
    else:
        arrays |= {"offsets": policy.offsets, "weights": policy.weights, "bias": policy.bias}
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # type: ignore[arg-type]
    atomic_write(path, seal_zip(deflated_zip(buffer.getvalue())))  # its last bytes: a digest checked by load_policy


def export_path(path: Path) -> Path:
    """The numpy export of a checkpoint: ``policy.pt`` → ``policy.npz`` beside it (``.npz`` as given)."""
    return path if path.suffix == ".npz" else path.with_suffix(".npz")


def load_policy(path: Path) -> Policy:
    """Load a trained policy without torch: ``policy.npz``, or the ``.npz`` beside a ``policy.pt``.

    Raises:
        BadInput: a missing, unreadable or malformed file.
    """
    npz = export_path(Path(path))
    if not npz.is_file():
        raise BadInput(f"{path}: no exported policy {npz.name} beside it (cenav train writes one)")
    sealed = open_sealed_zip(npz, "policy")  # a truncated or altered file stops here
    try:
        with np.load(io.BytesIO(sealed), allow_pickle=False) as data:
            header = json.loads(bytes(data["header"]).decode("utf-8"))
            arrays = {k: data[k] for k in data.files if k != "header"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise BadInput(f"{npz}: not a cenav policy file ({exc.__class__.__name__}: {exc})") from None
    return _policy_from(header, arrays, npz)


def _policy_from(header: dict[str, Any], arrays: dict[str, np.ndarray], source: Path) -> Policy:
    if header.get("format") not in READABLE_FORMATS:
        raise BadInput(f"{source}: policy format {header.get('format')!r}, expected one of {list(READABLE_FORMATS)}")
    try:
        spec = StateSpec.from_dict(header["spec"])
        actions = np.asarray(arrays["actions_rps"], dtype=float)
        if header["kind"] == "tabular":
            keys, probs = np.asarray(arrays["keys"], dtype=np.int64), np.asarray(arrays["probs"], dtype=float)
            shape_ok = probs.shape == (keys.size, spec.masters, actions.size) and bool(np.all(np.diff(keys) > 0))
            if not shape_ok:
                raise ValueError("keys/probs shapes or order")
            words = np.asarray(arrays.get("words", np.zeros((keys.size, 0))), dtype=np.int64)
            if words.shape != (keys.size, spec.stored_words):
                raise ValueError(f"words of shape {words.shape}, expected {(keys.size, spec.stored_words)}")
            return PolicyTable(spec, actions, keys, probs, header.get("meta", {}), words)
        if header["kind"] == "factored":
            return FactoredPolicy(
                spec, actions, arrays["offsets"], arrays["weights"], arrays["bias"], header.get("meta", {})
            )
        raise ValueError(f"kind {header['kind']!r}")
    except (KeyError, ValueError, TypeError) as exc:
        raise BadInput(f"{source}: malformed policy ({exc})") from None


GEOMETRY_DIGEST = "geometry_digest"  # the ``meta`` key of the digest of the training's geometry


def geometry_digest(problem: PlanningProblem) -> str:
    """A digest of the geometry a policy plans for (16 hex digits of SHA-256): cycles, cycle length, the
    masters' starts, headings and speeds, the slaves' planned nodes and the action set."""
    digest = hashlib.sha256(f"{problem.steps} {problem.dt_s!r}".encode())
    for values in (
        problem.master_starts_m, problem.master_headings_rad, problem.master_speeds_mps, problem.slave_nodes_m,
        problem.actions_rps,
    ):  # fmt: skip
        digest.update(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return digest.hexdigest()[:16]


def geometry_mismatch(policy: Policy, problem: PlanningProblem) -> str | None:
    """Why ``policy`` was trained on another geometry than ``problem``'s (its ``meta`` digest differs), or
    ``None`` (the same geometry, or a policy from before the digest was recorded)."""
    trained = policy.meta.get(GEOMETRY_DIGEST)
    if trained is None or trained == geometry_digest(problem):
        return None
    scenario = policy.meta.get("scenario")
    return (
        f"trained on another geometry (scenario {scenario!r}: other starts, paths, speeds or cycles); "
        "its plans may not suit this scenario"
    )


def check_policy_fits(policy: Policy, problem: PlanningProblem) -> None:
    """Raise ``BadInput`` if ``policy`` was trained for other agent counts, actions or mission length."""
    spec, where = policy.spec, "--policy"
    if spec.masters != len(problem.master_names) or spec.slaves != len(problem.slave_names):
        raise BadInput(
            f"{where}: trained for {spec.masters} masters and {spec.slaves} slaves; the scenario has "
            f"{len(problem.master_names)} and {len(problem.slave_names)}"
        )
    if policy.actions_rps.shape != problem.actions_rps.shape or not np.allclose(
        policy.actions_rps, problem.actions_rps
    ):
        raise BadInput(f"{where}: trained with actions {policy.actions_rps.tolist()} (scenario: mdp.actions_rps)")
    if spec.time_bins > 1 and spec.steps != problem.steps:
        raise BadInput(f"{where}: trained with time phases for {spec.steps} cycles; the scenario has {problem.steps}")


def choose_actions(
    policy: Policy, features: np.ndarray, rng: np.random.Generator | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Actions for feature vectors (..., F): greedy when ``rng`` is None, else sampled.

    Returns:
        ``(actions, probabilities)``: shapes (..., M) and (..., M, A) (the distribution they came from).
    """
    actions, probs, _ = _act(policy, features, rng)
    return actions, probs


def _act(
    policy: Policy, features: np.ndarray, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``choose_actions`` and whether each state is in the table (always for a factored policy), (...)."""
    if isinstance(policy, PolicyTable):
        rows = policy.rows_of(features)
        probs, visited = policy.probabilities_of_rows(rows), rows >= 0
        if rng is None:
            return policy.greedy_of_rows(rows), probs, visited
    else:
        visited = np.ones(features.shape[:-1], dtype=bool)
        probs = policy.probabilities_from_features(features)
        if rng is None:
            return np.argmax(probs, axis=-1), probs, visited
    cdf = np.cumsum(probs, axis=-1)
    u = rng.random(cdf.shape[:-1])[..., None]
    return np.minimum((u >= cdf).sum(axis=-1), cdf.shape[-1] - 1), probs, visited


@dataclass(frozen=True)
class PolicyTrace:
    """A policy rollout on the planned positions.

    Attributes:
        plan: Action indices, shape (N, M).
        features: State features at nodes 0..N-1, shape (N, F).
        probabilities: The distribution each action came from, shape (N, M, A).
        visited: Whether the state at each node was in the table (always True for factored), shape (N,).
    """

    plan: np.ndarray
    features: np.ndarray
    probabilities: np.ndarray
    visited: np.ndarray


def policy_rollout(problem: PlanningProblem, policy: Policy, rng: np.random.Generator | None = None) -> PolicyTrace:
    """Run ``policy`` on the planned (noise-free) positions: greedy, or sampled from ``rng``."""
    check_policy_fits(policy, problem)
    n, m = problem.steps, len(problem.master_names)
    x, y = problem.master_starts_m[:, 0].copy(), problem.master_starts_m[:, 1].copy()
    h = problem.master_headings_rad.astype(float).copy()
    sx, sy = problem.slave_nodes_m[:, :, 0], problem.slave_nodes_m[:, :, 1]
    plan = np.zeros((n, m), dtype=np.int64)
    feats, probs, visited = [], [], np.ones(n, dtype=bool)
    for k in range(n):
        f = encode_features(x, y, h, sx[:, k], sy[:, k], k, policy.spec)
        plan[k], p, visited[k] = _act(policy, f, rng)
        feats.append(f)
        probs.append(p)
        x, y, h = advance_pose(x, y, h, problem.master_speeds_mps, problem.actions_rps[plan[k]], problem.dt_s)
    return PolicyTrace(plan, np.stack(feats), np.stack(probs), visited)


class PolicyFromBelief:
    """A trained policy run from believed slave positions (closed-loop ``ce``).

    At node k the state (Table 2) is computed from the masters' poses and every slave's μ_k = p_k +
    (m_r − p_r) (``SlaveBelief.mean_m``); the joint action is the policy's greedy one, or drawn from it
    with ``rng``.  The information J_k plays no part (the policy's state has none).

    Args:
        policy: The trained policy (``agents.planning.policy.load_policy``).
        rng: Draw each joint action from the policy with this generator; ``None``: greedy.
    """

    def __init__(self, policy: Policy, rng: np.random.Generator | None = None) -> None:
        self.policy, self.rng = policy, rng

    def prepare(self, problem: PlanningProblem) -> np.ndarray:
        """The planned slave nodes p_k, shape (S, N+1, 2); raise ``BadInput`` if the policy does not fit."""
        check_policy_fits(self.policy, problem)
        return np.asarray(problem.slave_nodes_m, dtype=float)

    def decide_from_belief(
        self,
        mission: np.ndarray,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        offsets_m: np.ndarray,
        information: info.Sym2,
    ) -> np.ndarray:
        """The joint action (M,) at node ``step`` from the masters' poses (M,) and the slaves' offsets
        m_r − p_r (S, 2) (``information`` is unused)."""
        believed_m = mission[:, step] + offsets_m  # μ_k, (S, 2)
        features = encode_features(
            x_m, y_m, heading_rad, believed_m[:, 0], believed_m[:, 1], step, self.policy.spec
        )
        return np.asarray(choose_actions(self.policy, features, self.rng)[0], dtype=np.int64)


class PolicyPlanner:
    """The masters' trained CE policy, run on the planned positions (greedy by default).

    Args:
        policy: ``policy.pt`` (its ``policy.npz`` export is read, torch is not imported) or ``policy.npz``,
            or an already loaded policy.
        sampled: Draw each action from the policy with the planner's generator instead of the argmax.
    """

    def __init__(self, policy: Path | str | Policy, sampled: bool = False) -> None:
        self.policy = policy if isinstance(policy, PolicyTable | FactoredPolicy) else load_policy(Path(policy))
        self.sampled = sampled

    def plan(self, problem: PlanningProblem, rng: np.random.Generator) -> np.ndarray:
        """The joint plan (N, M)."""
        return policy_rollout(problem, self.policy, rng if self.sampled else None).plan

    def belief_planner(self, seed: int) -> PolicyFromBelief:
        """What replans from the masters' belief in closed loop: the policy from believed slave positions
        (the sampled policy draws from the run's planner generator, ``child_rng(seed, "planner")``, the same
        in every master)."""
        return PolicyFromBelief(self.policy, child_rng(seed, "planner") if self.sampled else None)
