"""The 3-D ocean: depths, slant ranges in the channels and the filters, the depth sensor, sound-speed
mismatch; and a world whose depths are all 0 is the flat one, bit for bit."""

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
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.config import FilterConfig, NoiseConfig
from agents.cores.factory import build_slave, make_filter, slave_noise
from agents.estimation.filters import RangeEkf, ekf_range_update
from channel.acoustic.ideal import IdealChannel
from channel.acoustic.physics import moving_receiver_travel_time_s, slant_distance_m
from channel.acoustic.sound_speed import SoundSpeedProfile
from channel.messages import Delivery, KinematicState, Ping, Transmission
from common.errors import BadInput
from eval.methods import make_method
from eval.metrics import run_metrics
from eval.mission import agent_mission, run_inproc
from eval.scenario import load_scenario, parse_scenario, to_dict, with_overrides

THERMOCLINE = {"kind": "profile", "depths_m": [0.0, 50.0, 150.0, 500.0], "speeds_mps": [1520.0, 1518.0, 1490.0, 1495.0]}  # fmt: skip


def submerged(depth_m: float = 300.0, **extra: object) -> list[tuple[str, object]]:
    """Overrides putting every slave of the paper scenario at ``depth_m``."""
    return [(f"slaves.{i}.depth_m", depth_m) for i in range(3)] + list(extra.items())


class FlatPing(msgspec.Struct, frozen=True, tag="ping"):
    sender: str
    cycle: int
    position_m: tuple[float, float]
    transmit_time_s: float


class FlatState(msgspec.Struct, frozen=True):
    time_s: float
    position_m: tuple[float, float]
    velocity_mps: tuple[float, float]


def test_surface_messages_encode_as_flat_ones() -> None:
    enc = msgspec.msgpack.encode
    ping = Ping("master1", 3, (1.5, -2.0), 30.25)
    assert enc(ping) == enc(FlatPing("master1", 3, (1.5, -2.0), 30.25))
    assert enc(KinematicState(1.0, (2.0, 3.0), (0.5, 0.25))) == enc(FlatState(1.0, (2.0, 3.0), (0.5, 0.25)))
    deep = Ping("master1", 3, (1.5, -2.0), 30.25, depth_m=120.0)
    assert enc(deep) != enc(ping)
    assert msgspec.msgpack.decode(enc(deep), type=Ping) == deep


def _ideal_delivery(channel: IdealChannel, tx_depth_m: float, rx_depth_m: float) -> Delivery:
    env, got = simpy.Environment(), []
    channel.bind(env, lambda receiver, delivery: got.append(delivery))
    ping = Ping("master1", 1, (0.0, 0.0), 0.0, depth_m=tx_depth_m)
    states = {"master1": KinematicState(0.0, (0.0, 0.0), (0.0, 0.0), tx_depth_m),
              "slave1": KinematicState(0.0, (300.0, 400.0), (0.0, 0.0), rx_depth_m)}  # fmt: skip
    channel.transmit(Transmission(ping, (0.0, 0.0), tx_depth_m), states)
    env.run()
    return got[0]


def test_ideal_channel_times_the_slant_path() -> None:
    delivery = _ideal_delivery(IdealChannel(1500.0), 0.0, 300.0)
    assert delivery.time_of_flight_s == pytest.approx(
        math.sqrt(300.0**2 + 400.0**2 + 300.0**2) / 1500.0, rel=1e-15
    )
    flat = _ideal_delivery(IdealChannel(1500.0), 0.0, 0.0)
    assert flat.time_of_flight_s == 500.0 / 1500.0


def test_ideal_channel_uses_the_harmonic_mean_speed_of_the_ray() -> None:
    profile = SoundSpeedProfile(tuple(THERMOCLINE["depths_m"]), tuple(THERMOCLINE["speeds_mps"]))
    delivery = _ideal_delivery(IdealChannel(1500.0, profile), 10.0, 350.0)
    z = np.linspace(10.0, 350.0, 400_001)
    slowness = 1.0 / np.interp(z, THERMOCLINE["depths_m"], THERMOCLINE["speeds_mps"])
    travel_per_metre_depth = float(np.sum(0.5 * (slowness[1:] + slowness[:-1]) * np.diff(z))) / 340.0
    slant_m = math.sqrt(500.0**2 + 340.0**2)
    assert delivery.time_of_flight_s == pytest.approx(slant_m * travel_per_metre_depth, rel=1e-9)


