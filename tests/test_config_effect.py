"""No silent config: every (condition, key) pair of ``eval.config_effect.RULES``, rejected and accepted."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgspec
import pytest

from common.errors import BadInput
from eval.config_effect import RULES
from eval.scenario import Scenario, load_scenario, parse_scenario, to_dict, to_toml, with_overrides
from tests.conftest import SMALL_SCENARIO, run_cli

TWO = parse_scenario(SMALL_SCENARIO)
ONE = parse_scenario(SMALL_SCENARIO.split('[[masters]]\nname = "m2"')[0])
ACOUSTIC = {"channel.kind": "acoustic"}
CURRENT = "environment.current"
TWO_MASTERS = {"@base": TWO}  # the same key and value on the two-master scenario

# (base, context where the key does nothing, key, value, context where the same value takes effect)
CASES: list[tuple[Scenario, dict[str, Any], str, Any, dict[str, Any]]] = [
    (TWO, {}, "channel.processing_delay_s", 2.0, ACOUSTIC),
    (TWO, {}, "channel.half_duplex", False, ACOUSTIC),
    (TWO, {}, "channel.collisions", False, ACOUSTIC),
    (TWO, {}, "channel.clock_offsets_s", {"m1": 0.001}, ACOUSTIC),
    (TWO, {}, "channel.clock_drift_ppm", {"m1": 5.0}, ACOUSTIC),
    (TWO, {"channel.loss.probability": 0.3}, "channel.loss.model", "bernoulli", ACOUSTIC),
    (TWO, {}, "channel.modem.noise_level_db", 60.0, ACOUSTIC),
    (TWO, {}, "channel.tdma.enabled", False, ACOUSTIC),
    (TWO, {}, "filter.max_lag_cycles", 3, ACOUSTIC),
    (TWO, ACOUSTIC, "channel.loss.probability", 0.2, {**ACOUSTIC, "channel.loss.model": "bernoulli"}),
    (TWO, ACOUSTIC, "channel.loss.half_range_m", 1000.0, {**ACOUSTIC, "channel.loss.model": "range"}),
    (TWO, ACOUSTIC, "channel.loss.width_m", 100.0, {**ACOUSTIC, "channel.loss.model": "range"}),
    (TWO, ACOUSTIC, "channel.loss.fading", "rayleigh", {**ACOUSTIC, "channel.loss.model": "snr"}),
    (TWO, {**ACOUSTIC, "channel.tdma.enabled": False}, "channel.tdma.slot_s", 2.0, ACOUSTIC),
    (TWO, {**ACOUSTIC, "channel.tdma.enabled": False}, "channel.tdma.align", "start", ACOUSTIC),
    (TWO, {**ACOUSTIC, "channel.tdma.enabled": False}, "channel.tdma.offsets_s", [0.0, 5.0], ACOUSTIC),
    (TWO, {**ACOUSTIC, "channel.tdma.offsets_s": [0.0, 5.0]}, "channel.tdma.align", "start", ACOUSTIC),
    (TWO, {**ACOUSTIC, "filter.delay_aware": False}, "filter.max_lag_cycles", 3, ACOUSTIC),
    (TWO, {}, "filter.clock", "offset", ACOUSTIC),
    (TWO, ACOUSTIC, "filter.clock_offset_std_s", 0.001, {**ACOUSTIC, "filter.clock": "offset"}),
    (TWO, ACOUSTIC, "filter.clock_drift_std_ppm", 5.0, {**ACOUSTIC, "filter.clock": "offset-drift"}),
    (TWO, {**ACOUSTIC, "filter.clock": "offset"}, "filter.clock_drift_std_ppm", 5.0,
     {**ACOUSTIC, "filter.clock": "offset-drift"}),
    (TWO, {}, "noise.range_outliers.excess_min_m", 60.0, {"noise.range_outliers.probability": 0.1}),
    (TWO, {}, "noise.range_outliers.excess_max_m", 300.0, {"noise.range_outliers.probability": 0.1}),
    (TWO, {}, "noise.master_distance_std_m", 1.0, {"noise.masters_dead_reckon": True}),
    (TWO, {}, "noise.master_heading_std_rad", 0.2, {"noise.masters_dead_reckon": True}),
    (TWO, {"cost.kind": "information"}, "cost.k", 10.0, {"cost.kind": "paper"}),
    (TWO, {"cost.kind": "information"}, "cost.angle_quality", "sine", {"cost.kind": "paper"}),
    (ONE, {}, "cost.k", 10.0, {**TWO_MASTERS, "cost.kind": "paper"}),
    (ONE, {}, "cost.angle_quality", "sine", {**TWO_MASTERS, "cost.kind": "paper"}),
    (ONE, {}, "mdp.angle_edges_deg", [45.0], TWO_MASTERS),
    (TWO, {"cost.penalty": "linear"}, "cost.exponent_clip", 30.0, {"cost.penalty": "linear", "cost.r_max_m": 2000.0}),
    (TWO, {}, "training.learning_rate", 0.5, {"training.update": "gradient"}),
    (TWO, {}, "training.gradient_steps", 3, {"training.update": "gradient"}),
    (TWO, {}, "training.policy", "factored", {"training.update": "gradient"}),
    (TWO, {"training.update": "gradient"}, "training.smoothing_start", 0.5, {}),
    (TWO, {"training.update": "gradient"}, "training.smoothing_decay", 0.9, {}),
    (TWO, {"training.update": "gradient"}, "training.smoothing_floor", 0.1, {}),
    (TWO, {}, "reports.period_cycles", 2, {**ACOUSTIC, "reports.enabled": True}),
    (TWO, ACOUSTIC, "channel.loss.report_probability", 0.3, {**ACOUSTIC, "reports.enabled": True}),
    (TWO, {}, "planner.fim.guard_cycles", 5, {"reports.enabled": True, "planner.state_from": "reports"}),
    (TWO, {"planner.fim.window": "hard"}, "planner.fim.penalty", 5.0, {"planner.fim.window": "soft"}),
    (TWO, {}, "planner.fim.penalty", 5.0, {"planner.fim.window": "soft"}),  # the default window is "feasible"
    (TWO, {"planner.fim.window": "soft"}, "planner.fim.infeasible_penalty", 5.0, {}),
    (TWO, {}, "planner.fim.guard", False, {"reports.enabled": True, "planner.state_from": "reports"}),
    (TWO, {}, "planner.belief_mean", "planned", {"reports.enabled": True, "planner.state_from": "reports"}),
    (TWO, {}, "planner.ping_credit", False, {"reports.enabled": True, "planner.state_from": "reports"}),
    (TWO, {}, "guidance.lookahead_m", 75.0, {"guidance.mode": "estimate"}),
    (TWO, {}, "guidance.max_turn_rate_rps", 0.2, {"guidance.mode": "estimate"}),
    (TWO, {}, f"{CURRENT}.east_mps", 0.1, {f"{CURRENT}.kind": "constant"}),
    (TWO, {}, f"{CURRENT}.north_mps", 0.1, {f"{CURRENT}.kind": "constant"}),
    (TWO, {}, f"{CURRENT}.amplitude_mps", 0.2, {f"{CURRENT}.kind": "tidal"}),
    (TWO, {}, f"{CURRENT}.period_s", 40000.0, {f"{CURRENT}.kind": "tidal"}),
    (TWO, {}, f"{CURRENT}.direction_deg", 10.0, {f"{CURRENT}.kind": "tidal"}),
    (TWO, {f"{CURRENT}.kind": "constant"}, f"{CURRENT}.amplitude_mps", 0.2, {f"{CURRENT}.kind": "tidal"}),
    (TWO, {f"{CURRENT}.kind": "constant"}, f"{CURRENT}.period_s", 40000.0, {f"{CURRENT}.kind": "tidal"}),
    (TWO, {f"{CURRENT}.kind": "constant"}, f"{CURRENT}.direction_deg", 10.0, {f"{CURRENT}.kind": "tidal"}),
    (TWO, {f"{CURRENT}.kind": "tidal"}, f"{CURRENT}.east_mps", 0.1, {f"{CURRENT}.kind": "constant"}),
    (TWO, {f"{CURRENT}.kind": "tidal"}, f"{CURRENT}.north_mps", 0.1, {f"{CURRENT}.kind": "constant"}),
]


@pytest.mark.parametrize(("base", "inert", "key", "value", "effective"), CASES, ids=[f"{c[2]}|{sorted(c[1])}" for c in CASES])
def test_an_inert_key_is_rejected_and_the_same_key_with_effect_is_not(
    base: Scenario, inert: dict[str, Any], key: str, value: Any, effective: dict[str, Any]
) -> None:
    with pytest.raises(BadInput) as err:
        with_overrides(base, [*inert.items(), (key, value)])
    message = str(err.value)
    assert f": {key}: has no effect " in message and "\n" not in message
    where = effective.get("@base", base)
    overrides = [(k, v) for k, v in effective.items() if k != "@base"]
    assert with_overrides(where, [*overrides, (key, value)]) is not None  # here the key does something


def _unchecked(base: Scenario, overrides: dict[str, Any]) -> Scenario:
    """``base`` with ``overrides`` and no cross-field checks (to ask a rule's condition only)."""
    data = to_dict(base)
    for key, value in overrides.items():
        *parents, last = key.split(".")
        node = data
        for part in parents:
            node = node[part]
        node[last] = value
    return msgspec.convert(data, Scenario)


def test_the_table_covers_every_rule_and_key() -> None:
    covered = {
        (i, listed)
        for base, inert, key, _, _ in CASES
        for i, rule in enumerate(RULES)
        if rule.when(_unchecked(base, inert))
        for listed in rule.keys
        if key == listed or key.startswith(listed + ".")
    }
    assert {(i, k) for i, rule in enumerate(RULES) for k in rule.keys} == covered


def test_defaults_and_every_embedded_scenario_pass(tmp_path: Path) -> None:
    from eval.scenario import EMBEDDED

    for name in EMBEDDED:  # `scenario show` prints every key with its default: it must load again
        text = to_toml(load_scenario(name))
        assert parse_scenario(text, name) == load_scenario(name)
    modem = with_overrides(TWO, [*ACOUSTIC.items(), ("channel.modem.preset", "nm3")])  # the preset fills the rest
    assert parse_scenario(to_toml(modem)) == modem
    with pytest.raises(BadInput, match=r"channel\.modem\.preset: has no effect on the ideal channel"):
        with_overrides(TWO, [("channel.modem.preset", "nm3")])


def test_override_order_does_not_matter() -> None:
    a = with_overrides(TWO, [("channel.loss.model", "bernoulli"), ("channel.kind", "acoustic")])
    b = with_overrides(TWO, [("channel.kind", "acoustic"), ("channel.loss.model", "bernoulli")])
    assert a == b and a.channel.loss.model == "bernoulli"


def test_loss_on_the_ideal_channel_file_exits_2_naming_channel_loss(tmp_path: Path) -> None:
    path = tmp_path / "lossy.toml"
    path.write_text(SMALL_SCENARIO + '\n[channel.loss]\nmodel = "bernoulli"\nprobability = 0.3\n', encoding="utf-8")
    for command in (["scenario", "check", str(path)], ["eval", str(path), "--seeds", "1", "--out", str(tmp_path / "o")]):
        result = run_cli(*command)
        assert result.returncode == 2
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "channel.loss.model: has no effect on the ideal channel" in lines[0], lines
