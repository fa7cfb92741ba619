"""Masters that are not perfectly navigated: GPS at the surface, dead reckoning submerged, the covariance in
every ping, the slave's R inflated by it along the line of sight, and the bound that counts it."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from agents.cores.factory import build_master, build_slave
from agents.estimation.filters import RangeEkf
from agents.models.kinematics import odometry_covariance_terms_m2
from agents.models.odometry import OdometryModel
from channel.messages import Delivery, Ping
from common.seeding import child_rng
from eval.methods import make_method
from eval.metrics import aggregate, master_error_m2, range_variance_m2, run_metrics
from eval.mission import agent_mission, run_inproc
from eval.scenario import Scenario, load_scenario, with_overrides


class FlatPing(msgspec.Struct, frozen=True, tag="ping"):
    sender: str
    cycle: int
    position_m: tuple[float, float]
    transmit_time_s: float


def _short(scenario: Scenario, steps: int = 40) -> Scenario:
    return msgspec.structs.replace(scenario, mission=msgspec.structs.replace(scenario.mission, steps=steps))


def test_a_ping_without_covariance_encodes_as_before() -> None:
    enc = msgspec.msgpack.encode
    assert enc(Ping("m1", 2, (1.0, 2.0), 20.0)) == enc(FlatPing("m1", 2, (1.0, 2.0), 20.0))
    noisy = Ping("m1", 2, (1.0, 2.0), 20.0, covariance_m2=(9.0, 0.0, 0.0, 9.0))
    assert msgspec.msgpack.decode(enc(noisy), type=Ping) == noisy


def _master(overrides: list, index: int = 0, seed: int = 4):
    scenario = _short(with_overrides(load_scenario("paper"), overrides), 10)
    mission = agent_mission(scenario)
    plan = np.zeros((scenario.mission.steps, len(scenario.masters)), dtype=np.int64)
    return scenario, build_master(mission, index, plan=plan, seed=seed)


def test_a_surface_master_with_gps_broadcasts_its_fix_and_sigma_squared() -> None:
    _, core = _master([("noise.master_gps_std_m", 3.0)])
    noise = child_rng(4, "master", "master1", "gps").normal(0.0, 3.0, size=(11, 2))
    for cycle in range(1, 6):
        out = core.tick(cycle * core.dt_s, cycle)
        (record,) = out.records
        np.testing.assert_allclose(np.subtract(record.nav_m, record.true_m), noise[cycle], rtol=0, atol=1e-9)
        (tx,) = out.transmissions
        assert tx.ping.covariance_m2 == (9.0, 0.0, 0.0, 9.0)
        offset = np.subtract(tx.ping.position_m, tx.true_position_m)
        np.testing.assert_allclose(offset, noise[cycle], rtol=0, atol=1e-9)


def test_a_submerged_master_dead_reckons_and_broadcasts_its_growing_covariance() -> None:
    overrides = [
        ("noise.master_gps_std_m", 3.0),
        ("noise.masters_dead_reckon", True),
        ("masters.0.depth_m", 50.0),
    ]
    scenario, core = _master(overrides)
    n = scenario.noise
    odo = core.navigation.odometry_noise
    assert core.navigation.gps_noise_m is None and core.navigation.dead_reckon
    expected = np.zeros(4)
    last_true = np.array(core.true_state().position_m)
    previous = 0.0
    for cycle in range(1, 6):
        out = core.tick(cycle * core.dt_s, cycle)
        true = np.array(out.records[0].true_m)
        chord = true - last_true  # no current: the chord through the water is the true one
        d_hat = math.hypot(*chord) + odo[cycle - 1][0]
        psi_hat = math.atan2(chord[1], chord[0]) + odo[cycle - 1][1]
        expected += odometry_covariance_terms_m2(
            d_hat, psi_hat, n.master_distance_std_m, n.master_heading_std_rad
        )
        cov = out.transmissions[0].ping.covariance_m2
        np.testing.assert_allclose(cov, expected, rtol=1e-12)
        assert cov[0] + cov[3] > previous
        previous, last_true = cov[0] + cov[3], true


def test_a_master_that_knows_where_it_is_sends_no_covariance() -> None:
    _, core = _master([])
    out = core.tick(core.dt_s, 1)
    assert out.transmissions[0].ping.covariance_m2 == (0.0, 0.0, 0.0, 0.0)
    assert out.records[0].nav_m == out.records[0].true_m


class _Spy(RangeEkf):
    """An EKF that keeps the R it is handed with each range."""

    def update_range(self, range_m, beacon_m, variance_m2, *args, **kw):  # type: ignore[no-untyped-def]
        self.__dict__.setdefault("variances", []).append(float(variance_m2))
        return super().update_range(range_m, beacon_m, variance_m2, *args, **kw)

    def update_range_floats(self, range_m, beacon_m, variance_m2, *args, **kw):  # type: ignore[no-untyped-def,override]
        self.__dict__.setdefault("variances", []).append(float(variance_m2))
        return super().update_range_floats(range_m, beacon_m, variance_m2, *args, **kw)


@pytest.mark.parametrize("inflate", [True, False])
def test_the_slave_inflates_r_by_the_masters_covariance_along_the_line_of_sight(inflate: bool) -> None:
    scenario = _short(with_overrides(load_scenario("paper"), [("filter.master_uncertainty", inflate)]))
    slave = build_slave(agent_mission(scenario), 0, seed=1)
    spy = _Spy(np.asarray(slave.filter.position_m), np.asarray(slave.filter.covariance_m2))
    slave.filter = spy
    x0 = np.asarray(spy.position_m, dtype=float)
    beacon = (float(x0[0]) + 300.0, float(x0[1]) - 400.0)
    ping = Ping("master1", 1, beacon, 0.0, covariance_m2=(9.0, 1.0, 1.0, 4.0))
    delivery = Delivery(ping, 0.0, 500.0 / 1500.0)
    measured = slave.measured_range_m(delivery)
    slave.deliver(delivery)
    dx, dy = -300.0, 400.0  # from the master to the slave's estimate
    along = (9.0 * dx * dx + 2.0 * 1.0 * dx * dy + 4.0 * dy * dy) / max(measured**2, 500.0**2)
    expected = scenario.noise.range_std_m**2 + (along if inflate else 0.0)
    assert spy.__dict__["variances"] == [pytest.approx(expected, rel=1e-12)]


def test_the_bound_adds_the_masters_covariance_along_the_line_of_sight() -> None:
    p = np.array([[[0.0, 0.0], [0.0, 0.0]], [[9.0, 1.0], [1.0, 4.0]]])
    var = range_variance_m2(None, p, 1, (300.0, -400.0), 120.0, 8.0)
    slant2 = 300.0**2 + 400.0**2 + 120.0**2
    assert var == pytest.approx(64.0 + (9 * 300**2 - 2 * 300 * 400 + 4 * 400**2) / slant2, rel=1e-12)
    assert math.isnan(range_variance_m2(None, None, 1, (300.0, -400.0), 0.0, 8.0))


def test_the_bounds_master_covariance_is_gps_or_the_sum_of_the_dead_reckoning_steps() -> None:
    scenario = _short(with_overrides(load_scenario("paper"), [("noise.master_gps_std_m", 5.0)]), 10)
    result = run_inproc(scenario, make_method("zigzag", scenario, None), 2)
    rows = sorted((r for r in result.records if r.agent == "master1"), key=lambda r: r.cycle)
    gps = master_error_m2("master1", rows, scenario)
    assert gps is not None and np.all(gps == np.eye(2) * 25.0)
    dr = with_overrides(scenario, [("noise.master_gps_std_m", 0.0), ("noise.masters_dead_reckon", True)])
    cov = master_error_m2("master1", rows, dr)
    assert cov is not None
    model = OdometryModel(dr.noise.master_distance_std_m, dr.noise.master_heading_std_rad)
    chords = np.diff([r.true_m for r in rows], axis=0)
    np.testing.assert_allclose(cov[3], sum(model.chord_covariance_m2(c) for c in chords[:3]), rtol=1e-12)
    assert (
        master_error_m2("master1", rows, with_overrides(dr, [("noise.masters_dead_reckon", False)])) is None
    )


def _ensemble(overrides: list) -> dict:
    scenario = _short(with_overrides(load_scenario("paper"), overrides))
    method = make_method("zigzag", scenario, None)
    runs = []
    for seed in range(10):
        result = run_inproc(scenario, method, seed)
        runs.append(run_metrics(result.records, scenario, True, result.deliveries))
    return aggregate(runs)


def test_inflating_r_by_a_10_m_gps_keeps_the_filter_honest() -> None:
    base = [("noise.slave_heading_std_rad", 0.05), ("noise.slave_distance_std_m", 3.0),
            ("noise.range_std_m", 2.0), ("noise.master_gps_std_m", 10.0)]  # fmt: skip
    naive = _ensemble(base)
    inflated = _ensemble([*base, ("filter.master_uncertainty", True)])
    for name, entry in inflated.items():
        low, high = entry["nees_interval"]
        assert naive[name]["nees_mean"] > 2.0 * high, (name, naive[name]["nees_mean"])
        assert 0.8 * low < entry["nees_mean"] < 1.5 * high, (name, entry["nees_mean"])
        assert entry["rmse_m"] <= naive[name]["rmse_m"] * 1.02, name
        assert entry["channel_pcrlb_rmse_m"] > 0.0