def test_moving_receiver_travel_time_in_three_dimensions() -> None:
    src, rx, v, c, dz = (10.0, -20.0), (600.0, 250.0), (2.0, -1.5), 1500.0, -280.0
    tau = moving_receiver_travel_time_s(src, rx, v, c, dz)
    reached = (rx[0] + v[0] * tau - src[0], rx[1] + v[1] * tau - src[1], dz)
    assert math.sqrt(sum(d * d for d in reached)) == pytest.approx(c * tau, rel=1e-13)
    assert moving_receiver_travel_time_s(src, rx, v, c, 0.0) == moving_receiver_travel_time_s(src, rx, v, c)
    assert slant_distance_m(src, rx, 0.0) == math.hypot(rx[0] - src[0], rx[1] - src[1])


def test_slant_ekf_update_matches_filterpy() -> None:
    from filterpy.kalman import ExtendedKalmanFilter

    x, p, beacon, dz, z, r = (120.0, -40.0), (400.0, 30.0, 30.0, 250.0), (-200.0, 300.0), 275.0, 560.0, 64.0

    def slant(v: np.ndarray) -> float:
        return math.sqrt((v[0] - beacon[0]) ** 2 + (v[1] - beacon[1]) ** 2 + dz * dz)

    oracle = ExtendedKalmanFilter(dim_x=2, dim_z=1)
    oracle.x = np.array([[x[0]], [x[1]]])
    oracle.P = np.array([[p[0], p[1]], [p[2], p[3]]])
    oracle.R = np.array([[r]])
    oracle.update(
        np.array([[z]]),
        HJacobian=lambda v: np.array(
            [[(v[0, 0] - beacon[0]) / slant(v[:, 0]), (v[1, 0] - beacon[1]) / slant(v[:, 0])]]
        ),
        Hx=lambda v: np.array([[slant(v[:, 0])]]),
    )
    x_new, p_new = ekf_range_update(x, p, z, beacon, r, dz)
    np.testing.assert_allclose(x_new, oracle.x[:, 0], rtol=1e-12)
    np.testing.assert_allclose(np.reshape(p_new, (2, 2)), oracle.P, rtol=1e-10)
    ekf = RangeEkf(np.array(x), np.reshape(p, (2, 2)))
    ekf.update_range_floats(z, beacon, r, dz)
    assert ekf.state_floats() == (x_new, p_new)


BEACONS = [(-400.0, -300.0), (500.0, -200.0), (100.0, -500.0)]  # all to the south: no bias cancels
TRUTH = np.array([80.0, 40.0])
DZ_M = 320.0


def _fed(kind: str, depth_offset_m: float) -> np.ndarray:
    """Position after 30 rounds of exact slant ranges from three beacons (each 320 m above the slave)."""
    config = FilterConfig(kind=kind, particles=4000)
    filt = make_filter(config, TRUTH + np.array([40.0, -30.0]), np.eye(2) * 50.0**2, np.random.default_rng(5))
    for _ in range(30):
        filt.predict(np.zeros(2), np.eye(2) * 0.5)
        for b in BEACONS:
            z = math.sqrt(float(np.sum((TRUTH - np.array(b)) ** 2)) + DZ_M**2)
            if depth_offset_m == 0.0:
                filt.update_range(z, np.array(b), 4.0)
            else:
                filt.update_range(z, np.array(b), 4.0, depth_offset_m=depth_offset_m)
    return np.asarray(filt.position_m, dtype=float)


def _horizontal_fix_m() -> np.ndarray:
    """Least-squares fix of the slant ranges taken as horizontal (scipy: an independent oracle)."""
    from scipy.optimize import least_squares

    ranges = [math.sqrt(float(np.sum((TRUTH - np.array(b)) ** 2)) + DZ_M**2) for b in BEACONS]
    return np.asarray(least_squares(
        lambda x: [math.hypot(x[0] - b[0], x[1] - b[1]) - z for b, z in zip(BEACONS, ranges, strict=True)],
        TRUTH + np.array([40.0, -30.0]),
    ).x)  # fmt: skip


