"""Shared fixtures of the data tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from stereo_fakes import SAMPLE_DIR


@pytest.fixture
def sample_dir() -> Path:
    if not (SAMPLE_DIR / "disp.pfm").is_file():
        pytest.skip(f"shared Scene Flow sample not present at {SAMPLE_DIR}")
    return SAMPLE_DIR
