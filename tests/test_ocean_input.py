"""Bad 3-D ocean input is one line naming the field, exit status 2: profiles that are not monotone in depth,
depths below the sea floor, speeds that are not positive, NaN anywhere (profiles, depths, Mackenzie T/S).

``tests/test_ocean.py`` and ``tests/test_sound_speed.py`` check the first cases of each kind on the paper
scenario; these cover the rest on ``thermocline`` and run the four kinds through ``cenav``.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from common.errors import BadInput
from eval.scenario import load_scenario, parse_scenario, to_dict
from tests.conftest import run_cli

NAN = float("nan")
BASE = to_dict(load_scenario("thermocline"))


def _with(path: str, value: Any) -> str:
    """``thermocline``'s TOML with the key at the dotted ``path`` (list indices as numbers) set to ``value``."""
    data = copy.deepcopy(BASE)
    node: Any = data
    *parents, last = path.split(".")
    for part in parents:
        node = node[int(part)] if part.isdigit() else node[part]
    node[int(last) if last.isdigit() else last] = value
    return tomli_w.dumps(data)


def _profile(**table: Any) -> dict[str, Any]:
    return {"kind": "profile", "depths_m": [0.0, 100.0], "speeds_mps": [1500.0, 1490.0], **table}


def _mackenzie(**table: Any) -> dict[str, Any]:
    return {"kind": "mackenzie", "depths_m": [0.0, 100.0], "temperatures_c": [15.0, 10.0],
            "salinities_psu": [35.0, 35.0], **table}  # fmt: skip


CASES = [
    # a profile not monotone in depth
    ("environment.sound_speed.depths_m.2", 30.0, "environment.sound_speed: depths_m: must increase strictly"),
    ("filter.assumed_sound_speed", _profile(depths_m=[100.0, 100.0]), "filter.assumed_sound_speed: depths_m"),
    # below the sea floor (a master; the slaves, under a raised floor)
    ("masters.1.depth_m", 2000.0, "masters[1].depth_m: 2000 m is below the sea floor"),
    ("environment.sea_floor_m", 350.0, "slaves[2].depth_m: 400 m is below the sea floor"),
    # speeds that are not positive
    ("filter.assumed_sound_speed", _profile(speeds_mps=[1500.0, -1.0]), "filter.assumed_sound_speed.speeds_mps[1]"),
    ("filter.assumed_sound_speed_mps", -1500.0, "filter.assumed_sound_speed_mps"),
    ("channel.sound_speed_mps", 0.0, "channel.sound_speed_mps"),
    # NaN in profiles, depths and Mackenzie's temperature and salinity
    ("environment.sound_speed.depths_m.2", NAN, "environment.sound_speed.depths_m[2]"),
    ("environment.sound_speed.temperatures_c.3", NAN, "environment.sound_speed.temperatures_c[3]"),
    ("environment.sound_speed.salinities_psu.3", NAN, "environment.sound_speed.salinities_psu[3]"),
    ("filter.assumed_sound_speed", _profile(speeds_mps=[1500.0, NAN]), "filter.assumed_sound_speed.speeds_mps[1]"),
    ("filter.assumed_sound_speed", _mackenzie(temperatures_c=[15.0, NAN]),
     "filter.assumed_sound_speed.temperatures_c[1]"),
    ("filter.assumed_sound_speed", _mackenzie(salinities_psu=[NAN, 35.0]),
     "filter.assumed_sound_speed.salinities_psu[0]"),
    ("slaves.0.depth_m", NAN, "slaves[0].depth_m"),
    ("environment.sea_floor_m", NAN, "environment.sea_floor_m"),
    ("noise.depth_std_m", NAN, "noise.depth_std_m"),
    ("filter.assumed_sound_speed_mps", NAN, "filter.assumed_sound_speed_mps"),
    ("channel.sound_speed_mps", NAN, "channel.sound_speed_mps"),
    ("slaves.1.depth_profile", {"kind": "yoyo", "amplitude_m": NAN, "period_s": 100.0},
     "slaves[1].depth_profile.amplitude_m"),
]  # fmt: skip


@pytest.mark.parametrize(("path", "value", "field"), CASES)
def test_bad_ocean_input_is_one_line_naming_the_field(path: str, value: Any, field: str) -> None:
    with pytest.raises(BadInput) as info:
        parse_scenario(_with(path, value), "bad.toml")
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"bad.toml: {field}")


def test_the_base_scenario_is_good() -> None:
    """The cases above fail because of their one change."""
    assert parse_scenario(tomli_w.dumps(BASE), "good.toml").name == "thermocline"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("path", "value", "field"),
    [CASES[0], CASES[3], CASES[4], CASES[8]],
    ids=["not monotone", "below the floor", "negative speed", "NaN temperature"],
)
def test_cenav_run_exits_2_with_one_line(path: str, value: Any, field: str, tmp_path: Path) -> None:
    scenario = tmp_path / "bad.toml"
    scenario.write_text(_with(path, value), encoding="utf-8")
    proc = run_cli("run", str(scenario), "--method", "dr", "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{scenario}: {field}" in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "out" / "trace.csv").exists()
