"""``cenav agent --scenario FILE --name NAME --connect ENDPOINT``: one AUV of a distributed mission.

The agent joins the run ``--run-id`` (keys ``cenav/<run-id>/v1/...``) with the run's secret token, read
from ``$CENAV_RUN_TOKEN`` or ``--token-file``, waits for the coordinator's hello (which names the method
and seed), builds its core from the scenario and serves the coordinator until the mission ends.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from channel.common.errors import BadInput
from eval.commands.args import existing_file


def positive_float(text: str) -> float:
    """A float > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return value


def add_zenoh_arguments(p: argparse.ArgumentParser, listen_help: str, connect_help: str) -> None:
    """The options every distributed process shares: endpoints, mode, run id, token, lease."""
    p.add_argument("--scenario", required=True, help="embedded scenario name (paper) or scenario TOML file")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help=listen_help)
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help=connect_help)
    p.add_argument("--mode", choices=("peer", "client", "router"), default="peer", help="Zenoh mode (default peer)")
    p.add_argument("--run-id", default="cenav", help="run id shared by every process of the run (default cenav)")
    p.add_argument("--token-file", type=existing_file, help="file holding the run's hex token (else $CENAV_RUN_TOKEN)")
    p.add_argument("--lease-s", type=positive_float, default=3.0, help="liveliness lease, s (default 3)")
    p.add_argument(
        "--connect-timeout-s", type=positive_float, default=10.0, help="give up connecting after this, s (default 10)"
    )
    p.add_argument("--parent-pid", type=int, help=argparse.SUPPRESS)


def zenoh_options(args: argparse.Namespace) -> Any:
    """``ZenohOptions`` from the shared arguments."""
    from channel.transport.zenoh_config import ZenohOptions

    return ZenohOptions(
        mode=args.mode,
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        lease_s=args.lease_s,
        connect_timeout_s=args.connect_timeout_s,
    )


def read_secret(token_file: Path | None) -> bytes:
    """The run secret, from ``--token-file`` or ``$CENAV_RUN_TOKEN``."""
    from channel.transport.wire import SECRET_ENV, parse_secret

    if token_file is not None:
        return parse_secret(token_file.read_text(encoding="utf-8"), str(token_file))
    text = os.environ.get(SECRET_ENV)
    if not text:
        raise BadInput(
            f"{SECRET_ENV}: not set; every process of a run needs the same secret token "
            f"(e.g. export {SECRET_ENV}=$(python -c 'import secrets; print(secrets.token_hex(32))'))"
        )
    return parse_secret(text, SECRET_ENV)


def prepare_process(title: str, parent_pid: int | None) -> None:
    """Name the process for ``ps``, leave with the launcher, and turn SIGTERM into a clean exit."""
    from channel.transport.zenoh_link import exit_with_parent, set_process_name, terminate_on_sigterm

    set_process_name(title)
    terminate_on_sigterm()
    if parent_pid is not None:
        exit_with_parent(parent_pid)


def register(sub: Any) -> None:
    """Add the ``agent`` command."""
    p = sub.add_parser("agent", help="run one agent (AUV) of a distributed mission in this process")
    add_zenoh_arguments(
        p,
        listen_help="endpoint to listen on as well (rarely needed)",
        connect_help="the coordinator's or a router's endpoint, e.g. tcp/10.0.0.1:7447 (repeatable)",
    )
    p.add_argument("--name", required=True, help="the agent's name in the scenario")
    p.add_argument("--policy", type=existing_file, help="trained policy (masters of a ce run)")
    p.add_argument(
        "--join-timeout-s", type=positive_float, default=60.0, help="wait this long for the coordinator, s (default 60)"
    )
    p.add_argument(
        "--idle-timeout-s", type=positive_float, default=120.0, help="leave after this long without a command, s"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Join the run and serve the coordinator; exit 0 when it says stop, 1 when it is lost."""
    from agents.process.node import NodeTimeouts, serve
    from channel.transport.wire import COORDINATOR, MissionSpec, RunKeys, check_process_name, check_run_id
    from channel.transport.zenoh_link import Endpoint
    from eval.distributed import build_agent_core
    from eval.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    name = check_process_name(args.name, "--name")
    if name not in scenario.agent_names:
        raise BadInput(f"--name {name!r}: no agent of that name in scenario {scenario.name!r}")
    options, secret = zenoh_options(args), read_secret(args.token_file)
    keys = RunKeys(check_run_id(args.run_id))
    prepare_process(f"cenav-{name}", args.parent_pid)

    def build(spec: MissionSpec) -> Any:
        return build_agent_core(scenario, spec, name, args.policy)

    timeouts = NodeTimeouts(join_s=args.join_timeout_s, idle_s=args.idle_timeout_s)
    with Endpoint(options, keys, secret, name, [COORDINATOR]) as endpoint:
        return serve(endpoint, build, timeouts)
