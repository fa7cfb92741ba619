"""``[channel]`` validation, the TDMA layout, and bad channel configs at the CLI (exit 2, one line)."""

from __future__ import annotations

from pathlib import Path

import pytest

from channel.acoustic.config import (
    ChannelConfig,
    TdmaConfig,
    packet_duration_s,
    slot_offsets_s,
    transmit_offset_s,
)
from channel.common.errors import BadInput
from eval.scenario import Scenario, parse_scenario, to_toml, with_override
from tests.conftest import SMALL_SCENARIO, run_cli


def _small(extra: str) -> str:
    return SMALL_SCENARIO + extra


BROKEN_CHANNELS = {
    "negative sound speed": ("[channel]\nsound_speed_mps = -1500.0\n", "channel.sound_speed_mps"),
    "probability above one": (
        "[channel.loss]\nmodel = 'bernoulli'\nprobability = 1.5\n",
        "channel.loss.probability",
    ),
    "negative probability": ("[channel.loss]\nprobability = -0.1\n", "channel.loss.probability"),
    "negative processing delay": ("[channel]\nprocessing_delay_s = -2.0\n", "channel.processing_delay_s"),
    "unknown loss model": ("[channel.loss]\nmodel = 'gremlins'\n", "channel.loss.model"),
    "unknown channel key": ("[channel]\nsound_sped_mps = 1500.0\n", "channel"),
    "overlapping TDMA slots": (
        "[channel]\nkind = 'acoustic'\n[channel.tdma]\nslot_s = 2.0\noffsets_s = [0.0, 1.0]\n",
        "channel.tdma.offsets_s: the slots of m1 and m2 overlap",
    ),
    "TDMA slot past the cycle": (
        "[channel]\nkind = 'acoustic'\n[channel.tdma]\nslot_s = 2.0\noffsets_s = [0.0, 9.0]\n",
        "channel.tdma.offsets_s: the slots of m2 and m1 overlap (9 s and 0 s of the next cycle",
    ),
    "TDMA slots that do not fit": (
        "[channel]\nkind = 'acoustic'\n[channel.tdma]\nslot_s = 6.0\n",
        "channel.tdma.slot_s: 2 slots of 6 s do not fit",
    ),
    "TDMA slot start outside the cycle": (
        "[channel]\nkind = 'acoustic'\n[channel.tdma]\noffsets_s = [0.0, 10.0]\n",
        "channel.tdma.offsets_s[1]: 10 s is not within the cycle",
    ),
    "TDMA slot count": (
        "[channel]\nkind = 'acoustic'\n[channel.tdma]\noffsets_s = [0.0]\n",
        "channel.tdma.offsets_s: 1 slots for 2 masters",
    ),
    "slot shorter than a packet": (
        "[channel]\nkind = 'acoustic'\n[channel.tdma]\nslot_s = 0.1\n",
        "channel.tdma.slot_s: 0.1 s is shorter than one packet",
    ),
    "clock offset of a stranger": (
        "[channel.clock_offsets_s]\nnobody = 0.01\n",
        "channel.clock_offsets_s.nobody",
    ),
    "zero bit rate": ("[channel.modem]\nbit_rate_bps = 0.0\n", "channel.modem.bit_rate_bps"),
    "negative max lag": ("[filter]\nmax_lag_cycles = -1\n", "filter.max_lag_cycles"),
}


@pytest.mark.parametrize("case", sorted(BROKEN_CHANNELS))
def test_bad_channel_configs_name_the_field(case: str) -> None:
    extra, expected = BROKEN_CHANNELS[case]
    with pytest.raises(BadInput) as info:
        parse_scenario(_small(extra), "bad.toml")
    message = str(info.value)
    assert message.startswith("bad.toml: ") and expected in message and "\n" not in message


@pytest.mark.parametrize(
    "case",
    ["negative sound speed", "probability above one", "overlapping TDMA slots", "slot shorter than a packet"],
)
def test_bad_channel_config_exits_2_naming_the_field(case: str, tmp_path: Path) -> None:
    extra, expected = BROKEN_CHANNELS[case]
    path = tmp_path / "bad.toml"
    path.write_text(_small(extra), encoding="utf-8")
    result = run_cli("scenario", "check", str(path))
    assert result.returncode == 2
    assert expected in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_tdma_checks_apply_only_to_the_acoustic_channel() -> None:
    scenario = parse_scenario(_small("[channel.tdma]\nslot_s = 2.0\noffsets_s = [0.0, 1.0]\n"))
    assert transmit_offset_s(scenario.channel, 1, 2, 10.0) == 0.0


def test_default_tdma_layout_ends_at_the_next_node() -> None:
    config = ChannelConfig(kind="acoustic")
    assert slot_offsets_s(config, 2, 10.0) == [7.0, 8.5]
    # the end layout moves with the processing delay so the packets are handed over by a node
    delayed = ChannelConfig(kind="acoustic", processing_delay_s=5.0)
    assert slot_offsets_s(delayed, 2, 10.0) == [2.0, 3.5]
    assert slot_offsets_s(ChannelConfig(kind="acoustic", processing_delay_s=8.0), 2, 10.0) == [9.0, 0.5]
    assert slot_offsets_s(ChannelConfig(kind="acoustic", processing_delay_s=20.0), 2, 10.0) == [7.0, 8.5]
    assert slot_offsets_s(ChannelConfig(kind="acoustic", tdma=TdmaConfig(align="start")), 3, 10.0) == [
        0.0,
        1.5,
        3.0,
    ]
    assert slot_offsets_s(ChannelConfig(kind="acoustic", tdma=TdmaConfig(enabled=False)), 2, 10.0) == [
        0.0,
        0.0,
    ]
    assert slot_offsets_s(ChannelConfig(kind="ideal"), 2, 10.0) == [0.0, 0.0]
    explicit = ChannelConfig(kind="acoustic", tdma=TdmaConfig(offsets_s=[1.0, 4.0]))
    assert [transmit_offset_s(explicit, i, 2, 10.0) for i in range(2)] == [1.0, 4.0]
    assert packet_duration_s(config) == 256 / 1000.0


def test_channel_config_round_trips_through_toml(paper: Scenario) -> None:
    changed = with_override(paper, "channel.kind", "acoustic")
    changed = with_override(changed, "channel.clock_offsets_s", {"slave1": 0.002})
    changed = with_override(changed, "channel.tdma.offsets_s", [0.0, 5.0])
    assert parse_scenario(to_toml(changed)) == changed
