"""Checkpoints of a CE trainer (``policy.pt``) and the torch-free exports beside them.

A checkpoint holds the policy (visited-state table or factored logits), the optimiser state of the
gradient update, every run's status and generator state, the history, the configs it was trained with and
the library versions.  It is written to a temporary file, fsynced and renamed
(``common.atomic``), so a killed run or a full disk leaves either the previous or the new
checkpoint, never half of one.  The file is an ordinary ``torch.save`` archive, its members deflated
(``common.atomic.deflated_zip``: a table of 100 000 states takes ~4 MB instead of ~40), whose zip comment
is the SHA-256 of every byte before it: ``load_checkpoint`` checks it before unpickling anything, so a
truncated file or one flipped bit is one ``BadInput`` line; ``torch.load(weights_only=True)`` still reads it.
"""

from __future__ import annotations

import io
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

from common.atomic import atomic_write, deflated_zip, open_sealed_zip, seal_zip
from common.errors import BadInput

FORMAT = 1
KIND = "cenav-ce-checkpoint"


def versions() -> dict[str, str]:
    """Versions of the libraries a checkpoint depends on."""
    try:
        cenav = metadata.version("cenav")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a plain checkout
        cenav = "unknown"
    return {"cenav": cenav, "torch": str(torch.__version__), "numpy": str(np.__version__), "python": platform.python_version()}


def save_checkpoint(path: Path, trainer_state: dict[str, Any], config: dict[str, Any]) -> None:
    """Write ``{format, trainer, config, versions}`` to ``path`` atomically."""
    payload = {"format": FORMAT, "kind": KIND, "trainer": trainer_state, "config": config, "versions": versions()}
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write(path, seal_zip(deflated_zip(buffer.getvalue())))


def load_checkpoint(path: Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by ``save_checkpoint``.

    Raises:
        BadInput: a missing or unreadable file, one that is not a cenav checkpoint, or one whose digest
            does not match (truncated or altered).
    """
    if not path.is_file():
        raise BadInput(f"{path}: no checkpoint to resume from")
    sealed = open_sealed_zip(path, "checkpoint")
    try:
        payload = torch.load(io.BytesIO(sealed), map_location=device, weights_only=True)
    except Exception as exc:  # torch raises many kinds for a damaged file
        raise BadInput(f"{path}: not a readable checkpoint ({exc.__class__.__name__})") from None
    if not isinstance(payload, dict) or payload.get("kind") != KIND or payload.get("format") != FORMAT:
        raise BadInput(f"{path}: not a cenav CE checkpoint (format {FORMAT})")
    return payload


def single_run_state(state: dict[str, Any], run: int) -> dict[str, Any]:
    """The trainer state of run ``run`` alone (B = 1), e.g. to ship the best of a batch as its own checkpoint."""

    def pick(value: Any) -> Any:
        if torch.is_tensor(value):
            return value[run : run + 1].clone() if value.dim() else value.clone()
        if isinstance(value, dict):
            return {k: pick(v) for k, v in value.items()}
        return value

    out = dict(state)
    out["status"] = [state["status"][run]]
    out["generators"] = [state["generators"][run]]
    out["history"] = [state["history"][run]]
    out["policy"] = pick(state["policy"])
    update = state["update"]
    if update.get("optimizer") is not None:
        opt = update["optimizer"]
        out["update"] = {"optimizer": {"state": {k: pick(v) for k, v in opt["state"].items()}, "param_groups": opt["param_groups"]}}
    return out
