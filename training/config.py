"""Frozen, validated configuration of the cost (eqs. 16–18) and the CE trainer (eqs. 19–27).

Kept free of torch so that loading a scenario never imports it.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

#: Largest value a bounded field takes (so inf is rejected; no setting here is that large).
MAX_VALUE = 1e9
Positive = Annotated[float, msgspec.Meta(gt=0.0, le=MAX_VALUE)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0, le=MAX_VALUE)]
PositiveOrInf = Annotated[float, msgspec.Meta(gt=0.0)]
"""A positive limit where ``inf`` means none."""
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]

_STRUCT = {"frozen": True, "kw_only": True, "forbid_unknown_fields": True}

ENGINE_NAMES = ("auto", "kernel", "torch")  # the training engines (``training.engine``; ``cenav train --engine``)


class CostConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[cost]``: the per-node cost R_k = R¹_k + R²_k.

    Attributes:
        k: Weight K of the angle cost (16).
        r_min_m: Minimum safe master–slave range r_min, metres.
        r_fit_m: Upper end of the range suitable for navigation r_fit, metres.
        r_max_m: Maximum range r_max, metres (``inf`` for none).
        c1: Coefficient C¹ of the too-close branch of (17).
        c2: Coefficient C² of the too-far branch of (17).
        exponent_clip: The exponent of (17) is in metres and overflows; it is clipped at this value.
        angle_quality: D in (16): ``"paper"`` is eq. (16) as printed (it also rewards equal ranges,
            ζ = 1); ``"sine"`` is |sin Δθ|, the two-range geometry factor when the range noise does not
            grow with range (this project's ranging model): det of the information of the two ranges
            is sin²Δθ/σ_r⁴.  Not in the paper.
        kind: What R¹ measures: ``"paper"`` is the angle cost (16); ``"information"`` (not in the paper)
            is the slaves' predicted position variance Σ_slaves trace(J_k⁻¹), m², J the information of
            the posterior Cramér–Rao recursion carried along the rollout with the scenario's odometry
            and range noise (``training.cost_information``).  It works for any number of masters, one
            included.  The default is ``"information"``: it trains the better policy on 6 of the 8
            scenarios of the embedded suite (docs/leaderboard.md); the embedded ``paper`` scenario sets
            ``"paper"``, so that ``cenav reproduce`` stays a reproduction.
        penalty: The shape of R² outside [r_min, r_fit]: ``"exponential"`` is eq. (17); ``"linear"``
            (not in the paper) is C¹·(r_min − r) below and C²·(r − r_fit) above, a cost per metre outside
            the window; ``"auto"`` is eq. (17) for ``kind = "paper"`` and linear for ``"information"``.
        window: How the elite weighs the window: ``"soft"`` ranks trajectories by Σ R¹ + Σ R² (the paper);
            ``"hard"`` (not in the paper) ranks them lexicographically, Σ R² first (the penalty: C per metre
            outside the window with the linear penalty) and Σ R¹ second, so a trajectory that leaves the
            window less is always preferred, whatever its information; ``"auto"`` is soft for
            ``kind = "paper"``; for ``"information"`` a training job decides it
            (``training.job.resolved_window``): hard where a baseline plan keeps the window, soft where none
            does (read alone, ``hard_window`` takes it as hard).  η_m stays the total cost of the last elite.
        window_tolerance_m: How far a range may leave [r_min, r_fit] with the plan still called feasible,
            metres (``training.feasibility``; the cost itself is unchanged).  0: any excursion is
            infeasible.
    """

    k: NonNegative = 50.0
    r_min_m: NonNegative = 100.0
    r_fit_m: Positive = 700.0
    r_max_m: PositiveOrInf = float("inf")
    c1: NonNegative = 50.0
    c2: NonNegative = 50.0
    exponent_clip: Positive = 50.0
    angle_quality: Literal["paper", "sine"] = "paper"
    kind: Literal["paper", "information"] = "information"
    penalty: Literal["auto", "exponential", "linear"] = "auto"
    window: Literal["auto", "soft", "hard"] = "auto"
    window_tolerance_m: NonNegative = 0.0

    @property
    def window_by_job(self) -> bool:
        """Whether a training job decides the window (``window = "auto"`` with the information cost)."""
        return self.window == "auto" and self.kind == "information"

    @property
    def hard_window(self) -> bool:
        """Whether the elite is ranked violation first (``window``, ``auto`` resolved by ``kind``)."""
        return self.window == "hard" or (self.window == "auto" and self.kind == "information")

    @property
    def linear_penalty(self) -> bool:
        """Whether R² grows linearly outside the window (``penalty``, ``auto`` resolved by ``kind``)."""
        return self.penalty == "linear" or (self.penalty == "auto" and self.kind == "information")


