"""Which machine this is: the CPU model or CUDA device name tables record in ``meta.device_model``, and the two
rules built on it (a table profiled on this machine's model wins a lookup; only a CPU table of this CPU model can
be timed here)."""

from __future__ import annotations

import platform
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import Any


def device_kind(device: Any) -> str:
    """``"cpu"`` or ``"cuda"`` of a ``meta.device`` value such as ``cuda:0``."""
    return str(device).split(":")[0]


@cache
def machine_model(kind: str) -> str:
    """This machine's CPU model (from /proc/cpuinfo) or CUDA device name, as tables record it in ``device_model``."""
    if kind == "cuda":
        try:
            import torch

            return torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no CUDA device"
        except Exception:  # no usable CUDA: no table is "profiled here"
            return "no CUDA device"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def device_model(device: str) -> str:
    """The model of ``device`` (``cpu``, ``cuda``, ``cuda:N``) on this machine, for a table being profiled."""
    if device.startswith("cuda") and device != "cuda":
        import torch

        return torch.cuda.get_device_name(torch.device(device))
    return machine_model(device_kind(device))


def profiled_here(meta: Mapping[str, Any]) -> bool:
    """Whether a table with ``meta`` was profiled on this machine's model of its device."""
    return meta.get("device_model") == machine_model(device_kind(meta.get("device")))


def measurable_here(meta: Mapping[str, Any]) -> bool:
    """Whether this process can time a table with ``meta`` (calibrate it, check the machine): a CPU table of this
    CPU model."""
    return meta.get("device") == "cpu" and profiled_here(meta)
