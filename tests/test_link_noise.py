"""Range noise from the link budget: σ of a range from the SNR of its path (the arrival-time Cramér–Rao
bound), the channel that draws it, the filter's own R per range, the bound that reads it, bad input."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest
import simpy
import tomli_w

from agents.cores.factory import build_slave
from agents.estimation.filters import RangeEkf
from channel.acoustic.config import ChannelConfig, ModemConfig, TdmaConfig
from channel.acoustic.link_noise import (
    FilterRangeNoiseConfig,
    LinkBudget,
    RangeNoiseConfig,
    arrival_time_std_s,
    channel_budget,
    filter_budget,
    range_std_array_m,
    range_std_m,
)
from channel.acoustic.model import AcousticChannel
from channel.messages import Delivery, KinematicState, Ping, Transmission
from common.errors import BadInput
from common.seeding import child_rng
from eval.bound import DeliveredRange, channel_pcrlb_position_std_m
from eval.methods import make_method
from eval.metrics import aggregate, run_metrics
from eval.mission import agent_mission, run_inproc
from eval.scenario import Scenario, load_scenario, parse_scenario, to_dict, with_overrides

# A quiet narrowband ranging ping: 100 Hz for 10 ms from a 150 dB source in 75 dB noise (docs/ocean.md).
STUDY_LINK = [
    ("channel.kind", "acoustic"),
    ("channel.modem.source_level_db", 150.0),
    ("channel.modem.noise_level_db", 75.0),
    ("channel.range_noise", {"kind": "snr", "bandwidth_hz": 100.0, "duration_s": 0.01, "floor_m": 0.5}),
]


def _budget(**kw: float) -> LinkBudget:
    base = dict(source_level_db=150.0, noise_level_db=75.0, frequency_khz=12.0, spreading_factor=1.5,
                bandwidth_hz=100.0, duration_s=0.01, implementation_loss_db=0.0, floor_m=0.5,
                sound_speed_mps=1500.0)  # fmt: skip
    base.update(kw)
    return LinkBudget(**base)  # type: ignore[arg-type]


def _by_hand_std_m(range_m: float) -> float:
    """σ_r of ``_budget()`` at ``range_m``, written out from the sonar equation and the CRB."""
    f2 = 12.0**2
    alpha_db_per_km = 0.11 * f2 / (1 + f2) + 44 * f2 / (4100 + f2) + 2.75e-4 * f2 + 0.003
    tl_db = 15.0 * math.log10(range_m) + alpha_db_per_km * range_m / 1000.0
    snr = 10 ** ((150.0 - tl_db - 75.0 - 20.0) / 10.0)  # 10·log10(100 Hz) = 20 dB
    energy = snr * 100.0 * 0.01
    beta_hz = 100.0 / math.sqrt(12.0)
    sigma_tau_s = 1.0 / (2.0 * math.pi * beta_hz * math.sqrt(2.0 * energy))
    return math.sqrt(0.5**2 + (1500.0 * sigma_tau_s) ** 2)


@pytest.mark.parametrize("range_m", [500.0, 3000.0])
def test_sigma_at_two_ranges_by_hand(range_m: float) -> None:
    assert range_std_m(_budget(), range_m) == pytest.approx(_by_hand_std_m(range_m), rel=1e-12)


def test_sigma_grows_with_range_and_is_floored() -> None:
    sigmas = [range_std_m(_budget(), r) for r in (10.0, 500.0, 1500.0, 3000.0, 6000.0)]
    assert sigmas == sorted(sigmas) and sigmas[0] == pytest.approx(0.5, abs=0.01)
    assert 1.0 < sigmas[1] < 2.0 and 5.0 < sigmas[3] < 10.0
    loud = range_std_m(_budget(source_level_db=190.0), 3000.0)
    assert 0.5 < loud < 0.51  # 40 dB more: the CRB term is 100 times smaller, the floor remains
    assert range_std_m(_budget(implementation_loss_db=10.0), 3000.0) > sigmas[3]


def test_the_array_form_is_the_scalar_one_element_by_element() -> None:
    paths = np.array([[10.0, 500.0], [3000.0, 6000.0]])
    got = range_std_array_m(_budget(), paths)
    assert got.shape == (2, 2) and got[1, 0] == range_std_m(_budget(), 3000.0)


def test_arrival_time_bound_scales_as_one_over_root_snr_and_band() -> None:
    base = arrival_time_std_s(10.0, 100.0, 0.01)
    assert arrival_time_std_s(40.0, 100.0, 0.01) == pytest.approx(base / 2.0)
    assert arrival_time_std_s(10.0, 400.0, 0.01) == pytest.approx(base / 8.0)  # β ∝ B and E ∝ B
    assert math.isinf(arrival_time_std_s(0.0, 100.0, 0.01))


@pytest.mark.parametrize("key", ["bandwidth_hz", "duration_s", "sound_speed_mps", "noise_level_db"])
def test_a_budget_refuses_nan_and_nonpositive_values(key: str) -> None:
    with pytest.raises(ValueError, match=key):
        _budget(**{key: math.nan})
    if key != "noise_level_db":
        with pytest.raises(ValueError, match=key):
            _budget(**{key: -1.0})


def test_the_filter_budget_is_the_channels_with_its_own_keys() -> None:
    channel = ChannelConfig(kind="acoustic", range_noise=RangeNoiseConfig(kind="snr", floor_m=1.0))
    truth = channel_budget(channel)
    assert truth.bandwidth_hz == channel.modem.bandwidth_hz and truth.floor_m == 1.0
    assert filter_budget(channel, FilterRangeNoiseConfig()) is None
    same = filter_budget(channel, FilterRangeNoiseConfig(kind="snr"))
    assert same == truth
    quieter = filter_budget(channel, FilterRangeNoiseConfig(kind="snr", noise_level_db=40.0))
    assert quieter is not None and quieter.noise_level_db == 40.0 and quieter.floor_m == 1.0


def _one_ping_tof_s(config: ChannelConfig, seed: int) -> float:
    """The time of flight the acoustic channel measures for one ping from (0, 0) to a receiver at 2 km."""
    channel = AcousticChannel(config, seed)
    env = simpy.Environment()
    got: list[Delivery] = []
    channel.bind(env, lambda _r, d: got.append(d))
    tx = Transmission(Ping("m1", 1, (0.0, 0.0), 0.0), (0.0, 0.0))
    channel.transmit(tx, {"m1": KinematicState(0.0, (0.0, 0.0), (0.0, 0.0)),
                          "s1": KinematicState(0.0, (2000.0, 0.0), (0.0, 0.0))})  # fmt: skip
    env.run()
    assert len(got) == 1
    return got[0].time_of_flight_s


def test_the_channel_mistimes_each_arrival_by_the_links_sigma() -> None:
    modem = ModemConfig(source_level_db=150.0, noise_level_db=75.0, bit_rate_bps=1000.0, packet_bits=100)
    fixed = ChannelConfig(kind="acoustic", modem=modem, tdma=TdmaConfig(enabled=False))
    snr = msgspec.structs.replace(
        fixed, range_noise=RangeNoiseConfig(kind="snr", bandwidth_hz=100.0, duration_s=0.01, floor_m=0.5)
    )
    exact_s = _one_ping_tof_s(fixed, 3)
    assert exact_s == pytest.approx(2000.0 / 1500.0)
    z = float(child_rng(3, "channel", "range-noise", "m1", "s1").standard_normal())
    sigma_m = range_std_m(channel_budget(snr), 2000.0)
    assert _one_ping_tof_s(snr, 3) - exact_s == pytest.approx(z * sigma_m / 1500.0, rel=1e-9)


def _short(scenario: Scenario, steps: int = 40) -> Scenario:
    return msgspec.structs.replace(scenario, mission=msgspec.structs.replace(scenario.mission, steps=steps))


class _Spy(RangeEkf):
    """An EKF that keeps the R it is handed with each range."""

    def update_range(self, range_m, beacon_m, variance_m2, *args, **kw):  # type: ignore[no-untyped-def]
        self.__dict__.setdefault("variances", []).append((float(range_m), float(variance_m2)))
        return super().update_range(range_m, beacon_m, variance_m2, *args, **kw)

    def update_range_floats(self, range_m, beacon_m, variance_m2, *args, **kw):  # type: ignore[no-untyped-def,override]
        self.__dict__.setdefault("variances", []).append((float(range_m), float(variance_m2)))
        return super().update_range_floats(range_m, beacon_m, variance_m2, *args, **kw)


def test_the_slave_hands_its_filter_the_r_of_its_own_model() -> None:
    scenario = with_overrides(
        load_scenario("paper"), [*STUDY_LINK, ("filter.range_noise", {"kind": "snr", "floor_m": 2.0})]
    )
    mission = agent_mission(_short(scenario))
    slave = build_slave(mission, 0, seed=1)
    spy = _Spy(np.asarray(slave.filter.position_m), np.asarray(slave.filter.covariance_m2))
    slave.filter = spy
    assumed = filter_budget(scenario.channel, scenario.filter.range_noise)
    assert assumed is not None and assumed.floor_m == 2.0 and assumed.noise_level_db == 75.0
    ping = Ping("master1", 1, (1000.0, 0.0), 0.0)
    slave.deliver(Delivery(ping, 0.0, 1.0))  # at the node: fused now
    ((range_m, var_m2),) = spy.__dict__["variances"]
    assert var_m2 == pytest.approx(range_std_m(assumed, abs(range_m)) ** 2, rel=1e-12)


def test_the_truth_draws_no_fixed_gaussian_where_the_link_sets_the_noise() -> None:
    scenario = with_overrides(load_scenario("paper"), STUDY_LINK)
    slave = build_slave(agent_mission(_short(scenario)), 0, seed=1)
    assert all(not np.any(v) for v in slave.noise.ranges_m.values())
    fixed = build_slave(agent_mission(_short(load_scenario("paper"))), 0, seed=1)
    assert all(np.std(v) > 1.0 for v in fixed.noise.ranges_m.values())


def _ensemble(overrides: list, seeds: range, steps: int = 40) -> dict:
    scenario = _short(with_overrides(load_scenario("paper"), overrides), steps)
    method = make_method("zigzag", scenario, None)
    runs = []
    for seed in seeds:
        result = run_inproc(scenario, method, seed)
        runs.append(run_metrics(result.records, scenario, True, result.deliveries))
    return aggregate(runs)


LINEAR_ODOMETRY = [("noise.slave_heading_std_rad", 0.05), ("noise.slave_distance_std_m", 3.0)]
"""Odometry noise small enough for the EKF's linearised Q to hold, so R decides its consistency."""