@pytest.mark.parametrize("kind", ["ekf", "ukf", "pf", "gsf"])
def test_every_filter_localises_from_slant_ranges(kind: str) -> None:
    assert float(np.linalg.norm(_fed(kind, DZ_M) - TRUTH)) < 3.0
    # the same ranges taken as horizontal: the circles are too large and the fix moves away from the
    # beacons, to where the horizontal model fits them (over 100 m off here)
    wrong = _fed(kind, 0.0)
    oracle = _horizontal_fix_m()
    assert float(np.linalg.norm(oracle - TRUTH)) > 100.0
    assert float(np.linalg.norm(wrong - TRUTH)) > 40.0
    if kind != "pf":  # the particles start around the truth and reach only so far
        assert float(np.linalg.norm(wrong - oracle)) < 5.0


def _run(overrides: list[tuple[str, object]], method: str = "zigzag", seed: int = 1, name: str = "paper"):
    scenario = with_overrides(load_scenario(name), overrides) if overrides else load_scenario(name)
    return scenario, run_inproc(scenario, make_method(method, scenario, None), seed)


@pytest.mark.parametrize("channel", ["ideal", "acoustic"])
def test_a_flat_world_written_out_is_the_flat_world(channel: str) -> None:
    one_speed = {"kind": "profile", "depths_m": [0.0, 400.0], "speeds_mps": [1500.0, 1500.0]}
    explicit = [("channel.kind", channel), ("slaves.0.depth_m", 0.0), ("masters.1.depth_m", 0.0),
                ("environment.sound_speed", one_speed), ("noise.depth_std_m", 0.5)]  # fmt: skip
    _, flat = _run([("channel.kind", channel)])
    _, written = _run(explicit)
    assert written.records == flat.records
    assert written.deliveries == flat.deliveries


def test_depth_noise_is_drawn_apart_from_the_other_noise() -> None:
    noise = NoiseConfig(depth_std_m=0.2)
    surface = slave_noise(7, "slave1", ["master1", "master2"], 50, noise)
    deep = slave_noise(7, "slave1", ["master1", "master2"], 50, noise, submerged=True)
    assert surface.depths_m is None and deep.depths_m is not None
    np.testing.assert_array_equal(surface.odometry, deep.odometry)
    for m in ("master1", "master2"):
        np.testing.assert_array_equal(surface.ranges_m[m], deep.ranges_m[m])
        assert 0.1 < float(np.std(deep.depths_m[m])) < 0.3


def test_submerged_slaves_navigate_with_slant_ranges_and_not_without() -> None:
    scenario, slant = _run(submerged())
    _, horizontal = _run(submerged(**{"filter.slant": False}))
    with_slant = run_metrics(slant.records, scenario, True, slant.deliveries)
    without = run_metrics(horizontal.records, scenario, True, horizontal.deliveries)
    for name in ("slave1", "slave2", "slave3"):
        assert with_slant[name]["avg_error_m"] < 25.0
        assert without[name]["avg_error_m"] > 2.0 * with_slant[name]["avg_error_m"]


def test_masters_send_their_depth_and_the_channel_uses_it() -> None:
    overrides = [("masters.0.depth_m", 300.0), ("masters.1.depth_m", 300.0), *submerged(300.0)]
    scenario, deep = _run(overrides)
    _, flat = _run([])
    # every vehicle at 300 m: the geometry is the flat one, only the depth readings' noise differs
    errors_deep = run_metrics(deep.records, scenario, True, deep.deliveries)
    errors_flat = run_metrics(flat.records, load_scenario("paper"), True, flat.deliveries)
    for name in ("slave1", "slave2", "slave3"):
        assert errors_deep[name]["avg_error_m"] == pytest.approx(errors_flat[name]["avg_error_m"], rel=0.05)


def _measured(overrides: list[tuple[str, object]], tof_s: float) -> float:
    scenario = with_overrides(load_scenario("paper"), [*submerged(300.0), *overrides])
    slave = build_slave(agent_mission(scenario), 0, seed=0, draw_noise=False)
    ping = Ping("master1", 1, (0.0, 0.0), 10.0, depth_m=0.0)
    return slave.measured_range_m(Delivery(ping, 10.0 + tof_s, tof_s))


