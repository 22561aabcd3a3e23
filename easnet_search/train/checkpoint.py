"""Training checkpoints: model, optimizer, schedule and RNG state, written atomically."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import torch

from easnet_search.io import atomic_write_bytes


def save_checkpoint(path: str | os.PathLike[str], state: dict[str, Any]) -> None:
    """``torch.save`` ``state`` to ``path`` via a temporary file and a rename (a crash never leaves half a file)."""
    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint written by ``save_checkpoint`` (tensors and plain containers only)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no checkpoint to resume from")
    try:
        return torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt or foreign file: several exception types
        raise ValueError(f"{path}: not a readable training checkpoint ({exc})") from exc
