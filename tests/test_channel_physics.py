"""Pure acoustic physics: travel time with a moving receiver, absorption, link budget, packet success."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from channel.acoustic.physics import (
    bpsk_bit_error_probability,
    distance_m,
    ebn0_db,
    logistic_range_success_probability,
    moving_receiver_travel_time_s,
    packet_success_from_ber,
    packet_success_probability,
    snr_db,
    thorp_absorption_db_per_km,
    transmission_loss_db,
    travel_time_s,
)

coords = st.floats(-5000.0, 5000.0, allow_nan=False)
speeds = st.floats(-20.0, 20.0, allow_nan=False)
C = 1500.0


def test_standing_receiver_gets_range_over_c() -> None:
    assert moving_receiver_travel_time_s((0.0, 0.0), (300.0, 400.0), (0.0, 0.0), C) == 500.0 / C
    assert travel_time_s(500.0, C) == 500.0 / C


def test_receiver_moving_radially_away_closed_form() -> None:
    # r(τ) = r0 + v·τ = c·τ  ⇒  τ = r0 / (c − v)
    tau = moving_receiver_travel_time_s((0.0, 0.0), (1000.0, 0.0), (5.0, 0.0), C)
    assert math.isclose(tau, 1000.0 / (C - 5.0), rel_tol=1e-14)
    tau = moving_receiver_travel_time_s((0.0, 0.0), (1000.0, 0.0), (-5.0, 0.0), C)
    assert math.isclose(tau, 1000.0 / (C + 5.0), rel_tol=1e-14)


def test_receiver_crossing_closed_form() -> None:
    # receiver at distance d abeam moving perpendicular: (c² − v²)τ² = d²
    tau = moving_receiver_travel_time_s((0.0, 0.0), (0.0, 900.0), (3.0, 0.0), C)
    assert math.isclose(tau, 900.0 / math.sqrt(C**2 - 9.0), rel_tol=1e-14)


def test_supersonic_receiver_is_refused() -> None:
    with pytest.raises(ValueError):
        moving_receiver_travel_time_s((0.0, 0.0), (10.0, 0.0), (C, 0.0), C)


@given(coords, coords, coords, coords, speeds, speeds, st.floats(1400.0, 1600.0))
def test_sound_meets_the_receiver_where_it_is_at_arrival(
    sx: float, sy: float, rx: float, ry: float, vx: float, vy: float, c: float
) -> None:
    tau = moving_receiver_travel_time_s((sx, sy), (rx, ry), (vx, vy), c)
    at_arrival = (rx + vx * tau, ry + vy * tau)
    path = distance_m((sx, sy), at_arrival)
    assert tau >= 0.0
    assert math.isclose(c * tau, path, rel_tol=1e-9, abs_tol=1e-9)
    # the delay is at least the geometric range to the arrival point over c (equal here: no other delay)
    assert tau >= path / c - 1e-12
    # bounded by the receiver's speed
    r0, v = distance_m((sx, sy), (rx, ry)), math.hypot(vx, vy)
    assert r0 / (c + v) - 1e-12 <= tau <= r0 / (c - v) + 1e-12


@given(coords, coords, st.floats(0.1, 20.0), st.floats(1400.0, 1600.0))
def test_receiver_moving_away_hears_later_than_one_standing_still(
    rx: float, ry: float, speed: float, c: float
) -> None:
    r0 = math.hypot(rx, ry)
    if r0 < 1.0:
        return
    away = (speed * rx / r0, speed * ry / r0)
    still = moving_receiver_travel_time_s((0.0, 0.0), (rx, ry), (0.0, 0.0), c)
    moving = moving_receiver_travel_time_s((0.0, 0.0), (rx, ry), away, c)
    toward = moving_receiver_travel_time_s((0.0, 0.0), (rx, ry), (-away[0], -away[1]), c)
    assert toward < still < moving


def test_thorp_reference_values() -> None:
    # α(f) with f in kHz (Thorp 1967; e.g. Stojanovic 2007): ~1.0 dB/km at 10 kHz, ~1.64 at 12 kHz
    assert math.isclose(thorp_absorption_db_per_km(10.0), 0.11 * 100 / 101 + 44 * 100 / 4200 + 0.0275 + 0.003)
    assert 1.1 < thorp_absorption_db_per_km(10.0) < 1.3
    assert 1.6 < thorp_absorption_db_per_km(12.0) < 1.7
    assert 9.0 < thorp_absorption_db_per_km(50.0) < 20.0


@given(st.floats(0.01, 500.0), st.floats(0.01, 500.0))
def test_absorption_grows_with_frequency(f1: float, f2: float) -> None:
    lo, hi = sorted((f1, f2))
    assert thorp_absorption_db_per_km(lo) <= thorp_absorption_db_per_km(hi)


def test_transmission_loss_spreading_and_absorption() -> None:
    assert math.isclose(transmission_loss_db(1000.0, 12.0, 2.0), 60.0 + thorp_absorption_db_per_km(12.0))
    assert math.isclose(transmission_loss_db(100.0, 12.0, 1.0), 20.0 + 0.1 * thorp_absorption_db_per_km(12.0))
    assert transmission_loss_db(0.0, 12.0, 1.5) == transmission_loss_db(1.0, 12.0, 1.5)


@given(st.floats(1.0, 1e5), st.floats(1.0, 1e5), st.floats(0.0, 2.0))
def test_transmission_loss_grows_with_range(r1: float, r2: float, k: float) -> None:
    lo, hi = sorted((r1, r2))
    assert transmission_loss_db(lo, 12.0, k) <= transmission_loss_db(hi, 12.0, k)


def test_sonar_equation_and_eb_n0() -> None:
    assert math.isclose(snr_db(170.0, 60.0, 50.0, 1000.0), 170.0 - 60.0 - 50.0 - 30.0)
    assert math.isclose(ebn0_db(10.0, 5000.0, 1000.0), 10.0 + 10.0 * math.log10(5.0))


def test_bpsk_bit_error_reference_values() -> None:
    assert bpsk_bit_error_probability(0.0) == 0.5
    # Eb/N0 = 9.6 dB gives Pb ≈ 1e-5 (textbook value for coherent BPSK)
    assert 0.9e-5 < bpsk_bit_error_probability(10**0.96) < 1.1e-5


@given(st.floats(-20.0, 40.0), st.floats(-20.0, 40.0), st.integers(1, 100_000))
def test_packet_success_is_a_probability_monotone_in_snr(a: float, b: float, bits: int) -> None:
    lo, hi = sorted((a, b))
    for fading in ("none", "rayleigh"):
        p_lo = packet_success_probability(lo, bits, fading)
        p_hi = packet_success_probability(hi, bits, fading)
        assert 0.0 <= p_lo <= p_hi + 1e-12 <= 1.0 + 1e-12


@given(st.floats(-10.0, 30.0), st.integers(1, 5000), st.integers(1, 5000))
def test_longer_packets_fail_more(snr: float, n1: int, n2: int) -> None:
    lo, hi = sorted((n1, n2))
    for fading in ("none", "rayleigh"):
        assert (
            packet_success_probability(snr, hi, fading) <= packet_success_probability(snr, lo, fading) + 1e-12
        )


def test_packet_success_is_all_bits_intact() -> None:
    pb = bpsk_bit_error_probability(10**0.6)
    assert math.isclose(packet_success_probability(6.0, 256), (1.0 - pb) ** 256, rel_tol=1e-12)
    assert packet_success_from_ber(0.0, 10) == 1.0 and packet_success_from_ber(1.0, 10) == 0.0


@pytest.mark.parametrize("mean_db", [0.0, 5.0, 10.0, 20.0, 30.0])
def test_rayleigh_block_fading_matches_monte_carlo(mean_db: float) -> None:
    rng = np.random.default_rng(7)
    gains = rng.exponential(1.0, 40_000)
    mean = 10 ** (mean_db / 10)
    mc = np.mean([packet_success_from_ber(bpsk_bit_error_probability(mean * g), 256) for g in gains])
    assert abs(packet_success_probability(mean_db, 256, "rayleigh") - mc) < 4 * math.sqrt(0.25 / len(gains))


def test_fading_costs_packets_at_high_snr() -> None:
    # at 15 dB a 256-bit packet is essentially always intact in AWGN, but Rayleigh fades lose ~12 %
    assert packet_success_probability(15.0, 256, "none") > 0.999999
    assert 0.85 < packet_success_probability(15.0, 256, "rayleigh") < 0.9


@given(st.floats(0.0, 1e5), st.floats(1.0, 1e4), st.floats(1.0, 1e3))
def test_range_model_is_a_falling_probability(r: float, half: float, width: float) -> None:
    p = logistic_range_success_probability(r, half, width)
    assert 0.0 <= p <= 1.0
    assert logistic_range_success_probability(r + 10.0, half, width) <= p
    assert logistic_range_success_probability(half, half, width) == 0.5
