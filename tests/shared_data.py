"""The project's shared data beside the clone (``../shared``): the authors' reference numbers, the architecture
document and the real Scene Flow pair. Tests that need them skip with one reason saying what is missing and why."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared"


def missing_reason(path: Path, what: str) -> str:
    """Why a test that needs ``path`` (``what`` it holds) does not run here."""
    return (
        f"{what} not found at {path}: it is part of ../shared, the data kept beside the clone rather than in it "
        "(CI provides it; for the real pair, EASNET_SAMPLE_DIR may point elsewhere)"
    )


def needs(path: Path, what: str) -> pytest.MarkDecorator:
    """A ``skipif`` mark for a test that needs ``path``."""
    return pytest.mark.skipif(not path.exists(), reason=missing_reason(path, what))
