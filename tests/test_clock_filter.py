"""The EKF with the slave's modem clock in its state (``filter.clock``, docs/ocean/clocks.md)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from scipy.stats import chi2

from agents.cores.inproc import InProcessLink
from agents.cores.mission import build_mission_cores
from agents.estimation.clock import ClockRangeEkf
from agents.estimation.filters import RangeEkf
from channel.acoustic.factory import make_channel
from channel.coordinator import Coordinator
from common.errors import BadInput
from eval.methods import make_method
from eval.metrics import by_agent, position_errors_m
from eval.mission import agent_mission, plan_for
from eval.scenario import load_scenario, parse_scenario, to_dict, with_overrides
from tests.conftest import REPO

C_MPS = 1500.0
STUDY = REPO / "docs" / "ocean" / "clock_study.toml"
BEACONS = ((1000.0, 0.0), (-600.0, 800.0), (-300.0, -900.0))


def _filterpy(x0: np.ndarray, p0: np.ndarray):  # type: ignore[no-untyped-def]
    from filterpy.kalman import ExtendedKalmanFilter

    ekf = ExtendedKalmanFilter(dim_x=len(x0), dim_z=1)
    ekf.x, ekf.P = x0.reshape(-1, 1).copy(), p0.copy()
    return ekf


def _h(x: np.ndarray, beacon: tuple[float, float], dz: float, t: float) -> np.ndarray:
    """ρ + c·(b + d·t) with b in ms and d in ppm, written from the definition."""
    rho = math.sqrt((x[0, 0] - beacon[0]) ** 2 + (x[1, 0] - beacon[1]) ** 2 + dz**2)
    clock_s = x[2, 0] * 1e-3 + (x[3, 0] * 1e-6 * t if x.shape[0] == 4 else 0.0)
    return np.array([[rho + C_MPS * clock_s]])


def _jacobian(x: np.ndarray, beacon: tuple[float, float], dz: float, t: float) -> np.ndarray:
    rho = math.sqrt((x[0, 0] - beacon[0]) ** 2 + (x[1, 0] - beacon[1]) ** 2 + dz**2)
    row = [(x[0, 0] - beacon[0]) / rho, (x[1, 0] - beacon[1]) / rho, C_MPS * 1e-3]
    if x.shape[0] == 4:
        row.append(C_MPS * 1e-6 * t)
    return np.array([row])


@pytest.mark.parametrize(("model", "dz"), [("offset", 0.0), ("offset-drift", 0.0), ("offset-drift", 250.0)])
def test_predict_and_update_are_filterpys_ekf_on_the_augmented_state(model: str, dz: float) -> None:
    start, p0 = np.array([10.0, -20.0]), np.array([[30.0, 4.0], [4.0, 20.0]])
    filt = ClockRangeEkf(start, p0, model=model, offset_std_s=0.004, drift_std_ppm=8.0)  # type: ignore[arg-type]
    n = 3 if model == "offset" else 4
    x0 = np.zeros(n)
    x0[:2] = start
    p_full = np.zeros((n, n))
    p_full[:2, :2] = p0
    p_full[2, 2] = 4.0**2
    if n == 4:
        p_full[3, 3] = 8.0**2
    oracle = _filterpy(x0, p_full)
    q = np.zeros((n, n))
    q[:2, :2] = [[9.0, 1.0], [1.0, 7.0]]
    u = np.array([3.0, 2.5])
    for step, (beacon, z_m, t_s) in enumerate(
        [(BEACONS[0], 1001.0, 17.0), (BEACONS[1], 1010.0, 118.5), (BEACONS[2], 950.0, 620.0)]
    ):
        filt.predict(u * (step + 1), q[:2, :2])
        oracle.F, oracle.Q = np.eye(n), q
        oracle.x = oracle.x + np.pad(u * (step + 1), (0, n - 2)).reshape(-1, 1)
        oracle.P = oracle.P + q
        filt.update_range_timed(z_m, beacon, 64.0, dz, t_s, C_MPS)
        oracle.update(
            np.array([[z_m]]), _jacobian, _h, R=64.0, args=(beacon, dz, t_s), hx_args=(beacon, dz, t_s)
        )
        np.testing.assert_allclose(filt.position_m, oracle.x[:2, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(filt.covariance_m2, oracle.P[:2, :2], rtol=1e-12, atol=1e-9)
        assert filt.clock_offset_s == pytest.approx(oracle.x[2, 0] * 1e-3, abs=1e-12)
        if n == 4:
            assert filt.clock_drift_ppm == pytest.approx(oracle.x[3, 0], abs=1e-9)


def _synthetic_run(
    seed: int, offset_s: float, drift_ppm: float, steps: int = 100, range_std_m: float = 2.0
) -> tuple[ClockRangeEkf, np.ndarray]:
    """A slave on a circle ranging to three fixed beacons, its clock reading t + b + d·t; returns the filter
    and the true final state (x, y, b in ms, d in ppm).  Odometry is exact up to a small known noise."""
    rng = np.random.default_rng(seed)
    filt = ClockRangeEkf(np.zeros(2), np.eye(2), model="offset-drift", offset_std_s=0.01, drift_std_ppm=20.0)
    position, q_std_m = np.zeros(2), 0.5
    for k in range(1, steps + 1):
        t_s = 10.0 * k
        step = 30.0 * np.array([math.cos(0.05 * k), math.sin(0.05 * k)])
        position = position + step
        measured_step = step + rng.normal(0.0, q_std_m, 2)
        filt.predict(measured_step, np.eye(2) * q_std_m**2)
        for beacon in BEACONS:
            rho = math.hypot(position[0] - beacon[0], position[1] - beacon[1])
            z_m = rho + C_MPS * (offset_s + drift_ppm * 1e-6 * t_s) + rng.normal(0.0, range_std_m)
            filt.update_range_timed(z_m, beacon, range_std_m**2, 0.0, t_s, C_MPS)
    return filt, np.array([position[0], position[1], offset_s * 1e3, drift_ppm])


def _nees(filt: ClockRangeEkf, truth: np.ndarray) -> float:
    x = np.concatenate([filt.position_m, [filt.clock_offset_s * 1e3, filt.clock_drift_ppm]])
    p = filt.snapshot()[1]
    error = x - truth
    return float(error @ np.linalg.solve(p, error))


def test_the_estimate_converges_to_the_clocks_offset_and_drift() -> None:
    filt, truth = _synthetic_run(seed=0, offset_s=0.004, drift_ppm=7.0)
    sigma_b_s, sigma_d_ppm = np.sqrt(np.diag(filt.clock_covariance))
    assert sigma_b_s < 5e-4 and sigma_d_ppm < 1.0  # learnt: from 10 ms and 20 ppm of prior
    assert abs(filt.clock_offset_s - 0.004) < 4.0 * sigma_b_s
    assert abs(filt.clock_drift_ppm - 7.0) < 4.0 * sigma_d_ppm
    assert np.linalg.norm(filt.position_m - truth[:2]) < 5.0


def test_its_nees_over_seeds_is_chi_square_with_four_degrees_of_freedom() -> None:
    seeds = 50
    total = sum(_nees(*_synthetic_run(seed, 0.002, 5.0)) for seed in range(seeds))
    low, high = chi2.ppf([0.0005, 0.9995], 4 * seeds)  # the sum of 50 χ²₄: χ²₂₀₀
    assert low < total < high


def test_the_plain_ekf_is_biased_by_c_times_the_offset() -> None:
    """A slave at the origin ranging to beacons east and north, every range long by β = c·b: the plain EKF
    settles where both ranges are 1000 m + β (x = y, from the two circles), the clock EKF near the origin."""
    offset_s = 0.003
    beta_m = C_MPS * offset_s
    # (x − 1000)² + x² = (1000 + β)²  ⇒  x = (2000 − √(4·10⁶ − 8·(10⁶ − (1000 + β)²))) / 4
    expected = (2000.0 - math.sqrt(4e6 - 8.0 * (1e6 - (1000.0 + beta_m) ** 2))) / 4.0
    plain = RangeEkf(np.zeros(2), np.eye(2) * 100.0**2)
    for _ in range(400):
        plain.predict(np.zeros(2), np.eye(2) * 1e-6)
        for beacon in ((1000.0, 0.0), (0.0, 1000.0)):
            plain.update_range(1000.0 + beta_m, np.array(beacon), 1.0)
    np.testing.assert_allclose(plain.position_m, [expected, expected], atol=0.01)
    assert expected == pytest.approx(-beta_m, abs=0.02)  # −β on each axis, to first order (β²/2 km = 1 cm)
    clocked = ClockRangeEkf(np.zeros(2), np.eye(2) * 100.0**2, model="offset")
    for _ in range(400):
        clocked.predict(np.zeros(2), np.eye(2) * 1e-6)
        for beacon in ((1000.0, 0.0), (0.0, 1000.0), (-1000.0, 0.0)):
            clocked.update_range_timed(1000.0 + beta_m, beacon, 1.0, 0.0, 0.0, C_MPS)
    np.testing.assert_allclose(clocked.position_m, [0.0, 0.0], atol=0.01)
    assert clocked.clock_offset_s == pytest.approx(offset_s, abs=1e-5)


def test_snapshot_and_restore_give_the_same_bits() -> None:
    filt = ClockRangeEkf(np.zeros(2), np.eye(2), gate_probability=0.99)
    filt.update_range_timed(1005.0, BEACONS[0], 64.0, 0.0, 50.0, C_MPS)
    state = filt.snapshot()
    filt.update_range_timed(990.0, BEACONS[1], 64.0, 0.0, 60.0, C_MPS)
    after = filt.snapshot()
    filt.restore(state)
    filt.update_range_timed(990.0, BEACONS[1], 64.0, 0.0, 60.0, C_MPS)
    again = filt.snapshot()
    assert np.array_equal(after[0], again[0]) and np.array_equal(after[1], again[1]) and after[2] == again[2]


def test_a_range_without_its_time_is_refused() -> None:
    with pytest.raises(TypeError, match="update_range_timed"):
        ClockRangeEkf(np.zeros(2), np.eye(2)).update_range(1000.0, np.array(BEACONS[0]), 64.0)


# --- in a mission: the slave core, the acoustic channel's one-way travel times ---------------------------


def _mission(clock: str, seed: int, drift_ppm: float, offset_s: float) -> tuple[np.ndarray, list[object]]:
    """RMS error of each slave and its final filter, on the study's fleet (three synchronised masters)."""
    base = load_scenario(STUDY)
    slaves = [s.name for s in base.slaves]
    scenario = with_overrides(
        base,
        [
            ("channel.clock_offsets_s", dict.fromkeys(slaves, offset_s)),
            ("channel.clock_drift_ppm", dict.fromkeys(slaves, drift_ppm)),
            ("filter.clock", clock),
        ],
    )
    method = make_method("fim", scenario)
    mission = agent_mission(scenario)
    cores = build_mission_cores(mission, method, seed, plan_for(mission, method, seed))
    channel = make_channel(scenario.channel, seed, scenario.environment.sound_speed)
    rows = by_agent(
        Coordinator(InProcessLink(cores), channel, scenario.mission.steps, scenario.mission.dt).run()
    )
    rms = np.array([np.sqrt(np.mean(position_errors_m(rows[name]) ** 2)) for name in slaves])
    return rms, [cores[name].filter for name in slaves]  # type: ignore[attr-defined]


