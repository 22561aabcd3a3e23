"""Where latency tables live: the shipped folder, the folders of ``EASNET_TABLES_DIR`` (the first of them is the
user's own, searched before the shipped one), and the command that puts a recalibrated copy there."""

from __future__ import annotations

import os
from pathlib import Path

TABLES_ENV = "EASNET_TABLES_DIR"


def shipped_dir() -> Path:
    """The folder of the tables shipped with the project."""
    return Path(__file__).resolve().parents[1] / "latency_tables"


def env_dirs() -> list[Path]:
    """The folders named by ``EASNET_TABLES_DIR`` (``os.pathsep``-separated)."""
    return [Path(p) for p in os.environ.get(TABLES_ENV, "").split(os.pathsep) if p]


def user_tables_dir() -> Path | None:
    """Where a copy of a shipped table goes (``easnet onboard --quick``): the first folder of ``EASNET_TABLES_DIR``."""
    dirs = env_dirs()
    return dirs[0] if dirs else None


def calibrate_hint(name: str) -> str:
    """The command that writes a calibrated copy of table ``name`` where the catalog finds it first."""
    if user_tables_dir() is not None:
        return f"`easnet onboard --quick --device {name}`"
    return (
        f"`export {TABLES_ENV}=$HOME/.easnet/tables` (a folder of your own, searched before the shipped one), "
        f"then `easnet onboard --quick --device {name}`"
    )
