"""``cenav agent --scenario FILE --name NAME --connect ENDPOINT``: one AUV of a distributed mission, by hand.

For missions spread over hosts by hand.  The command loads the scenario, keeps the agents' part of it
(``eval.mission.agent_mission``) and hands over to the AUV process itself (``agents.process``), which
joins run ``--run-id`` with the run's secret token (``$CENAV_RUN_TOKEN`` or ``--token-file``), waits for
the coordinator's hello (which names the method and seed), builds its core and serves the coordinator
until the mission ends.  ``cenav run --mode distributed`` starts ``python -P -m agents.process`` directly.
"""

from __future__ import annotations

import argparse
from typing import Any

from agents.process.args import add_agent_arguments


def register(sub: Any) -> None:
    """Add the ``agent`` command."""
    p = sub.add_parser("agent", help="run one agent (AUV) of a distributed mission in this process")
    p.add_argument("--scenario", required=True, help="embedded scenario name (paper) or scenario TOML file")
    add_agent_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Join the run and serve the coordinator; exit 0 when it says stop, 1 when it is lost."""
    from agents.process.startup import serve_agent
    from eval.mission import agent_mission
    from eval.scenario import load_scenario

    return serve_agent(agent_mission(load_scenario(args.scenario)), args)
