"""CE's information cost under range noise from the link and masters with GPS: each range counts with the
link's σ_r(r) at its length and its master's position variance, as ``fim`` and the bound count them."""

from __future__ import annotations

import numpy as np
import pytest

from channel.acoustic.delivery import delivery_probability
from channel.acoustic.link_noise import channel_budget, range_std_m
from eval.scenario import load_scenario, with_override, with_overrides
from tests.test_fim_link import LINK
from training.cost_information import DELIVERY_STEP_M, information_model
from training.job import training_problem


def test_fixed_noise_keeps_the_delivery_table_and_one_weight() -> None:
    scenario = with_overrides(load_scenario("paper"), LINK[:3])  # the acoustic channel, fixed range noise
    problem, _ = training_problem(scenario)
    model = information_model(problem)
    assert problem.sensing is not None
    probability = delivery_probability(scenario.channel, len(scenario.masters))
    assert probability is not None
    grid_m = np.arange(model.delivery.shape[0]) * DELIVERY_STEP_M
    np.testing.assert_array_equal(model.delivery, probability(grid_m))
    np.testing.assert_array_equal(model.weights_per_m2, np.full(2, 1.0 / scenario.noise.range_std_m**2))


@pytest.mark.parametrize("range_m", [50.0, 400.0, 1000.0])
def test_the_link_sets_each_ranges_share_of_the_information(range_m: float) -> None:
    scenario = with_overrides(load_scenario("paper"), LINK)
    model = information_model(training_problem(scenario)[0])
    fixed = information_model(training_problem(with_overrides(scenario, [("channel.range_noise", {"kind": "fixed"})]))[0])
    k = int(range_m / DELIVERY_STEP_M)
    sigma_m = range_std_m(channel_budget(scenario.channel), range_m)
    expected = fixed.delivery[k] * scenario.noise.range_std_m**2 / sigma_m**2
    assert model.delivery[k] == pytest.approx(expected, rel=1e-12)
    assert model.delivery[k] != pytest.approx(fixed.delivery[k], rel=1e-3)  # the link changes what counts


def test_a_gps_master_weighs_its_ranges_by_the_sum_of_both_variances() -> None:
    scenario = with_override(load_scenario("paper"), "noise.master_gps_std_m", 6.0)
    model = information_model(training_problem(scenario)[0])
    np.testing.assert_allclose(model.weights_per_m2, 1.0 / (scenario.noise.range_std_m**2 + 36.0), rtol=1e-15)
    submerged = with_override(scenario, "masters.0.depth_m", 50.0)  # GPS serves a master at the surface only
    weights = information_model(training_problem(submerged)[0]).weights_per_m2
    np.testing.assert_allclose(weights, [1.0 / scenario.noise.range_std_m**2, 1.0 / (scenario.noise.range_std_m**2 + 36.0)])
