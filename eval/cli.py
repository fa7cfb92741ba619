"""The ``cenav`` command line.

Sub-commands live in ``eval/commands/``: each module has ``register(subparsers)`` that adds its parser
and sets ``func`` to a ``run(args) -> int``.  Exit status: 0 done, 2 bad input (one line naming the field
or file, no traceback), 1 a run that failed, 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from typing import NoReturn

import eval.commands
from channel.common.errors import BadInput, RunFailed


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one ``BadInput`` line instead of usage text."""

    def error(self, message: str) -> NoReturn:
        raise BadInput(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    """The whole ``cenav`` parser, with every command module registered."""
    parser = _Parser(prog="cenav", description="Cooperative navigation of AUVs with dual CE-trained leaders.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(eval.commands.__path__), key=lambda i: i.name):
        module = importlib.import_module(f"eval.commands.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``cenav``; return the exit status.

    SIGTERM and SIGHUP stop a command as Ctrl-C does (exit 130).  A distributed run's child process
    (``cenav channel`` started by a launcher) ends here with ``os._exit``, so no library thread can hold
    up its exit (``channel.transport.process``).  An ``OSError`` that reaches here (a full disk) is one
    line and exit 1.
    """
    from channel.transport.process import finish, interrupt_on_signals

    if argv is None:
        interrupt_on_signals()
    return finish(_main(argv))


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    except BadInput as exc:
        print(f"cenav: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except RunFailed as exc:
        print(f"cenav: run failed: {_one_line(exc)}", file=sys.stderr)
        return 1
    except OSError as exc:  # the environment failed (a full disk, a file system gone read-only): one line
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"cenav: run failed: {where}{exc.strerror or _one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("cenav: interrupted", file=sys.stderr)
        return 130


def _one_line(exc: Exception) -> str:
    """The message of ``exc`` on one line (a file name or a value may carry a newline)."""
    return " ".join(str(exc).split("\n")) or type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
