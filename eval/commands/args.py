"""Argument types shared by the command modules: each rejects bad values with a one-line error."""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.process.args import existing_file as existing_file  # one definition, shared with the agents

#: Upper bounds of the counts the command line takes.
MAX_COUNT = 1_000_000  # any count (iterations, training seeds, ...)
MAX_SEEDS = 100_000  # Monte Carlo seeds of one evaluation
MAX_THREADS = 1024  # CPU threads or worker processes


def _bounded_int(text: str, maximum: int) -> int:
    if len(text) > 32:
        raise argparse.ArgumentTypeError(f"{text[:32]!r}...: not an integer of at most {maximum}")
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 1 <= value <= maximum:
        raise argparse.ArgumentTypeError(f"{text!r} must be in [1, {maximum}]")
    return value


def positive_int(text: str) -> int:
    """An integer in [1, ``MAX_COUNT``]."""
    return _bounded_int(text, MAX_COUNT)


def seed_count(text: str) -> int:
    """A number of Monte Carlo seeds, in [1, ``MAX_SEEDS``]."""
    return _bounded_int(text, MAX_SEEDS)


def thread_count(text: str) -> int:
    """A number of threads or worker processes, in [1, ``MAX_THREADS``]."""
    return _bounded_int(text, MAX_THREADS)


def seed_int(text: str) -> int:
    """A seed: an integer in [0, 2^63)."""
    if len(text) > 32:
        raise argparse.ArgumentTypeError(f"{text[:32]!r}...: must be in [0, 2^63)")
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0 or value >= 2**63:
        raise argparse.ArgumentTypeError(f"{text!r} must be in [0, 2^63)")
    return value


#: Longest output path, and longest name in it (Linux's PATH_MAX and NAME_MAX).
MAX_PATH_CHARS, MAX_NAME_CHARS = 4096, 255


def out_dir(text: str) -> Path:
    """An output directory that can be written: created if missing, probed with a temporary file.

    Rejects an empty path, one longer than ``MAX_PATH_CHARS`` (or a name longer than ``MAX_NAME_CHARS``),
    an existing file, a symlink loop, and a place nothing can be written (``/proc/x``, a read-only file
    system), each with one line.
    """
    shown = text if len(text) <= 80 else f"{text[:40]}...{text[-20:]} ({len(text)} characters)"
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path (give a directory, e.g. runs/x)")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"{shown!r}: a path cannot hold a NUL character")
    if len(text) > MAX_PATH_CHARS or any(len(part) > MAX_NAME_CHARS for part in text.split("/")):
        raise argparse.ArgumentTypeError(
            f"{shown}: longer than {MAX_PATH_CHARS} characters, or a name longer than {MAX_NAME_CHARS}"
        )
    path = Path(text)
    try:
        if path.exists() and not path.is_dir():
            raise argparse.ArgumentTypeError(f"{shown}: exists and is not a directory")
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{shown}: cannot write there ({exc.strerror or type(exc).__name__})") from None
    return path


def endpoint_arg(text: str) -> str:
    """A Zenoh endpoint, ``PROTO/HOST:PORT``."""
    from channel.transport.zenoh_config import check_endpoint
    from common.errors import BadInput

    try:
        return check_endpoint(text, "endpoint")
    except BadInput as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("endpoint ")) from None


def run_id_arg(text: str) -> str:
    """A run id: 1-64 letters, digits, ``_ . -``."""
    from channel.transport.wire import check_run_id
    from common.errors import BadInput

    try:
        return check_run_id(text)
    except BadInput as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--run-id ")) from None


def add_study_options(parser: argparse.ArgumentParser, seeds: int, seeds_help: str, out_help: str) -> None:
    """The options of every Monte Carlo study (``eval``, ``sweep``, ``leaderboard``): ``--seeds`` (default
    ``seeds``), ``--jobs``, ``--executor``, ``--out`` and ``--no-progress``."""
    from eval.executor import LOCAL_EXECUTOR, executor_arg

    parser.add_argument("--seeds", type=seed_count, default=seeds, help=f"{seeds_help} (default {seeds})")
    parser.add_argument("--jobs", type=thread_count, help="local worker processes (default: one per core)")
    parser.add_argument(
        "--executor",
        type=executor_arg,
        default=LOCAL_EXECUTOR,
        metavar="local|dask://HOST:PORT",
        help="where the seeds run: this machine's cores (default) or a Dask scheduler (extra cenav[cluster])",
    )
    parser.add_argument("--out", type=out_dir, required=True, help=out_help)
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def save_partial(partial: object | None, write: Callable[[], object], out: Path) -> None:
    """After Ctrl-C: write what an interrupted study finished (``write()``) and say where, on stderr.

    Args:
        partial: What finished (``None``: nothing did, and nothing is written).
        write: Writes it into ``out``, marked partial.
        out: The output directory.
    """
    if partial is None:
        print("cenav: interrupted before any seed finished; nothing written", file=sys.stderr)
        return
    write()
    print(f"cenav: partial result (the seeds that finished) saved in {out}", file=sys.stderr)


POLICY_HELP = (
    "trained policy for ce: a policy.npz, or a policy.pt checkpoint, of which the policy.npz beside it "
    "(same name, written with it by cenav train) is read"
)


FORCE_HELP = "use a --policy trained on another geometry (other starts, paths, speeds or cycles) anyway"


def add_force_option(parser: argparse.ArgumentParser) -> None:
    """``--force``: take a ``--policy`` trained on another geometry (``check_policy_geometry``)."""
    parser.add_argument("--force", action="store_true", help=FORCE_HELP)


def check_policy_geometry(policy: Path | None, scenario: Any, force: bool = False) -> None:
    """Refuse a ``--policy`` trained on another geometry than ``scenario``'s
    (``agents.planning.policy.geometry_mismatch``), or with ``force`` say so on stderr in one line and go on.

    Raises:
        BadInput: the geometries differ and ``force`` is off.
    """
    if policy is None:
        return
    from agents.planning.planners import planning_problem
    from agents.planning.policy import export_path, geometry_mismatch, load_policy
    from common.errors import BadInput

    problem = planning_problem(scenario.mission, scenario.masters, scenario.slaves, scenario.mdp)
    why = geometry_mismatch(load_policy(policy), problem)
    if why is None:
        return
    if not force:
        raise BadInput(f"--policy {export_path(policy)}: {why} (--force uses it anyway)")
    print(f"cenav: warning: --policy {export_path(policy)}: {why}; used as --force asks", file=sys.stderr)
