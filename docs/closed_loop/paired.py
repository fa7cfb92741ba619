"""Paired differences between closed-loop ``fim`` and every open-loop method (docs/closed_loop.md).

Usage: python docs/closed_loop/paired.py OPEN/metrics.json CLOSED/metrics.json

OPEN is a ``cenav eval`` of the study with ``planner.state_from = "planned"`` (any methods), CLOSED one of
the same scenario and seeds with ``state_from = "reports"`` and ``--methods fim``.  For every open-loop
method and slave it prints closed-loop ``fim``'s mean average error minus the method's, over the seeds'
paired differences, with its bootstrap 95 % interval (``eval.stats.paired_difference_ci``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from eval.stats import paired_difference_ci


def per_seed_errors_m(metrics: dict[str, Any], method: str) -> dict[str, list[float]]:
    """Slave -> the average error of every seed (m) of ``method`` in a metrics.json."""
    slaves = metrics["methods"][method]["per_seed"]
    return {slave: list(values["avg_error_m"]) for slave, values in slaves.items()}


def main(open_path: Path, closed_path: Path) -> None:
    """Print the table of paired differences (Markdown)."""
    opened, closed = json.loads(open_path.read_text()), json.loads(closed_path.read_text())
    if opened["seeds"] != closed["seeds"]:
        raise SystemExit(f"{open_path} and {closed_path} ran different seeds: the differences would not pair")
    seeds = opened["seeds"]
    ours = per_seed_errors_m(closed, "fim")
    print(f"{len(seeds)} paired seeds ({seeds[0]}..{seeds[-1]}); closed-loop fim minus the open-loop method, m\n")
    print("| open-loop method | " + " | ".join(ours) + " |")
    print("| --- |" + " --- |" * len(ours))
    for method in opened["methods"]:
        theirs = per_seed_errors_m(opened, method)
        cells = []
        for slave, values in ours.items():
            mean, low, high = paired_difference_ci(values, theirs[slave])
            cells.append(f"{mean:+.2f} [{low:+.2f}, {high:+.2f}]")
        print(f"| {method} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]))
