"""The one artifact builder for OpenVINO IR: which graph a table's latencies are of, and writing that graph.

A table's predictions are of the graph it was profiled on: an OpenVINO table's is the exported ONNX graph read
into OpenVINO, quantized with its recipe for an int8 table (``backend_options.keep``: the operation types kept
in float). ``table_ir_variant`` names that graph as a string (the service's cache keys hold it) and
``write_ir`` writes it; ``easnet-search --export-openvino``, the service's builds and ``easnet onboard``'s
measurements all go through them, so the file handed out is the one whose latency was promised.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

#: the IR variant of a float table profiled with the default deformable-convolution form
DEFAULT_IR = "float32:deformconv"


def ir_variant(precision: str, deform: str, keep: Sequence[str] | None = None) -> str:
    """The IR variant string of ``precision`` and ``deform`` (with ``keep``, the types an int8 graph keeps in float)."""
    return f"{precision}:{deform}" if keep is None else f"{precision}:{deform}:{'+'.join(str(t) for t in keep)}"


def parse_ir_variant(variant: str) -> tuple[str, str, tuple[str, ...] | None]:
    """``ir_variant``'s arguments back from its string (``keep`` None when the variant names none)."""
    precision, deform, *kept = variant.split(":")
    return precision, deform, tuple(t for t in kept[0].split("+") if t) if kept else None


def table_ir_variant(meta: Mapping[str, Any]) -> str | None:
    """The IR variant of the graph a table with ``meta`` was profiled on; None for a table of another backend
    (bf16 is chosen at compile time, so a bf16 table's IR is float32; an int8 table is quantized as it was
    profiled: its ``backend_options.keep``, else the shipped recipe's)."""
    if str(meta.get("backend", "")).lower() != "openvino":
        return None
    options = meta.get("backend_options") or {}
    deform = str(options.get("deform", "deformconv"))
    if meta.get("dtype") != "int8":
        return ir_variant("float32", deform)
    from easnet_search.quantize import KEEP

    keep = options.get("keep")
    return ir_variant("int8", deform, KEEP if keep is None else keep)


def ir_model(sub: Any, resolution: tuple[int, int], variant: str = DEFAULT_IR) -> Any:
    """The ``openvino.Model`` of ``sub`` (an extracted sub-network) at ``resolution`` in ``variant``."""
    from easnet_search import openvino_ir

    precision, deform, keep = parse_ir_variant(variant)
    return openvino_ir.subnet_model(sub, resolution, precision, deform, keep)


def write_ir(
    sub: Any, resolution: tuple[int, int], xml_path: str | os.PathLike[str], variant: str = DEFAULT_IR
) -> list[Path]:
    """Write ``sub``'s IR in ``variant`` at ``resolution`` as ``xml_path`` (+ ``.bin``), atomically; the paths."""
    from easnet_search import openvino_ir

    if Path(xml_path).suffix != ".xml":
        raise ValueError(f"an OpenVINO IR is written as NAME.xml (+ NAME.bin), got {str(xml_path)!r}")
    return list(openvino_ir.save_ir(ir_model(sub, resolution, variant), xml_path))
