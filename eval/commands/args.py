"""Argument types shared by the command modules: each rejects bad values with a one-line error."""

from __future__ import annotations

import argparse
from pathlib import Path


def positive_int(text: str) -> int:
    """An integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def seed_int(text: str) -> int:
    """A seed: an integer ≥ 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0 or value >= 2**63:
        raise argparse.ArgumentTypeError(f"{text!r} must be in [0, 2^63)")
    return value


def existing_file(text: str) -> Path:
    """A path to an existing file."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    return path


def out_dir(text: str) -> Path:
    """An output directory: created if missing; must not be an existing file."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a directory")
    return path


def endpoint_arg(text: str) -> str:
    """A Zenoh endpoint, ``PROTO/HOST:PORT``."""
    from channel.common.errors import BadInput
    from channel.transport.zenoh_config import check_endpoint

    try:
        return check_endpoint(text, "endpoint")
    except BadInput as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("endpoint ")) from None


def run_id_arg(text: str) -> str:
    """A run id: 1-64 letters, digits, ``_ . -``."""
    from channel.common.errors import BadInput
    from channel.transport.wire import check_run_id

    try:
        return check_run_id(text)
    except BadInput as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--run-id ")) from None