def test_the_slave_turns_time_into_range_with_the_speed_it_assumes() -> None:
    profile = SoundSpeedProfile(tuple(THERMOCLINE["depths_m"]), tuple(THERMOCLINE["speeds_mps"]))
    water = [("environment.sound_speed", THERMOCLINE)]
    true_mean = profile.harmonic_mean_mps(0.0, 300.0)
    assert _measured(water, 0.4) == pytest.approx(true_mean * 0.4, rel=1e-15)  # knows the water
    assumed = _measured([*water, ("filter.assumed_sound_speed_mps", 1500.0)], 0.4)
    assert assumed == 1500.0 * 0.4  # a constant-speed slave in a thermocline: biased by (1500 / c̄ − 1)·r
    other = {"kind": "profile", "depths_m": [0.0, 1000.0], "speeds_mps": [1530.0, 1470.0]}
    guess = SoundSpeedProfile((0.0, 1000.0), (1530.0, 1470.0)).harmonic_mean_mps(0.0, 300.0)
    assert _measured([*water, ("filter.assumed_sound_speed", other)], 0.4) == pytest.approx(
        guess * 0.4, rel=1e-15
    )


def _paper_with(path: str, value: object) -> str:
    data = to_dict(load_scenario("paper"))
    node = data
    *parents, last = path.split(".")
    for part in parents:
        node = node[int(part)] if part.isdigit() else node[part]
    node[last] = value
    return tomli_w.dumps(data)


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        ("slaves.1.depth_m", -5.0, "slaves[1].depth_m"),
        ("masters.0.depth_m", float("nan"), "masters[0].depth_m"),
        ("noise.depth_std_m", -0.1, "noise.depth_std_m"),
    ],
)
def test_bad_depths_are_one_line_naming_the_field(path: str, value: object, field: str) -> None:
    with pytest.raises(BadInput) as info:
        parse_scenario(_paper_with(path, value), "bad.toml")
    assert "\n" not in str(info.value) and field in str(info.value)


