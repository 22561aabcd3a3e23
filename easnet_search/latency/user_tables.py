"""Where a user's own tables live: the first folder of ``EASNET_TABLES_DIR``, searched before the shipped ones."""

from __future__ import annotations

from pathlib import Path

from easnet_search.latency.catalog import TABLES_ENV, env_dirs


def user_tables_dir() -> Path | None:
    """Where a copy of a shipped table goes (``easnet calibrate``): the first folder of ``EASNET_TABLES_DIR``."""
    dirs = env_dirs()
    return dirs[0] if dirs else None


def calibrate_hint(name: str) -> str:
    """The command that writes a calibrated copy of table ``name`` where the catalog finds it first."""
    if user_tables_dir() is not None:
        return f"`easnet calibrate --table {name}`"
    return (
        f"`export {TABLES_ENV}=$HOME/.easnet/tables` (a folder of your own, searched before the shipped one), "
        f"then `easnet calibrate --table {name}`"
    )
