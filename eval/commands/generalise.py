"""``cenav generalise --generator-seed S --count N [--seeds K] [--methods ...] [--set KEY=VALUE] [--jobs J]
[--executor local|dask://HOST:PORT] --out DIR``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from common.errors import BadInput, Interrupted
from eval.commands.args import add_study_options


def register(sub: Any) -> None:
    """Add the ``generalise`` command."""
    p = sub.add_parser(
        "generalise", help="every method on N generated fleets: win rates against each fleet's best baseline"
    )
    p.add_argument("--generator-seed", type=int, required=True, help="the fleets' seed (cenav scenario generate --seed)")
    p.add_argument("--count", type=int, default=100, help="number of fleets (default 100)")
    p.add_argument(
        "--methods",
        help="comma-separated methods (default: dr,straight,zigzag,random,fim; add ce to train one default "
        "cenav train per fleet, on this machine whatever --executor)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a scenario key set on every fleet, e.g. planner.fim.horizon=3 (repeatable); only the methods "
        "it concerns are measured again",
    )
    add_study_options(
        p,
        20,
        "noise seeds per fleet, at least 2",
        "output directory (resumes from what it holds)",
    )
    p.set_defaults(func=run)


def parse_set_value(text: str) -> tuple[str, Any]:
    """``"planner.fim.horizon=3"`` → ``("planner.fim.horizon", 3)`` (the value a TOML literal, or a word).

    Raises:
        BadInput: no ``=``, no key, or not exactly one value.
    """
    from eval.scenario import parse_override_values

    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise BadInput(f"--set {text!r}: expected KEY=VALUE")
    values = parse_override_values(value)
    if len(values) != 1:
        raise BadInput(f"--set {key}: expected one value, got {value.strip()!r}")
    return key, values[0]


def run(args: argparse.Namespace) -> int:
    """Measure every fleet not yet measured in ``--out``, then write the summary, table and figure."""
    from eval.generalisation import (
        Benchmark,
        fleet_scenario,
        kept_message,
        run_benchmark,
        summarise,
        write_outputs,
    )
    from eval.methods import BASELINES, DEFAULT_EVAL, parse_methods

    if not 1 <= args.count <= 10_000:
        raise BadInput(f"--count: {args.count}: 1 to 10000 fleets")
    if not 2 <= args.seeds <= 100_000:
        raise BadInput(f"--seeds: {args.seeds}: at least 2 noise seeds (a paired interval needs two)")
    methods = tuple(parse_methods(args.methods) if args.methods else DEFAULT_EVAL)
    baselines = tuple(m for m in methods if m in BASELINES)
    if not baselines or len(baselines) == len(methods):
        raise BadInput(f"--methods: {','.join(methods)}: name at least one baseline ({', '.join(BASELINES)}) and one other method")
    overrides = tuple(parse_set_value(text) for text in args.set)
    bench = Benchmark(args.generator_seed, args.count, args.seeds, methods, baselines, args.jobs, overrides)
    fleet_scenario(bench, 0)  # a bad --set fails here, before any fleet is measured
    out = Path(args.out)
    try:
        cells = run_benchmark(bench, out, progress=not args.no_progress, executor=args.executor)
    except Interrupted as exc:  # Ctrl-C: every fleet measured is in --out already
        fleets = exc.partial if isinstance(exc.partial, int) else 0
        print(f"cenav: {kept_message(fleets, out)}", file=sys.stderr)
        raise
    summary = summarise(cells, bench)
    paths = write_outputs(summary, out)
    for method, row in summary["per_method"].items():
        print(
            f"{method}: beats the best baseline on the fleet mean in {row['fleet_mean']['win']}/{len(cells)} fleets "
            f"(loses {row['fleet_mean']['loss']}), on the worst slave in {row['worst_slave']['win']}/{len(cells)} "
            f"(loses {row['worst_slave']['loss']}); lost tracks {row['lost_tracks']} "
            f"(best baseline {row['best_baseline_lost_tracks']}); leaves the window where straight or zigzag "
            f"keeps it on {row['window_breaks']['ideal']} ideal-channel fleets ({row['window_breaks']['all']} in all)"
        )
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
