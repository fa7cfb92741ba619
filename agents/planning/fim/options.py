"""``[planner.fim]``: the options of the ``fim`` information planner, decoded from the scenario."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from common.errors import BadInput

Criterion = Literal["trace", "logdet", "max-eig", "trace-squared"]
Window = Literal["hard", "soft", "feasible"]
CRITERIA: tuple[Criterion, ...] = ("trace", "logdet", "max-eig", "trace-squared")
GUARD_CYCLES = 12  # cycles after the tree over which the guarded replanning compares each slave (docs/closed_loop.md)
SECTION = "planner.fim"


class FimOptions(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """``[planner.fim]``: how ``fim`` searches and what it minimises.

    Attributes:
        horizon: Cycles looked ahead H; the joint search tree has (A^M)^H leaves.
        criterion: ``"trace"`` (Σ trace J⁻¹ of the slaves' predicted information, A-optimal, m²),
            ``"logdet"`` (Σ −log det J, D-optimal), ``"max-eig"`` (Σ λ_max(J⁻¹), E-optimal: the variance
            along each slave's weakest direction, m²) or ``"trace-squared"`` (Σ trace J⁻¹ · trace J⁻¹ /
            ``criterion_scale_m2``, m²: the worst-served slave weighs more than in the plain sum).
        criterion_scale_m2: The trace at which ``"trace-squared"`` weighs a slave as ``"trace"`` does, m².
        window: How the range window [cost.r_min_m, cost.r_fit_m] is kept.  ``"hard"``: lexicographically,
            a leaf's violation (metres of master–slave range outside the window, summed over pairs and
            cycles) first and the criterion second, so that a plan keeping the window is always preferred
            to one that leaves it, and where none keeps it the least violation is chosen
            (``docs/planning.md``, "The range window"); ``"soft"``: the criterion plus ``penalty`` per metre
            outside; ``"feasible"``: hard at every decision where some leaf searched keeps every range
            inside, and where none does (the fleet has outgrown the window) soft with
            ``infeasible_penalty``, so that an unreachable window is not chased at the information's cost.
        penalty: ``window = "soft"``: weight of one metre of master–slave range outside [cost.r_min_m,
            cost.r_fit_m], per pair and cycle, in the criterion's units per metre (unused when hard).
        infeasible_penalty: ``window = "feasible"``: the soft penalty (criterion units per metre outside)
            of a decision where no leaf keeps the window.
        keep_r_min: ``window = "feasible"``: where no leaf keeps the whole window, give up r_fit alone and
            keep r_min hard (the metres below ``cost.r_min_m`` first, the criterion second: a master can
            always turn away from a slave); false: give up r_min together with r_fit.
        max_leaves: Largest tree searched exhaustively; a larger one keeps, level by level, only the
            cheapest nodes that fit (a beam).
        hold_cycles: Cycles each looked-ahead joint action is held (a level of the tree spans this many
            cycles: a look-ahead of horizon·hold_cycles cycles on the same (A^M)^H leaves); the first cycle
            of the best sequence is executed and the plan is redone every cycle.
        tail_cycles: Cycles after the tree's last level in which every master holds its course, scored
            like the others.
        guard: Closed loop only: guard every decision by the incumbent plan (no slave predicted worse than
            under the incumbent, ``docs/closed_loop.md``); false: every cycle's cheapest leaf from the belief.
        guard_cycles: Closed loop only: cycles after the tree over which a replanning master compares each
            slave's predicted criterion with the incumbent plan's, every candidate continued by the
            incumbent's own actions (``docs/closed_loop.md``, "The guard's horizon"); 0: over the tree alone.
        range_curvature: κ ≥ 0: count each range's second-order error as noise in the planned information
            (the information scaled by σ_r² / (σ_r² + κ⁴σ⊥⁴ / (2 r²)), σ⊥² the slave's predicted variance
            across the line of sight): a master passing closer than κ times the slave's uncertainty is
            worth less (``docs/planning.md``, "Range curvature"); 0: the Cramér–Rao bound's recursion.
    """

    horizon: Annotated[int, msgspec.Meta(ge=1, le=8)] = 2
    criterion: Criterion = "trace"
    criterion_scale_m2: Annotated[float, msgspec.Meta(gt=0.0, le=1e9)] = 200.0
    window: Window = "feasible"
    penalty: Annotated[float, msgspec.Meta(ge=0.0, le=1e9)] = 10.0
    infeasible_penalty: Annotated[float, msgspec.Meta(ge=0.0, le=1e9)] = 0.0
    keep_r_min: bool = False
    max_leaves: Annotated[int, msgspec.Meta(ge=1, le=100_000_000)] = 250_000
    hold_cycles: Annotated[int, msgspec.Meta(ge=1, le=100)] = 3
    tail_cycles: Annotated[int, msgspec.Meta(ge=0, le=1000)] = 0
    guard: bool = True
    guard_cycles: Annotated[int, msgspec.Meta(ge=0, le=1000)] = GUARD_CYCLES
    range_curvature: Annotated[float, msgspec.Meta(ge=0.0, le=10.0)] = 0.0


def checked(options: FimOptions) -> FimOptions:
    """``options`` validated as a scenario's ``[planner.fim]`` is (built in code, a struct is not).

    Raises:
        BadInput: naming the field, e.g. ``planner.fim.horizon: Expected `int` >= 1``.
    """
    try:
        return msgspec.convert(msgspec.to_builtins(options), FimOptions)
    except msgspec.ValidationError as exc:
        message = str(exc)
        field, _, rest = message.rpartition(" - at `$.")
        if rest:
            raise BadInput(f"{SECTION}.{rest.rstrip('`')}: {field}") from None
        raise BadInput(f"{SECTION}: {message}") from None
