"""Shared fixtures of the data tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from shared_data import missing_reason
from stereo_fakes import SAMPLE_DIR


@pytest.fixture
def sample_dir() -> Path:
    if not (SAMPLE_DIR / "disp.pfm").is_file():
        pytest.skip(missing_reason(SAMPLE_DIR, "the real Scene Flow pair"))
    return SAMPLE_DIR
