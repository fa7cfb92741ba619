"""``cenav train SCENARIO --out DIR [--seed S] [--resume] [--variant V] [--device cpu|cuda] [--engine E] [--threads N]``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from eval.commands.args import out_dir, positive_int, seed_int
from training.config import ENGINE_NAMES


def register(sub: Any) -> None:
    """Add the ``train`` command."""
    p = sub.add_parser("train", help="train the masters' policy with the Cross-Entropy method")
    p.add_argument("scenario", help="embedded scenario name (paper) or scenario TOML file")
    p.add_argument("--out", type=out_dir, required=True, help="output directory (policy.pt, policy.npz, training.csv)")
    p.add_argument("--seed", type=seed_int, help="training seed (default: the scenario's seed)")
    p.add_argument("--resume", action="store_true", help="continue from DIR/policy.pt")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="torch device (default cpu)")
    p.add_argument(
        "--engine",
        default="auto",
        choices=ENGINE_NAMES,
        help="training engine: kernel (compiled CPU loops), torch (tensor operations, any device) or auto "
        "(default: the kernel on the CPU, torch on a GPU)",
    )
    p.add_argument("--threads", type=positive_int, help="torch CPU threads (default: torch's choice)")
    p.add_argument(
        "--variant",
        help="apply a named set of overrides first: phase-window (what cenav reproduce trains) or table2 (none)",
    )
    p.add_argument("--max-iterations", type=positive_int, help="override training.max_iterations")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Train, writing the checkpoint, the export and the history; print the outcome."""
    import msgspec
    import torch

    from eval.scenario import load_scenario
    from training.job import training_job
    from training.session import Session

    scenario = load_scenario(args.scenario)
    if args.variant:
        from eval.reproduce import apply_variant, variant_by_name

        scenario = apply_variant(scenario, variant_by_name(args.variant))
    if args.max_iterations:
        scenario = msgspec.structs.replace(
            scenario, training=msgspec.structs.replace(scenario.training, max_iterations=args.max_iterations)
        )
    if args.threads:
        torch.set_num_threads(args.threads)
    seed = scenario.seed if args.seed is None else args.seed
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    session = Session(training_job(scenario, [seed], args.device, args.engine), out, resume=args.resume)
    trainer = session.run(progress=not args.no_progress)
    st = trainer.status[0]
    summary = session.summary["runs"][0]
    how = "converged (stop rule)" if st.converged else "stopped at the iteration cap"
    print(
        f"{scenario.name}, seed {seed}: {how} after {st.iterations} iterations, eta {st.last_eta:.6g}; "
        f"greedy policy: angle cost {summary['greedy_angle_cost']:.6g}, "
        f"distance cost {summary['greedy_distance_cost']:.6g}, {summary['visited_states']} visited states"
    )
    print(f"wrote {out / 'policy.pt'}, {out / 'policy.npz'}, {out / 'training.csv'}, {out / 'training.json'}")
    return 0
