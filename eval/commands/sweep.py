"""``cenav sweep SCENARIO [--methods ...] [--policy FILE] --set KEY=V1,V2,... [--seeds N] [--executor E] --out DIR``."""

from __future__ import annotations

import argparse
from typing import Any

from common.errors import Interrupted
from eval.commands.args import (
    POLICY_HELP,
    add_force_option,
    add_study_options,
    check_policy_geometry,
    existing_file,
    save_partial,
)


def register(sub: Any) -> None:
    """Add the ``sweep`` command."""
    p = sub.add_parser(
        "sweep",
        help="Monte Carlo comparison over the values of a config key (e.g. channel loss or delay)",
        description=(
            "Repeat the Monte Carlo comparison for every value of a config key.  --set may be repeated: a "
            "key with one value is fixed for every run, the first key with several values is swept (the x "
            "axis), and further keys with several values make separate lines (series)."
        ),
    )
    p.add_argument("scenario", help="embedded scenario name (paper) or scenario TOML file")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        required=True,
        metavar="KEY=V1,V2,...",
        help="dotted config key and its values as TOML literals, e.g. channel.loss.probability=0,0.1,0.3",
    )
    p.add_argument(
        "--methods", help="comma-separated methods (default: straight,zigzag,random, plus ce with --policy)"
    )
    p.add_argument("--policy", type=existing_file, help=POLICY_HELP)
    add_force_option(p)
    add_study_options(p, 30, "Monte Carlo noise seeds per point", "output directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the sweep; write sweep.csv, sweep.json and sweep.png."""
    from eval.methods import BASELINES, WITH_POLICY, parse_methods
    from eval.scenario import load_scenario
    from eval.sweep import build_points, make_plan, parse_set, run_sweep, write_sweep_outputs

    scenario = load_scenario(args.scenario)
    check_policy_geometry(args.policy, scenario, args.force)
    plan = make_plan([parse_set(text) for text in args.sets])
    default = [*BASELINES, *(WITH_POLICY if args.policy else ())]
    methods = parse_methods(args.methods) if args.methods else default
    points = build_points(scenario, plan)
    print(
        f"sweep {plan.key} over {len(plan.values)} values x {len(points) // len(plan.values)} series, "
        f"{len(methods)} methods, {args.seeds} seeds"
    )
    title = f"{scenario.name}: error against {plan.key}"
    try:
        rows, results = run_sweep(
            scenario, plan, methods, args.seeds, args.policy, args.jobs, not args.no_progress, args.executor
        )
    except Interrupted as exc:  # Ctrl-C: keep the finished points and seeds, marked partial
        done: tuple[list[dict[str, Any]], list[dict[str, Any]]] | None = exc.partial  # type: ignore[assignment]

        def write() -> None:
            assert done is not None
            write_sweep_outputs(plan, done[0], done[1], args.out, title, partial=True)

        save_partial(done, write, args.out)
        raise
    paths = write_sweep_outputs(plan, rows, results, args.out, title)
    for row in rows:
        if row["slave"] == "all":
            label = f"{row['method']}" + (f" ({row['series']})" if row["series"] else "")
            print(
                f"{plan.key}={row['value']:<8} {label:<40} avg {row['avg_error_m']:8.2f} m  "
                f"max {row['max_error_m']:8.2f} m  rms {row['rms_error_m']:8.2f} m"
            )
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
