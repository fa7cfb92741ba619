"""``python -P -m agents.process --mission FILE --name NAME --connect ENDPOINT``: one AUV process.

The process loads its agent-mission file (written by the launcher, see ``agents.process.startup``), joins
run ``--run-id`` with the run's secret token (``$CENAV_RUN_TOKEN`` or ``--token-file``), waits for the
coordinator's hello (method, seed, digests), builds its core and serves the coordinator until the
mission ends.  It imports the agent and channel layers only.  Exit status: 0 stopped by the coordinator,
1 lost or timed out, 2 bad input (one line), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from agents.process.args import add_agent_arguments, existing_file
from channel.common.errors import BadInput, RunFailed


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one ``BadInput`` line instead of usage text."""

    def error(self, message: str) -> NoReturn:
        raise BadInput(f"{self.prog}: {message}")


def main(argv: Sequence[str] | None = None) -> int:
    """Run one AUV process; return its exit status."""
    from agents.process.startup import load_agent_mission, serve_agent

    parser = _Parser(prog="cenav agent", description="One AUV of a distributed cenav mission.")
    parser.add_argument("--mission", required=True, type=existing_file, help="agent-mission file (JSON)")
    add_agent_arguments(parser)
    try:
        args = parser.parse_args(argv)
        return serve_agent(load_agent_mission(args.mission), args)
    except BadInput as exc:
        print(f"cenav: error: {exc}", file=sys.stderr)
        return 2
    except RunFailed as exc:
        print(f"cenav: run failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("cenav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    from channel.transport.process import finish

    sys.exit(finish(main()))  # os._exit once guarded: no library thread holds up the exit
