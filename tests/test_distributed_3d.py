"""A 3-D ocean run distributed (one process per agent over Zenoh on loopback) gives the in-process trace.

The scenario is the embedded ``thermocline`` (surface masters, slaves at 200–400 m, a Mackenzie profile)
on the ``acoustic`` channel, where each range is a one-way travel time read on modem clocks with offsets
and drifts, with one slave swimming a yo-yo and the slaves assuming a profile that is not the water's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from eval.distributed import DistributedOptions, run_distributed
from eval.methods import make_method
from eval.mission import run_inproc
from eval.scenario import Scenario, load_scenario, to_toml, with_overrides
from tests.conftest import run_cli

pytestmark = pytest.mark.slow

BUSY = DistributedOptions(reply_timeout_s=120.0, startup_timeout_s=300.0)  # a busy machine starts slowly

OFFSETS_S = {"master1": 0.004, "slave1": -0.003, "slave3": 0.002}
DRIFTS_PPM = {"master2": 5.0, "slave2": -3.0}
ASSUMED = {"kind": "profile", "depths_m": [0.0, 100.0, 500.0], "speeds_mps": [1515.0, 1500.0, 1495.0]}


def _ocean(**changes: Any) -> Scenario:
    """``thermocline`` for 20 cycles on the acoustic channel with clocks, a yo-yo and an assumed profile;
    ``changes`` (key with dots as ``__``) override those choices."""
    overrides: dict[str, Any] = {
        "mission.steps": 20,
        "channel.kind": "acoustic",
        "channel.clock_offsets_s": OFFSETS_S,
        "channel.clock_drift_ppm": DRIFTS_PPM,
        "slaves.1.depth_profile": {"kind": "yoyo", "amplitude_m": 100.0, "period_s": 120.0},
        "filter.assumed_sound_speed": ASSUMED,
    }
    overrides |= {key.replace("__", "."): value for key, value in changes.items()}
    return with_overrides(load_scenario("thermocline"), list(overrides.items()))


def test_the_scenario_exercises_depth_the_profile_and_the_clocks() -> None:
    """Each 3-D ingredient changes the in-process trace, so the comparison below covers all of them."""
    scenario = _ocean()
    base = run_inproc(scenario, make_method("fim", scenario), 7).records
    variants = {
        "no clock offsets": _ocean(channel__clock_offsets_s={}),
        "no clock drift": _ocean(channel__clock_drift_ppm={}),
        "no yo-yo": _ocean(**{"slaves.1.depth_profile": {"kind": "constant"}}),
        "the true profile assumed": _ocean(filter__assumed_sound_speed={"kind": "constant"}),
        "horizontal ranges": _ocean(filter__slant=False),
    }
    for what, variant in variants.items():
        assert run_inproc(variant, make_method("fim", variant), 7).records != base, what


def test_distributed_equals_inproc_for_a_3d_one_way_travel_time_scenario(tmp_path: Path) -> None:
    scenario = _ocean()
    result = run_distributed(scenario, "fim", 7, tmp_path, options=BUSY)
    expected = run_inproc(scenario, make_method("fim", scenario), 7)
    assert len(expected.records) == 5 * 21
    assert any(d.arrival_time_s > d.transmit_time_s for d in expected.deliveries)
    assert result.records == expected.records
    assert result.deliveries == expected.deliveries
    assert (result.plan == expected.plan).all()


def test_cenav_run_distributed_writes_the_inproc_files_for_the_3d_scenario(tmp_path: Path) -> None:
    scenario = tmp_path / "ocean.toml"
    scenario.write_text(to_toml(_ocean(**{"mission.steps": 8})), encoding="utf-8")
    a, b = tmp_path / "distributed", tmp_path / "inproc"
    for out, mode in ((a, "distributed"), (b, "inproc")):
        done = run_cli(
            "run", str(scenario), "--method", "fim", "--seed", "5", "--mode", mode, "--out", str(out)
        )
        assert done.returncode == 0, done.stderr
    for name in ("trace.csv", "deliveries.csv", "metrics.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "sound_speed.png").is_file() and (b / "sound_speed.png").is_file()