def test_an_ekf_whose_r_follows_the_snr_stays_consistent_and_a_mismatched_one_does_not() -> None:
    truth = [*LINEAR_ODOMETRY, *STUDY_LINK]
    fixed = _ensemble(truth, range(12))
    matched = _ensemble([*truth, ("filter.range_noise", {"kind": "snr"})], range(12))
    optimistic = _ensemble(
        [*truth, ("filter.range_noise", {"kind": "snr", "noise_level_db": 55.0, "floor_m": 0.05})], range(12)
    )
    for name, entry in matched.items():
        low, high = entry["nees_interval"]  # nodes taken as independent: narrower than the truth's spread
        assert 0.8 * low < entry["nees_mean"] < 1.5 * high, (name, entry["nees_mean"], entry["nees_interval"])
        assert entry["rmse_over_channel_bound"] < 1.15, (name, entry["rmse_over_channel_bound"])
        assert optimistic[name]["nees_mean"] > 2.0 * entry["nees_mean"], name
        assert fixed[name]["nees_mean"] < low and fixed[name]["rmse_m"] > 1.3 * entry["rmse_m"], name


def test_the_channel_bound_counts_each_range_with_its_own_variance() -> None:
    true = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    kw: dict = dict(initial_std_m=1.0, distance_std_m=2.0, heading_std_rad=0.05)
    ranges = [DeliveredRange(10.0, 10.0, (500.0, 0.0)), DeliveredRange(20.0, 20.0, (20.0, 400.0))]
    at_8 = channel_pcrlb_position_std_m(true, 10.0, ranges, range_std_m=8.0, **kw)
    own = [r._replace(range_var_m2=64.0) for r in ranges]
    np.testing.assert_array_equal(channel_pcrlb_position_std_m(true, 10.0, own, range_std_m=3.0, **kw), at_8)
    precise = [ranges[0]._replace(range_var_m2=1.0), ranges[1]]
    better = channel_pcrlb_position_std_m(true, 10.0, precise, range_std_m=8.0, **kw)
    assert better[0] < at_8[0] and better[1] < at_8[1]
    # node 1 by hand: J1 = (Q + I)⁻¹ + h hᵀ / σ² with h = x̂ (the master lies on the x axis)
    from agents.models.odometry import OdometryModel

    q = OdometryModel(2.0, 0.05).chord_covariance_m2([10.0, 0.0])
    j1 = np.linalg.inv(q + np.eye(2)) + np.diag([1.0, 0.0])
    assert better[0] == pytest.approx(math.sqrt(np.trace(np.linalg.inv(j1))), rel=1e-9)


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "link.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("table", "key", "value", "field"),
    [
        ("channel", "bandwidth_hz", -100.0, "channel.range_noise.bandwidth_hz"),
        ("channel", "kind", "cramer", "channel.range_noise.kind"),
        ("channel", "floor_m", -1.0, "channel.range_noise.floor_m"),
        ("filter", "duration_s", 0.0, "filter.range_noise.duration_s"),
        ("filter", "kind", "snr-ish", "filter.range_noise.kind"),
        ("noise", "master_gps_std_m", -3.0, "noise.master_gps_std_m"),
    ],
)
def test_bad_link_settings_are_one_line_naming_the_field(
    table: str, key: str, value: object, field: str
) -> None:
    data = to_dict(with_overrides(load_scenario("paper"), [("channel.kind", "acoustic")]))
    if table == "noise":
        data["noise"][key] = value
    else:
        data[table].setdefault("range_noise", {})[key] = value
    with pytest.raises(BadInput) as info:
        parse_scenario(tomli_w.dumps(data), "bad.toml")
    assert "\n" not in str(info.value) and field in str(info.value)


