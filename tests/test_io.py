"""Safetensors files written byte for byte from their content (a rebuild gets the same sha256)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from safetensors.torch import load

from easnet_search.io import atomic_write_bytes, fsync_file, safetensors_bytes

TENSORS = {
    "b.weight": torch.randn(3, 4),
    "a.index": torch.arange(5),
    "c.half": torch.randn(2).bfloat16(),
    "d.flag": torch.tensor(True),
    "e.empty": torch.zeros(0, 3),
}


def test_the_bytes_depend_on_the_content_only_and_read_back() -> None:
    data = safetensors_bytes(TENSORS, {"z": "1", "format": "x"})
    again = safetensors_bytes(dict(reversed(list(TENSORS.items()))), {"format": "x", "z": "1"})
    assert data == again
    back = load(data)
    assert set(back) == set(TENSORS) and all(torch.equal(back[k], TENSORS[k]) for k in TENSORS)
    assert safetensors_bytes(TENSORS, {"format": "y", "z": "1"}) != data


def test_an_unsupported_dtype_is_named() -> None:
    with pytest.raises(ValueError, match="complex"):
        safetensors_bytes({"x": torch.zeros(2, dtype=torch.complex64)})


def test_a_file_written_without_fsync_is_flushed_later_and_a_missing_one_is_named(tmp_path: Path) -> None:
    path = tmp_path / "record.json"
    atomic_write_bytes(path, b"{}", durable=False)
    fsync_file(path)
    assert path.read_bytes() == b"{}"
    with pytest.raises(FileNotFoundError):
        fsync_file(tmp_path / "gone.json")