def test_in_a_mission_the_clock_states_find_the_drift_and_the_plain_ekf_pays_for_it() -> None:
    offset_s, drift_ppm, seeds = 0.002, 10.0, 6
    plain, clocked, nees = [], [], []
    for seed in range(seeds):
        plain.append(_mission("none", seed, drift_ppm, offset_s)[0].mean())
        rms, filters = _mission("offset-drift", seed, drift_ppm, offset_s)
        clocked.append(rms.mean())
        for filt in filters:
            assert isinstance(filt, ClockRangeEkf)
            error = np.array([filt.clock_offset_s - offset_s, filt.clock_drift_ppm - drift_ppm])
            nees.append(float(error @ np.linalg.solve(filt.clock_covariance, error)))
    low, high = chi2.ppf([0.0005, 0.9995], 2 * len(nees))
    assert low < sum(nees) < high  # the clock states are consistent over 18 slaves
    differences = np.array(plain) - np.array(clocked)
    assert np.all(differences > 0.0)  # on every seed the plain EKF is worse


# --- bad input ----------------------------------------------------------------------------------------


def _study_with(**filter_keys: object) -> str:
    data = to_dict(load_scenario(STUDY))
    data["filter"].update(filter_keys)
    return tomli_w.dumps(data)


@pytest.mark.parametrize(
    ("keys", "field"),
    [
        ({"clock": "sometimes"}, "filter.clock"),
        ({"clock": "offset", "kind": "ukf"}, "filter.clock"),
        ({"clock": "offset", "clock_offset_std_s": -1.0}, "filter.clock_offset_std_s"),
        ({"clock": "offset-drift", "clock_drift_std_ppm": float("nan")}, "filter.clock_drift_std_ppm"),
        ({"clock_drift_std_ppm": 5.0}, "filter.clock_drift_std_ppm"),
        ({"clock": "offset", "clock_drift_std_ppm": 5.0}, "filter.clock_drift_std_ppm"),
    ],
)
def test_bad_clock_options_are_one_line_naming_the_field(keys: dict[str, object], field: str) -> None:
    with pytest.raises(BadInput) as info:
        parse_scenario(_study_with(**keys), "bad.toml")
    assert "\n" not in str(info.value) and field in str(info.value)


def test_clock_states_on_the_ideal_channel_exit_2_in_one_line(tmp_path: Path) -> None:
    data = to_dict(load_scenario("paper"))
    data["filter"]["clock"] = "offset"
    path = tmp_path / "ideal.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    result = subprocess.run(
        [sys.executable, "-m", "eval.cli", "scenario", "check", str(path)],
        capture_output=True, text=True, check=False, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "filter.clock" in lines[0]


def test_another_filter_kind_from_the_command_line_exits_2_in_one_line(tmp_path: Path) -> None:
    data = to_dict(load_scenario(STUDY))
    data["filter"]["clock"] = "offset-drift"
    path = tmp_path / "clocked.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    result = subprocess.run(
        [sys.executable, "-m", "eval.cli", "eval", str(path), "--methods", "straight", "--filters", "ekf,ukf",
         "--seeds", "1", "--jobs", "1", "--no-progress", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "filter.clock" in lines[0] and "'ukf'" in lines[0]
