"""No silent config: a key set away from its default where it has no effect is an error naming the key.

``RULES`` lists, per condition on the scenario's kinds, the keys that condition makes inert (read from
the code that consumes each key).  A key at its default passes, so ``cenav scenario show`` may print
every key; a table key (``channel.loss``) is checked field by field and the error names the first field
set.  Defaults that a modem preset fills (``channel.modem.*``, ``channel.tdma.slot_s``) are compared
with the preset's values.

Not checked here, because the command line can still make them matter: the keys of one filter kind
(``cenav eval --filters`` runs other kinds), ``planner.*`` (read by the ``fim`` method only) and
``baselines.*`` (read by ``zigzag`` only).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import msgspec

from agents.config import (
    EnvironmentConfig,
    FilterConfig,
    GuidanceConfig,
    MasterConfig,
    NoiseConfig,
    ReportsConfig,
)
from agents.planning.options import PlannerConfig
from channel.acoustic.config import ChannelConfig, ModemConfig
from common.errors import BadInput
from training.config import CostConfig, TrainingConfig


class Scenario(Protocol):
    """The tables of a scenario (``eval.scenario.Scenario``) whose kinds make other keys inert."""

    @property
    def channel(self) -> ChannelConfig: ...
    @property
    def cost(self) -> CostConfig: ...
    @property
    def environment(self) -> EnvironmentConfig: ...
    @property
    def filter(self) -> FilterConfig: ...
    @property
    def guidance(self) -> GuidanceConfig: ...
    @property
    def masters(self) -> list[MasterConfig]: ...
    @property
    def noise(self) -> NoiseConfig: ...
    @property
    def planner(self) -> PlannerConfig: ...
    @property
    def reports(self) -> ReportsConfig: ...
    @property
    def training(self) -> TrainingConfig: ...


@dataclass(frozen=True)
class Inert:
    """Keys that have no effect while ``when`` holds.

    Attributes:
        keys: Dotted keys (a table stands for every field in it).
        when: The condition on the scenario.
        why: Why they do nothing, completing "has no effect ...".
        fix: What to do instead.
    """

    keys: tuple[str, ...]
    when: Callable[[Scenario], bool]
    why: str
    fix: str


def _ideal(s: Scenario) -> bool:
    return s.channel.kind == "ideal"


def _acoustic_loss_not(model: str) -> Callable[[Scenario], bool]:
    return lambda s: s.channel.kind == "acoustic" and s.channel.loss.model != model


def _one_master(s: Scenario) -> bool:
    return len(s.masters) == 1


RULES: tuple[Inert, ...] = (
    Inert(
        ("channel.processing_delay_s", "channel.half_duplex", "channel.collisions", "channel.clock_offsets_s",
         "channel.clock_drift_ppm", "channel.loss", "channel.modem", "channel.tdma", "filter.max_lag_cycles",
         "filter.clock"),
        _ideal,
        "on the ideal channel (channel.kind = 'ideal' delivers every ping at once, never lost)",
        "set channel.kind = 'acoustic' or remove the key",
    ),
    Inert(("channel.loss.probability",), _acoustic_loss_not("bernoulli"), "unless channel.loss.model = 'bernoulli'",
          "set that model or remove the key"),
    Inert(("channel.loss.half_range_m", "channel.loss.width_m"), _acoustic_loss_not("range"),
          "unless channel.loss.model = 'range'", "set that model or remove the key"),
    Inert(("channel.loss.fading",), _acoustic_loss_not("snr"), "unless channel.loss.model = 'snr'",
          "set that model or remove the key"),
    Inert(("channel.tdma.slot_s", "channel.tdma.align", "channel.tdma.offsets_s"),
          lambda s: s.channel.kind == "acoustic" and not s.channel.tdma.enabled,
          "with channel.tdma.enabled = false", "enable TDMA or remove the key"),
    Inert(("channel.tdma.align",), lambda s: s.channel.kind == "acoustic" and bool(s.channel.tdma.offsets_s),
          "when channel.tdma.offsets_s places the slots", "remove one of the two"),
    Inert(("filter.max_lag_cycles",), lambda s: not s.filter.delay_aware,
          "with filter.delay_aware = false (the naive filter re-filters nothing)",
          "set filter.delay_aware = true or remove the key"),
    Inert(("filter.clock_offset_std_s", "filter.clock_drift_std_ppm"), lambda s: s.filter.clock == "none",
          "with filter.clock = 'none' (the filter has no clock states)",
          "set filter.clock = 'offset' or 'offset-drift', or remove the key"),
    Inert(("filter.clock_drift_std_ppm",), lambda s: s.filter.clock == "offset",
          "with filter.clock = 'offset' (no drift state)", "set filter.clock = 'offset-drift' or remove the key"),
    Inert(("noise.range_outliers.excess_min_m", "noise.range_outliers.excess_max_m"),
          lambda s: s.noise.range_outliers.probability == 0.0,
          "with noise.range_outliers.probability = 0", "set a probability or remove the key"),
    Inert(("noise.master_distance_std_m", "noise.master_heading_std_rad"), lambda s: not s.noise.masters_dead_reckon,
          "with noise.masters_dead_reckon = false (the masters broadcast their true position)",
          "set noise.masters_dead_reckon = true or remove the key"),
    Inert(("cost.k", "cost.angle_quality"), lambda s: s.cost.kind == "information",
          "with cost.kind = 'information' (the information cost replaces the angle cost)",
          "set cost.kind = 'paper' or remove the key"),
    Inert(("cost.k", "cost.angle_quality", "mdp.angle_edges_deg"), _one_master,
          "with one master (no pair of masters: no angle cost and no angle in the state)",
          "add a master or remove the key"),
    Inert(("cost.exponent_clip",), lambda s: s.cost.linear_penalty and not math.isfinite(s.cost.r_max_m),
          "with the linear distance penalty and no cost.r_max_m", "remove the key"),
    Inert(("training.learning_rate", "training.gradient_steps", "training.policy"),
          lambda s: s.training.update == "counting",
          "under training.update = 'counting' (eq. 25; the factored policy trains only by gradient)",
          "set training.update = 'gradient' or remove the key"),
    Inert(("training.smoothing_start", "training.smoothing_decay", "training.smoothing_floor"),
          lambda s: s.training.update == "gradient", "under training.update = 'gradient' (Adam steps, no μ₁)",
          "set training.update = 'counting' or remove the key"),
    Inert(("reports.period_cycles", "channel.loss.report_probability"), lambda s: not s.reports.enabled,
          "with reports.enabled = false", "enable the reports or remove the key"),
    Inert(("planner.fim.guard", "planner.fim.guard_cycles", "planner.belief_mean", "planner.ping_credit"),
          lambda s: s.planner.state_from == "planned",
          "with planner.state_from = 'planned' (only a master replanning from reports guards its choice)",
          "set planner.state_from = 'reports' or remove the key"),
    Inert(("planner.fim.penalty",), lambda s: s.planner.fim.window != "soft",
          "with planner.fim.window = 'hard' or 'feasible' (the window is kept first, not weighed)",
          "set planner.fim.window = 'soft' or remove the key"),
    Inert(("planner.fim.infeasible_penalty",), lambda s: s.planner.fim.window != "feasible",
          "unless planner.fim.window = 'feasible' (the penalty of a decision where no plan keeps the window)",
          "set planner.fim.window = 'feasible' or remove the key"),
    Inert(("guidance.lookahead_m", "guidance.max_turn_rate_rps"), lambda s: s.guidance.mode == "plan",
          "with guidance.mode = 'plan' (the slaves move on their planned paths)",
          "set guidance.mode = 'estimate' or remove the key"),
    Inert(("environment.current.east_mps", "environment.current.north_mps", "environment.current.amplitude_mps",
           "environment.current.period_s", "environment.current.direction_deg"),
          lambda s: s.environment.current.kind == "none", "with environment.current.kind = 'none'",
          "set a current kind or remove the key"),
    Inert(("environment.current.amplitude_mps", "environment.current.period_s", "environment.current.direction_deg"),
          lambda s: s.environment.current.kind == "constant", "with environment.current.kind = 'constant'",
          "use east_mps / north_mps or set kind = 'tidal'"),
    Inert(("environment.current.east_mps", "environment.current.north_mps"),
          lambda s: s.environment.current.kind == "tidal", "with environment.current.kind = 'tidal'",
          "use amplitude_mps / direction_deg or set kind = 'constant'"),
)


def _get(obj: Any, parts: list[str]) -> Any:
    for part in parts:
        obj = getattr(obj, part)
    return obj


def _default(scenario: Scenario, parts: list[str]) -> Any:
    """The default of a key where it sits: its table's field default (modem keys: the preset's values)."""
    parent = _get(scenario, parts[:-1])
    if isinstance(parent, ChannelConfig):  # the TDMA slot left out takes the preset's
        preset = "none" if parts[-1] == "modem" else parent.modem.preset  # the whole modem table: vs no preset
        base: Any = ChannelConfig(modem=ModemConfig(preset=preset))
    elif isinstance(parent, ModemConfig):
        base = ModemConfig(preset=parent.preset) if parts[-1] != "preset" else ModemConfig()
    elif parts[:-1] == ["channel", "tdma"]:
        base = ChannelConfig(modem=ModemConfig(preset=scenario.channel.modem.preset)).tdma
    else:
        base = type(parent)()
    return getattr(base, parts[-1])


def _same(a: Any, b: Any) -> bool:
    return bool(msgspec.json.encode(a) == msgspec.json.encode(b))  # NaN == NaN (both null); 1 == 1.0


def first_set(scenario: Scenario, key: str) -> str | None:
    """``key`` if it is away from its default (the first such field of a table), else None."""
    parts = key.split(".")
    value = _get(scenario, parts)
    if _same(value, _default(scenario, parts)):
        return None
    if isinstance(value, msgspec.Struct):
        for field in value.__struct_fields__:
            found = first_set(scenario, f"{key}.{field}")
            if found:
                return found
    return key


def check_effect(scenario: Scenario) -> None:
    """Raise ``BadInput`` for the first key set away from its default that has no effect here."""
    for rule in RULES:
        table = rule.keys[0].partition(".")[0]
        if not hasattr(scenario, table) or not rule.when(scenario):  # a table this schema lacks: nothing to check
            continue
        for key in rule.keys:
            found = first_set(scenario, key)
            if found:
                raise BadInput(f"{found}: has no effect {rule.why}; {rule.fix}")
