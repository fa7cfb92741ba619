"""``cenav reproduce [--out DIR] [--seeds N] [--train-seeds K] [--variant V] [--no-compare] ...``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from eval.commands.args import out_dir, positive_int, seed_count, thread_count


def register(sub: Any) -> None:
    """Add the ``reproduce`` command."""
    p = sub.add_parser(
        "reproduce", help="train on the paper scenario, evaluate every method, write Table 3, Figs. 6-14, a report"
    )
    p.add_argument("--out", type=out_dir, default=Path("reproduction"), help="output directory (default ./reproduction)")
    p.add_argument("--seeds", type=seed_count, default=30, help="Monte Carlo noise seeds (default 30)")
    p.add_argument("--train-seeds", type=positive_int, default=3, help="training seeds, batched (default 3)")
    p.add_argument(
        "--variant",
        default="phase-window",
        help="training variant: phase-window (default, reaches the accuracy goal) or table2 (the paper's method read literally)",
    )
    p.add_argument("--no-compare", action="store_true", help="skip training and evaluating the table2 reference")
    p.add_argument("--jobs", type=thread_count, help="evaluation worker processes (default: one per core)")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="torch device for training")
    p.add_argument("--threads", type=thread_count, help="torch CPU threads of the training process")
    p.add_argument(
        "--scenario", default="paper", help="scenario to reproduce on (default paper; Table 3's paper column is paper's)"
    )
    p.add_argument("--max-iterations", type=positive_int, help="cap CE iterations (quick looks; default the config's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Reproduce; print Table 3 and where everything went."""
    from eval.reproduce import reproduce
    from eval.reproduce_report import goal_lines, table3_markdown
    from eval.training_runs import variant_by_name

    variant_by_name(args.variant)  # bad input before any work
    metrics = reproduce(
        args.out,
        seeds=args.seeds,
        train_seeds=args.train_seeds,
        variant=args.variant,
        compare=not args.no_compare,
        jobs=args.jobs,
        device=args.device,
        progress=not args.no_progress,
        scenario_name=args.scenario,
        max_iterations=args.max_iterations,
        threads=args.threads,
    )
    print(table3_markdown(metrics), end="")
    print("\n".join(goal_lines(metrics)))
    rep = metrics["reproduce"]
    print(f"done in {rep['total_seconds']:.0f} s; wrote {args.out}/report.md, table3.md, metrics.json, figures/, policy.pt")
    return 0
