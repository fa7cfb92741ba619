"""fim's information under range noise from the link and masters with GPS: each range counts p·h hᵀ / σ²
with σ² the channel's σ_r(r)² plus the master's position variance along the line of sight."""

from __future__ import annotations

import numpy as np

from agents.cores.mission import mission_problem
from agents.planning.fim.mission import Mission
from channel.acoustic.link_noise import channel_budget, range_std_m
from eval.mission import agent_mission
from eval.scenario import Scenario, load_scenario, with_overrides

LINK = [
    ("channel.kind", "acoustic"),
    ("channel.modem.source_level_db", 150.0),
    ("channel.modem.noise_level_db", 75.0),
    ("channel.range_noise", {"kind": "snr", "bandwidth_hz": 100.0, "duration_s": 0.01, "floor_m": 0.5}),
]
# (M, n) master positions at one node: near and far from the slaves, so σ_r(r) differs between them
X_M = np.array([[-150.0, 0.0, 900.0], [150.0, 400.0, -1200.0]])
Y_M = np.array([[-100.0, 50.0, 700.0], [-100.0, 200.0, 300.0]])


def _mission(scenario: Scenario) -> Mission:
    return Mission.of(mission_problem(agent_mission(scenario)))


def _by_hand(mission: Mission, node: int, var_m2: np.ndarray, p: np.ndarray | float) -> list[np.ndarray]:
    """p·h hᵀ/σ² of every (master, slave, position), written out from the offsets, (xx, xy, yy)."""
    slaves = mission.slave_nodes_m[:, node]  # (S, 2)
    dx = X_M[:, None, :] - slaves[None, :, 0, None]
    dy = Y_M[:, None, :] - slaves[None, :, 1, None]
    r2 = dx * dx + dy * dy
    w = p / var_m2
    return [w * dx * dx / r2, w * dx * dy / r2, w * dy * dy / r2]


def test_the_fixed_noise_world_keeps_no_link_or_master_term() -> None:
    mission = _mission(load_scenario("paper"))
    assert mission.link_budget is None and mission.master_position_var_m2 is None


def test_each_range_counts_with_the_links_sigma_at_its_range() -> None:
    scenario = with_overrides(load_scenario("paper"), LINK)
    mission = _mission(scenario)
    assert mission.link_budget is not None
    terms, _, _, ranges, _ = mission.sensed(5, X_M, Y_M)
    budget = channel_budget(scenario.channel)
    var_m2 = np.vectorize(lambda r: range_std_m(budget, float(r)) ** 2)(ranges)
    assert var_m2.max() > 4.0 * var_m2.min()  # far and near pings differ, so the test can tell
    flat = _mission(with_overrides(scenario, [("channel.range_noise", {"kind": "fixed"})]))
    _, _, _, _, p_flat = flat.sensed(5, X_M, Y_M)
    expected = _by_hand(mission, 5, var_m2, np.asarray(p_flat))
    for got, want in zip((terms.a, terms.b, terms.c), expected, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-18)


def test_a_gps_master_adds_its_variance_along_the_line_of_sight() -> None:
    gps_std_m = 6.0
    scenario = with_overrides(load_scenario("paper"), [("noise.master_gps_std_m", gps_std_m)])
    mission = _mission(scenario)
    assert mission.master_position_var_m2 is not None
    terms, _, _, _, _ = mission.sensed(5, X_M, Y_M)
    sigma_m = scenario.noise.range_std_m
    expected = _by_hand(mission, 5, np.full((2, 3, 3), sigma_m**2 + gps_std_m**2), 1.0)  # flat: h is horizontal
    for got, want in zip((terms.a, terms.b, terms.c), expected, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-18)
    plain, _, _, _, _ = _mission(load_scenario("paper")).sensed(5, X_M, Y_M)
    assert np.all(terms.a <= plain.a) and np.any(terms.a < plain.a)


def test_fim_plans_differently_when_the_link_sets_the_noise() -> None:
    from agents.cores.mission import mission_plan
    from eval.methods import make_method

    fixed = with_overrides(load_scenario("paper"), [*LINK[:3], ("mission.steps", 30)])
    link = with_overrides(fixed, [LINK[3]])
    plans = [mission_plan(agent_mission(s), make_method("fim", s), 0) for s in (fixed, link)]
    assert plans[0].shape == plans[1].shape and not np.array_equal(plans[0], plans[1])
