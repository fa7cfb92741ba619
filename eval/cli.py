"""The ``cenav`` command line.

Sub-commands live in ``eval/commands/``: each module has ``register(subparsers)`` that adds its parser
and sets ``func`` to a ``run(args) -> int``.  Exit status: 0 done, 2 bad input (one line naming the field
or file, no traceback), 1 a run that failed (or an ``OSError``: a full disk), 130 interrupted
(``common.errors.exit_status``).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from typing import NoReturn

import eval.commands
from common.errors import BadInput, exit_status


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one ``BadInput`` line instead of usage text."""

    def error(self, message: str) -> NoReturn:
        raise BadInput(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    """The whole ``cenav`` parser, with every command module registered."""
    parser = _Parser(prog="cenav", description="Cooperative navigation of AUVs with dual CE-trained leaders.")
    parser.add_argument("--version", action="version", version=f"cenav {version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(eval.commands.__path__), key=lambda i: i.name):
        module = importlib.import_module(f"eval.commands.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def version() -> str:
    """The installed cenav's version (``unknown`` when run from a tree that was never installed)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("cenav")
    except PackageNotFoundError:
        return "unknown"


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``cenav``; return the exit status.

    SIGTERM and SIGHUP stop a command as Ctrl-C does (exit 130).  A distributed run's child process
    (``cenav channel`` started by a launcher) ends here with ``os._exit``, so no library thread can hold
    up its exit (``channel.transport.process``).  An ``OSError`` that reaches here (a full disk) is one
    line and exit 1.  Every command's OpenMP threads sleep while they wait (``training.warmup.passive_waits``,
    before any command imports torch), and so do those of the processes it starts.
    """
    from channel.transport.process import finish, interrupt_on_signals
    from training.warmup import passive_waits

    passive_waits()

    if argv is None:
        interrupt_on_signals()
    return finish(exit_status(_run, argv))


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
