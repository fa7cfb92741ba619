"""``cenav eval SCENARIO [--policy FILE] [--methods ...] [--seeds N] [--jobs J] [--executor E] --out DIR``."""

from __future__ import annotations

import argparse
from pathlib import Path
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
    """Add the ``eval`` command."""
    p = sub.add_parser("eval", help="Monte Carlo comparison of methods on one scenario")
    p.add_argument("scenario", help="embedded scenario name (paper) or scenario TOML file")
    p.add_argument("--policy", type=existing_file, help=POLICY_HELP)
    add_force_option(p)
    p.add_argument(
        "--methods",
        help="comma-separated methods (default: dr,straight,zigzag,random,fim, plus ce with --policy)",
    )
    p.add_argument(
        "--filters",
        help="comma-separated slave filters (ekf,ukf,pf,gsf): every method runs once per filter on the same "
        "noise draws, rows METHOD[FILTER] (default: the scenario's filter.kind)",
    )
    add_study_options(p, 30, "number of Monte Carlo noise seeds", "output directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate and write metrics.json and metrics.md."""
    from eval.methods import DEFAULT_EVAL, TRAINED, WITH_POLICY, parse_methods
    from eval.montecarlo import (
        evaluate,
        filtered_method_names,
        markdown_table,
        parse_filters,
        seed_list,
        write_eval_outputs,
    )
    from eval.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    check_policy_geometry(args.policy, scenario, args.force)
    default = [*DEFAULT_EVAL, *WITH_POLICY] if args.policy else list(DEFAULT_EVAL)
    methods = parse_methods(args.methods) if args.methods else default
    if args.filters:
        methods = filtered_method_names(methods, parse_filters(args.filters))
    try:
        metrics = evaluate(
            scenario,
            methods,
            seed_list(scenario, args.seeds),
            args.policy,
            args.jobs,
            progress=not args.no_progress,
            executor=args.executor,
        )
    except Interrupted as exc:  # Ctrl-C: keep the finished seeds, marked partial
        partial = exc.partial
        save_partial(partial, lambda: write_eval_outputs(partial, args.out), args.out)  # type: ignore[arg-type]
        raise
    if args.policy is not None:
        from eval.montecarlo import policy_feasibility

        verdict = policy_feasibility(args.policy)
        for name in (m for m in methods if m.split("[")[0] in TRAINED and verdict is not None):
            metrics["methods"][name]["feasibility"] = verdict
    write_eval_outputs(metrics, args.out, _sound_speed_section(scenario, args.out))
    print(markdown_table(metrics), end="")
    print(f"wrote {args.out / 'metrics.json'} and {args.out / 'metrics.md'}")
    return 0


def _sound_speed_section(scenario: Any, out: Path) -> str:
    """Where the water has a sound-speed profile: draw it into ``out`` and return metrics.md's section on it
    (else "", and no figure: matplotlib is not imported)."""
    from eval.ocean_summary import SOUND_SPEED_FIGURE, has_profile, sound_speed_markdown

    if not has_profile(scenario):
        return ""
    from eval.ocean_plots import plot_sound_speed

    out.mkdir(parents=True, exist_ok=True)
    plot_sound_speed(scenario, out / SOUND_SPEED_FIGURE)
    return sound_speed_markdown(scenario)
