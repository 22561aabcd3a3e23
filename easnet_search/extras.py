"""Optional dependencies (``pip install 'easnet-search[<extra>]'``): importing one, or a typed error naming the extra."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["MissingExtra", "require"]


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def require(module: str, extra: str, package: str, what: str) -> ModuleType:
    """``import module``, or ``MissingExtra`` saying that ``what`` needs ``package`` from the extra ``extra``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtra(f"{what} needs {package}, an optional extra: pip install 'easnet-search[{extra}]'") from exc
