"""``cenav train SCENARIO --out DIR [--seed S] [--resume] [--variant V] [--device cpu|cuda] [--engine E] [--threads N]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from eval.commands.args import out_dir, positive_int, seed_int, thread_count
from training.config import ENGINE_NAMES


def register(sub: Any) -> None:
    """Add the ``train`` command."""
    p = sub.add_parser("train", help="train the masters' policy with the Cross-Entropy method")
    p.add_argument("scenario", help="embedded scenario name (paper) or scenario TOML file")
    p.add_argument("--out", type=out_dir, required=True, help="output directory (policy.pt, policy.npz, training.csv)")
    p.add_argument("--seed", type=seed_int, help="training seed (default: the scenario's seed)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from DIR/policy.pt (where no checkpoint was written yet, start afresh); without it, a "
        "DIR holding a checkpoint is refused",
    )
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="torch device (default cpu)")
    p.add_argument(
        "--engine",
        default="auto",
        choices=ENGINE_NAMES,
        help="training engine: kernel (compiled CPU loops), torch (tensor operations, any device) or auto "
        "(default: the kernel on the CPU, torch on a GPU)",
    )
    p.add_argument("--threads", type=thread_count, help="torch CPU threads (default: torch's choice)")
    p.add_argument(
        "--variant",
        help="training variant: phase-window (default: what cenav reproduce trains, the stronger method) or "
        "table2 (the paper's Table 2 reading, no overrides)",
    )
    p.add_argument("--max-iterations", type=positive_int, help="override training.max_iterations")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Train, writing the checkpoint, the export and the history; print the outcome."""
    import msgspec
    import torch

    from common.errors import BadInput
    from eval.scenario import check_training_fits, load_scenario
    from eval.training_runs import DEFAULT_VARIANT, apply_variant, variant_by_name
    from training.job import training_job
    from training.session import Session

    variant = variant_by_name(args.variant or DEFAULT_VARIANT)  # a bad name fails before any work
    scenario = apply_variant(load_scenario(args.scenario), variant)
    if args.max_iterations:
        scenario = msgspec.structs.replace(
            scenario, training=msgspec.structs.replace(scenario.training, max_iterations=args.max_iterations)
        )
    check_training_fits(scenario, 1, "training.samples")
    if args.threads:
        torch.set_num_threads(args.threads)
    seed = scenario.seed if args.seed is None else args.seed
    out: Path = args.out
    if not args.resume and (out / "policy.pt").exists():  # starting over would overwrite a training silently
        raise BadInput(
            f"--out {out}: holds a training checkpoint (policy.pt); continue it with --resume, "
            "or train into another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    session = Session(training_job(scenario, [seed], args.device, args.engine), out, resume=args.resume)
    if session.fresh_start:
        print(f"no checkpoint in {out} yet: training from the start")
    trainer = session.run(progress=not args.no_progress)
    print(outcome_line(scenario, seed, variant.name, trainer.status[0], session.summary["runs"][0]))
    if not session.summary["runs"][0]["feasible"]:
        verdict = session.summary["runs"][0]["feasibility"]
        print(f"cenav: warning: the greedy policy is INFEASIBLE: {verdict['message']}", file=sys.stderr)
    print(f"wrote {out / 'policy.pt'}, {out / 'policy.npz'}, {out / 'training.csv'}, {out / 'training.json'}")
    return 0


def outcome_line(scenario: Any, seed: int, variant: str, status: Any, run: dict[str, Any]) -> str:
    """The one-line outcome of a training: how it stopped, whether the greedy policy is feasible, its costs.

    "converged" is said only of a feasible policy (distance cost 0: every range in [r_min, r_fit]).
    """
    feasible = bool(run["feasible"])
    if status.converged:  # the stop rule; training.json's "converged" holds only with a feasible policy
        how = "converged (stop rule)" if feasible else "stop rule met but the greedy policy is INFEASIBLE"
    else:
        how = "stopped at the iteration cap" + ("" if feasible else " with an INFEASIBLE greedy policy")
    first = "angle cost" if scenario.cost.kind == "paper" else "predicted covariance trace (m²)"
    return (
        f"{scenario.name}, seed {seed}, variant {variant}: {how} after {status.iterations} iterations, "
        f"eta {status.last_eta:.6g}; greedy policy: {first} {run['greedy_angle_cost']:.6g}, "
        f"distance cost {run['greedy_distance_cost']:.6g} ({'feasible' if feasible else 'infeasible'}), "
        f"{run['visited_states']} visited states"
    )