def test_snr_noise_on_the_ideal_channel_is_refused() -> None:
    data = to_dict(load_scenario("paper"))
    data["channel"]["range_noise"] = {"kind": "snr"}
    with pytest.raises(BadInput, match=r"channel\.range_noise\.kind: .*acoustic"):
        parse_scenario(tomli_w.dumps(data), "bad.toml")


@pytest.mark.parametrize("value", [math.nan, -5.0])
def test_a_bad_bandwidth_exits_2_with_one_line(tmp_path: Path, value: float) -> None:
    data = to_dict(with_overrides(load_scenario("paper"), [("channel.kind", "acoustic")]))
    data["channel"]["range_noise"] = {"kind": "snr", "bandwidth_hz": value}
    path = _write(tmp_path, data)
    result = subprocess.run(
        [sys.executable, "-m", "eval.cli", "run", str(path), "--method", "dr", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, check=False, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "channel.range_noise.bandwidth_hz" in lines[0], lines


@pytest.mark.slow
def test_a_link_noise_mission_with_gps_masters_distributed_is_the_inproc_one(tmp_path: Path) -> None:
    from eval.distributed import run_distributed

    overrides = [("mission.steps", 15), ("channel.kind", "acoustic"), *STUDY_LINK[1:],
                 ("filter.range_noise", {"kind": "snr", "noise_level_db": 70.0}),
                 ("noise.master_gps_std_m", 4.0), ("filter.master_uncertainty", True)]  # fmt: skip
    scenario = with_overrides(load_scenario("thermocline"), overrides)
    result = run_distributed(scenario, "zigzag", 3, tmp_path)
    expected = run_inproc(scenario, make_method("zigzag", scenario, None), 3)
    masters = {m.name for m in scenario.masters}
    assert any(r.nav_m != r.true_m for r in expected.records if r.agent in masters)
    assert result.records == expected.records and result.deliveries == expected.deliveries