def test_a_depth_below_the_sea_floor_is_refused_with_exit_2(tmp_path: Path) -> None:
    data = to_dict(load_scenario("paper"))
    data["environment"]["sea_floor_m"] = 250.0
    data["slaves"][2]["depth_m"] = 300.0
    path = tmp_path / "deep.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    with pytest.raises(BadInput, match=r"slaves\[2\]\.depth_m: .*sea floor"):
        parse_scenario(path.read_text(encoding="utf-8"))
    result = subprocess.run(
        [sys.executable, "-m", "eval.cli", "run", str(path), "--method", "dr", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, check=False, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "slaves[2].depth_m" in lines[0]


def test_slant_range_information_is_the_horizontal_share_of_the_flat_one() -> None:
    from agents.estimation import information as info

    slave, master = np.array([[120.0, -40.0], [10.0, 500.0]]), np.array([-200.0, 300.0])
    dz = np.array([275.0, -150.0])
    flat = info.range_information(slave, master, 8.0)
    slant = info.range_information(slave, master, 8.0, 1.0, dz)
    horizontal2 = np.sum((slave - master) ** 2, axis=1)
    share = horizontal2 / (horizontal2 + dz**2)
    for a, b in zip(slant, flat, strict=True):
        np.testing.assert_allclose(a, share * b, rtol=1e-13)
    zero = info.range_information(slave, master, 8.0, 1.0, np.zeros(2))
    assert all(np.array_equal(a, b) for a, b in zip(zero, flat, strict=True))


def test_the_bound_with_depths() -> None:
    from eval.bound import pcrlb_position_std_m

    nodes = 40
    true = np.column_stack([np.linspace(0.0, 1200.0, nodes + 1), np.linspace(0.0, 600.0, nodes + 1)])
    beacons = [
        [np.array([-150.0 + 10 * k, -100.0]), np.array([150.0 + 10 * k, -100.0])] for k in range(nodes)
    ]
    args = {"initial_std_m": 1.0, "distance_std_m": 15.0, "heading_std_rad": 0.5, "range_std_m": 8.0}
    flat = pcrlb_position_std_m(true, beacons, **args)
    zeros = pcrlb_position_std_m(true, beacons, depth_offsets_m=[[0.0, 0.0]] * nodes, **args)
    assert np.array_equal(flat, zeros)
    deep = pcrlb_position_std_m(true, beacons, depth_offsets_m=[[300.0, 300.0]] * nodes, **args)
    assert np.all(deep >= flat) and deep[0] > 1.3 * flat[0]  # near the masters the slant costs most
    # one node by hand: J₁ = (Q₀ + J₀⁻¹)⁻¹ + Σ (d dᵀ) / (σ² (‖d‖² + dz²))
    from agents.models.odometry import OdometryModel

    q = OdometryModel(15.0, 0.5).chord_covariance_m2(true[1] - true[0])
    j = np.linalg.inv(q + np.eye(2))
    for b in beacons[0]:
        d = true[1] - b
        j = j + np.outer(d, d) / (64.0 * (d @ d + 300.0**2))
    assert deep[0] == pytest.approx(math.sqrt(np.trace(np.linalg.inv(j))), rel=1e-12)


def test_fim_senses_slant_ranges_where_depths_differ() -> None:
    from agents.cores.mission import mission_problem
    from agents.planning.fim.mission import Mission

    flat_problem = mission_problem(agent_mission(load_scenario("paper")))
    deep_problem = mission_problem(agent_mission(with_overrides(load_scenario("paper"), submerged(300.0))))
    assert flat_problem.sensing is not None and flat_problem.sensing.depth_offsets_m == ()
    assert deep_problem.sensing is not None
    assert deep_problem.sensing.depth_offsets_m == (((300.0,) * 101,) * 3,) * 2  # master, slave, node
    flat, deep = Mission.of(flat_problem), Mission.of(deep_problem)
    assert flat.depth_offsets_m is None
    x, y = np.array([[-150.0, 0.0], [150.0, 400.0]]), np.array([[-100.0, 50.0], [-100.0, 200.0]])  # (M, n)
    flat_terms, dx, dy, flat_ranges, _ = flat.sensed(5, x, y)
    deep_terms, _, _, deep_ranges, _ = deep.sensed(5, x, y)
    np.testing.assert_allclose(deep_ranges, np.sqrt(dx**2 + dy**2 + 300.0**2), rtol=1e-15)
    share = (dx**2 + dy**2) / (dx**2 + dy**2 + 300.0**2)
    for a, b in zip(deep_terms, flat_terms, strict=True):
        np.testing.assert_allclose(a, share * b, rtol=1e-12)
    assert np.array_equal(flat_ranges, np.sqrt(dx * dx + dy * dy))


@pytest.mark.slow
def test_a_3d_one_way_travel_time_mission_distributed_is_the_inproc_one(tmp_path: Path) -> None:
    from eval.distributed import run_distributed

    clocks = [("channel.clock_offsets_s", {"slave1": 0.004, "master2": -0.002}),
              ("channel.clock_drift_ppm", {"slave2": 5.0, "master1": -2.0})]  # fmt: skip
    yoyo = ("slaves.1.depth_profile", {"kind": "yoyo", "amplitude_m": 80.0, "period_s": 120.0})
    scenario = with_overrides(
        load_scenario("thermocline"), [("mission.steps", 20), ("channel.kind", "acoustic"), yoyo, *clocks]
    )
    result = run_distributed(scenario, "fim", 3, tmp_path)
    expected = run_inproc(scenario, make_method("fim", scenario, None), 3)
    assert all(d.arrival_time_s > d.transmit_time_s for d in expected.deliveries)
    assert result.records == expected.records and result.deliveries == expected.deliveries


def test_a_yoyo_is_a_triangle_wave_about_its_depth() -> None:
    from agents.models.depth import DepthTrack

    track, a, t = DepthTrack(300.0, 80.0, 400.0), 80.0, 400.0
    assert [track.at_m(x) for x in (0.0, t / 4, t / 2, 3 * t / 4)] == pytest.approx(
        [300.0, 380.0, 300.0, 220.0]
    )
    assert track.at_m(t / 8) == pytest.approx(340.0) and track.at_m(t + t / 8) == pytest.approx(340.0)
    for x in (10.0, 130.0, 250.0, 390.0):  # the rate is the slope of the depth
        slope = (track.at_m(x + 1e-4) - track.at_m(x - 1e-4)) / 2e-4
        assert track.rate_mps(x) == pytest.approx(slope, rel=1e-6)
        assert abs(track.rate_mps(x)) == pytest.approx(4 * a / t)
    assert DepthTrack(120.0).at_m(55.0) == 120.0 and DepthTrack(120.0).rate_mps(55.0) == 0.0


def test_a_yoyo_must_stay_in_the_water() -> None:
    data = to_dict(load_scenario("paper"))
    data["slaves"][0]["depth_m"] = 50.0
    data["slaves"][0]["depth_profile"] = {"kind": "yoyo", "amplitude_m": 60.0, "period_s": 300.0}
    with pytest.raises(BadInput, match=r"slaves\[0\]\.depth_profile\.amplitude_m"):
        parse_scenario(tomli_w.dumps(data))
    data["slaves"][0]["depth_m"] = 200.0
    data["environment"]["sea_floor_m"] = 250.0
    with pytest.raises(BadInput, match=r"slaves\[0\]\.depth_profile\.amplitude_m: the yo-yo reaches 260 m, below"):
        parse_scenario(tomli_w.dumps(data))


def test_a_receiver_moving_up_or_down_while_the_sound_travels() -> None:
    src, rx, v, vz, c, dz = (0.0, 0.0), (500.0, -300.0), (1.5, 2.0), 0.8, 1490.0, 250.0
    tau = moving_receiver_travel_time_s(src, rx, v, c, dz, vz)
    reached = (rx[0] + v[0] * tau, rx[1] + v[1] * tau, dz + vz * tau)
    assert math.sqrt(sum(d * d for d in reached)) == pytest.approx(c * tau, rel=1e-13)
    assert tau > moving_receiver_travel_time_s(src, rx, v, c, dz)  # descending away from a source above


def test_the_ideal_channel_extrapolates_a_changing_depth() -> None:
    channel, env, got = IdealChannel(1500.0), simpy.Environment(), []
    channel.bind(env, lambda receiver, delivery: got.append(delivery))
    states = {"master1": KinematicState(0.0, (0.0, 0.0), (0.0, 0.0)),
              "slave1": KinematicState(0.0, (300.0, 400.0), (0.0, 0.0), 200.0, 0.5)}  # fmt: skip
    env.run(until=4.0)
    channel.transmit(Transmission(Ping("master1", 1, (0.0, 0.0), 4.0), (0.0, 0.0)), states)
    env.run()
    assert got[0].time_of_flight_s == pytest.approx(math.sqrt(500.0**2 + 202.0**2) / 1500.0, rel=1e-15)


def test_yoyo_slaves_navigate_on_their_measured_depth() -> None:
    from agents.cores.mission import mission_problem

    yoyo = {"kind": "yoyo", "amplitude_m": 150.0, "period_s": 400.0}
    overrides = [*submerged(250.0), *((f"slaves.{i}.depth_profile", yoyo) for i in range(3))]
    scenario, run = _run(overrides)
    _, held_run = _run(submerged(250.0))
    metrics = run_metrics(run.records, scenario, True, run.deliveries)
    held = run_metrics(held_run.records, scenario, True, held_run.deliveries)
    for name in ("slave1", "slave2", "slave3"):
        assert metrics[name]["avg_error_m"] < 25.0
        assert metrics[name]["avg_error_m"] == pytest.approx(held[name]["avg_error_m"], rel=0.25)
    sensing = mission_problem(agent_mission(scenario)).sensing
    assert sensing is not None
    offsets = np.asarray(sensing.depth_offsets_m)  # master, slave, node: the planner sees the yo-yo
    assert offsets.shape == (2, 3, 101)
    assert offsets.min() == pytest.approx(100.0) and offsets.max() == pytest.approx(400.0)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-2000.0, 2000.0), st.floats(-2000.0, 2000.0), st.floats(-600.0, 600.0),
                  st.floats(0.0, 3000.0)),
        min_size=1, max_size=30,
    )
)  # fmt: skip
def test_slant_updates_keep_the_covariance_symmetric_positive_definite(updates: list) -> None:
    ekf = RangeEkf(np.zeros(2), np.eye(2) * 100.0)
    for bx, by, dz, z in updates:
        ekf.predict(np.zeros(2), np.eye(2) * 4.0)
        ekf.update_range(z, np.array([bx, by]), 64.0, depth_offset_m=dz)
        p = ekf.covariance_m2
        assert np.allclose(p, p.T, rtol=1e-9, atol=1e-9)
        assert np.all(np.linalg.eigvalsh(0.5 * (p + p.T)) > 0.0)
