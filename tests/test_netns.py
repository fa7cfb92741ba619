"""Multi-host, emulated with two network namespaces joined by a veth pair (skipped where not permitted).

The coordinator runs in namespace A listening on its veth address, every agent in namespace B connecting
to it: the only path between them is the veth link, as between two hosts.  No traffic leaves the two
namespaces.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import msgspec
import pytest

from eval.methods import make_method
from eval.mission import run_inproc
from eval.scenario import load_scenario, to_toml, with_override
from eval.trace_io import read_trace

pytestmark = pytest.mark.slow


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=False)


@pytest.fixture
def two_hosts() -> Iterator[tuple[str, str, str]]:
    """Namespaces ``(a, b)`` linked by a veth pair; yields their names and A's address."""
    if shutil.which("ip") is None:
        pytest.skip("no ip(8) here")
    tag = secrets.token_hex(3)
    a, b, subnet = f"cenav-a-{tag}", f"cenav-b-{tag}", f"10.213.{secrets.randbelow(250) + 1}"
    if _ip("netns", "add", a).returncode != 0:
        pytest.skip("not permitted to create network namespaces")
    try:
        steps = [
            ("netns", "add", b),
            ("link", "add", f"cv{tag}a", "type", "veth", "peer", "name", f"cv{tag}b"),
            ("link", "set", f"cv{tag}a", "netns", a),
            ("link", "set", f"cv{tag}b", "netns", b),
            ("-n", a, "addr", "add", f"{subnet}.1/24", "dev", f"cv{tag}a"),
            ("-n", b, "addr", "add", f"{subnet}.2/24", "dev", f"cv{tag}b"),
            ("-n", a, "link", "set", f"cv{tag}a", "up"),
            ("-n", b, "link", "set", f"cv{tag}b", "up"),
            ("netns", "exec", b, "true"),
        ]
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                pytest.skip(f"cannot set up namespaces (ip {' '.join(step)}: {done.stderr.strip()})")
        yield a, b, f"{subnet}.1"
    finally:
        _ip("netns", "del", a)
        _ip("netns", "del", b)


def _manual_run(tmp_path: Path, endpoint: str, coordinator_prefix: list[str], agent_prefix: list[str]) -> None:
    """``cenav channel`` and one ``cenav agent`` per AUV started by hand, as on several hosts."""
    scenario = with_override(load_scenario("paper"), "mission.steps", 40)
    path = tmp_path / "scenario.toml"
    path.write_text(to_toml(scenario), encoding="utf-8")
    env = dict(os.environ, CENAV_RUN_TOKEN=secrets.token_hex(32), PYTHONUNBUFFERED="1")
    common = ["--scenario", str(path), "--run-id", "manual"]
    cli = [sys.executable, "-m", "eval.cli"]
    out = tmp_path / "out"
    coordinator = subprocess.Popen(
        [*coordinator_prefix, *cli, "channel", *common, "--listen", endpoint, "--method", "zigzag",
         "--seed", "6", "--out", str(out)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    agents = [
        subprocess.Popen(
            [*agent_prefix, *cli, "agent", *common, "--name", name, "--connect", endpoint],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name in scenario.agent_names
    ]
    try:
        _, err = coordinator.communicate(timeout=90)
        assert coordinator.returncode == 0, err
        assert [p.wait(timeout=20) for p in agents] == [0] * len(agents)
    finally:
        for proc in [coordinator, *agents]:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
    from channel.transport.zenoh_link import CoordinatorResult

    result = msgspec.msgpack.decode((out / "result.msgpack").read_bytes(), type=CoordinatorResult)
    expected = run_inproc(scenario, make_method("zigzag", scenario), 6)
    assert result.records == expected.records and result.deliveries == expected.deliveries
    assert read_trace(out / "trace.csv") == expected.records
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["methods"]["zigzag"]["slaves"]) == {"slave1", "slave2", "slave3"}


@pytest.mark.netns
def test_agents_on_another_host_join_through_explicit_endpoints(
    two_hosts: tuple[str, str, str], tmp_path: Path
) -> None:
    a, b, address = two_hosts
    _manual_run(tmp_path, f"tcp/{address}:7447", ["ip", "netns", "exec", a], ["ip", "netns", "exec", b])


def test_cenav_channel_and_cenav_agent_by_hand_on_loopback(tmp_path: Path) -> None:
    from channel.transport.zenoh_config import loopback_endpoint

    _manual_run(tmp_path, loopback_endpoint(), [], [])


@pytest.mark.netns
def test_an_agent_pointed_at_an_unreachable_host_is_one_line_exit_2(two_hosts: tuple[str, str, str]) -> None:
    _, b, address = two_hosts
    env = dict(os.environ, CENAV_RUN_TOKEN=secrets.token_hex(32))
    done = subprocess.run(
        ["ip", "netns", "exec", b, sys.executable, "-m", "eval.cli", "agent", "--scenario", "paper",
         "--name", "slave1", "--connect", f"tcp/{address}:7447", "--connect-timeout-s", "1"],
        env=env, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert done.returncode == 2 and "unreachable" in done.stderr, done.stderr
