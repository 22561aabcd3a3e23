"""Every module of the package stays under 400 lines (one job per file; split a module before it grows past)."""

from __future__ import annotations

from pathlib import Path

import easnet_search

LIMIT = 400


def test_every_module_is_under_the_limit() -> None:
    package = Path(easnet_search.__file__).parent
    sizes = {
        p.relative_to(package.parent): len(p.read_text(encoding="utf-8").splitlines()) for p in package.rglob("*.py")
    }
    assert len(sizes) > 50
    over = {str(p): n for p, n in sorted(sizes.items()) if n >= LIMIT}
    assert not over, f"modules of {LIMIT} lines or more: {over}"