def calm_step(eta: float, last_eta: float, cfg: TrainingConfig) -> bool:
    """Whether one iteration meets the stop rule's band: |η_m − η_{m−1}| ≤ max(``stop_tolerance``,
    ``stop_relative``·|η_m|) (eq. 27 with ``stop_relative = 0``); never for a NaN or infinite η."""
    return abs(eta - last_eta) <= max(cfg.stop_tolerance, cfg.stop_relative * abs(eta))


class TrainingConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[training]``: the Cross-Entropy trainer.

    Attributes:
        samples: Rollouts L per iteration.
        elite: Elite size (the cheapest rollouts); η_m is the elite's largest cost.
        max_iterations: Iteration cap.
        stop_tolerance: Stop when |η_m − η_{m−1}| is at most this (in η's units) ...
        stop_relative: ... or at most this fraction of |η_m| (not in the paper: η of a large fleet is
            ~10⁸, where an absolute band of 1 is never met; 0 is eq. (27) as written) ...
        stop_patience: ... for this many consecutive iterations.
        smoothing_start: μ₁ at iteration 0 (μ₁ = max(floor, start·decay^m), μ₂ = 1 − μ₁).
        smoothing_decay: Per-iteration decay of μ₁.
        smoothing_floor: Lower bound of μ₁.
        update: ``"counting"`` (eq. 25) or ``"gradient"`` (maximise the elite log-likelihood with Adam).
        policy: ``"tabular"`` (one row per visited state, Table 2) or ``"factored"`` (logits summed over
            the state's features, which generalise to unvisited states; needs ``update = "gradient"``).
        learning_rate: Adam step size of the gradient update.
        gradient_steps: Adam steps per CE iteration of the gradient update.
        checkpoint_every: ``cenav train`` writes ``policy.pt`` every this many iterations (and at the end).
        elite_window: ``0``: the elite are the cheapest whole trajectories, eqs. (19)–(22).  ``W`` > 0 (not
            in the paper): the action taken at node k is counted in (23)–(24) when its trajectory is among
            the ``elite`` cheapest over the W nodes that action reaches first (k+1..k+W) — credit goes to
            the action for the cost it causes, not for the luck of the other 2N−1 decisions.  η_m and the
            stop rule still use whole-trajectory costs.
    """

    samples: Annotated[int, msgspec.Meta(ge=1)] = 300
    elite: Annotated[int, msgspec.Meta(ge=1)] = 30
    max_iterations: Annotated[int, msgspec.Meta(ge=1)] = 2000
    stop_tolerance: NonNegative = 1.0
    stop_relative: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 1e-3
    stop_patience: Annotated[int, msgspec.Meta(ge=1)] = 10
    smoothing_start: Fraction = 0.4
    smoothing_decay: Fraction = 0.99
    smoothing_floor: Fraction = 0.05
    update: Literal["counting", "gradient"] = "counting"
    policy: Literal["tabular", "factored"] = "tabular"
    learning_rate: Positive = 0.1
    gradient_steps: Annotated[int, msgspec.Meta(ge=1, le=10_000)] = 5
    checkpoint_every: Annotated[int, msgspec.Meta(ge=1)] = 50
    elite_window: Annotated[int, msgspec.Meta(ge=0, le=100_000)] = 0
