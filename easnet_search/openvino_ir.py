"""OpenVINO: the exported ONNX graph read into OpenVINO, compiled for this CPU, and saved as IR (``.xml`` + ``.bin``).

OpenVINO's ONNX reader has no ``DeformConv`` (ONNX opset 19); ``deform_conv_extension`` maps it to OpenVINO's own
``DeformableConvolution`` (opset 8) with ``bilinear_interpolation_pad=True``: corners outside the image read as zero,
the semantics of ``ops/deform_conv.py`` and of ONNX. The model is read through the frontend API, not
``openvino.convert_model``, so no telemetry client is ever started.
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from easnet_search.export import subnet_onnx
from easnet_search.io import atomic_write_bytes
from easnet_search.latency.entry import QUANTIZED_DTYPES
from easnet_search.quantize import QuantizeRecipe, QuantizeReport, calibration_inputs, quantize_model
from easnet_search.stereo import check_resolution
from easnet_search.subnet import EASNetSubnet

log = logging.getLogger(__name__)

#: our dtype names -> OpenVINO's ``INFERENCE_PRECISION_HINT`` (for int8: what runs between the quantized operations)
PRECISIONS = {"float32": "f32", "bfloat16": "bf16", "int8": "f32"}
#: the precisions whose graph is quantized (``easnet_search.quantize``) before it is compiled (the catalog's too)
QUANTIZED = QUANTIZED_DTYPES


class OpenVinoUnavailable(RuntimeError):
    """The ``openvino`` package is not installed or has no CPU plugin."""


def _openvino() -> Any:
    try:
        import openvino
    except ImportError as exc:  # pragma: no cover - openvino is a dependency; this names the fix if it is missing
        raise OpenVinoUnavailable("the OpenVINO backend needs the openvino package: pip install openvino") from exc
    return openvino


def deform_conv_extension() -> Any:
    """A conversion extension turning ONNX ``DeformConv`` into OpenVINO's ``DeformableConvolution`` (+ bias)."""
    _openvino()
    import openvino.opset8 as ops8
    import openvino.opset13 as ops
    from openvino.frontend import ConversionExtension

    def convert(node: Any) -> list:
        n = node.get_input_size()
        x, weight, offset = node.get_input(0), node.get_input(1), node.get_input(2)
        pads = list(node.get_attribute("pads", [0, 0, 0, 0]))
        y = ops8.deformable_convolution(
            x,
            offset,
            weight,
            strides=list(node.get_attribute("strides", [1, 1])),
            pads_begin=pads[:2],
            pads_end=pads[2:],
            dilations=list(node.get_attribute("dilations", [1, 1])),
            mask=node.get_input(4) if n > 4 else None,
            group=node.get_attribute("group", 1),
            deformable_group=node.get_attribute("offset_group", 1),
            bilinear_interpolation_pad=True,
        )
        if n > 3:
            shape = ops.constant(np.array([1, -1, 1, 1], dtype=np.int64))
            y = ops.add(y, ops.reshape(node.get_input(3), shape, special_zero=False))
        return [y.output(0)]

    return ConversionExtension("DeformConv", convert)


def read_onnx(model: bytes | str | os.PathLike[str]) -> Any:
    """An ``openvino.Model`` from ONNX bytes or an ``.onnx`` path."""
    _openvino()
    from openvino.frontend import FrontEndManager

    frontend = FrontEndManager().load_by_framework("onnx")
    frontend.add_extension(deform_conv_extension())
    if isinstance(model, bytes):
        # the ONNX frontend reads files; large weights make an in-memory stream unreliable across versions
        with tempfile.TemporaryDirectory(prefix="easnet-ov-") as tmp:
            path = Path(tmp) / "model.onnx"
            path.write_bytes(model)
            return frontend.convert(frontend.load(str(path)))
    return frontend.convert(frontend.load(str(model)))


def compile_model(model: Any, dtype: str = "float32", threads: int = 0) -> Any:
    """``model`` compiled for the CPU with the latency hint at ``dtype``'s inference precision."""
    ov = _openvino()
    if dtype not in PRECISIONS:
        raise ValueError(f"unknown dtype {dtype!r} for OpenVINO; accepted: {sorted(PRECISIONS)}")
    config: dict[str, Any] = {"PERFORMANCE_HINT": "LATENCY", "INFERENCE_PRECISION_HINT": PRECISIONS[dtype]}
    if threads:
        config["INFERENCE_NUM_THREADS"] = threads
    if dtype in QUANTIZED and not any(op.get_type_name() == "FakeQuantize" for op in model.get_ops()):
        raise ValueError(f"a {dtype} model is quantized first (easnet_search.quantize); this one holds no FakeQuantize")
    core = ov.Core()
    if dtype == "bfloat16" and "BF16" not in core.get_property("CPU", "OPTIMIZATION_CAPABILITIES"):
        raise ValueError("this CPU has no bf16 support in OpenVINO (OPTIMIZATION_CAPABILITIES lacks BF16); use float32")
    return core.compile_model(model, "CPU", config)


def save_ir(model: Any, xml_path: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write ``model`` as IR beside ``xml_path`` (``.xml`` and ``.bin``), each file atomically; returns both paths."""
    ov = _openvino()
    xml = Path(xml_path)
    if xml.suffix != ".xml":
        raise ValueError(f"an OpenVINO IR path ends in .xml, got {str(xml)!r}")
    binary = xml.with_suffix(".bin")
    with tempfile.TemporaryDirectory(prefix="easnet-ov-", dir=xml.parent) as tmp:
        # weights stay fp32: bf16 is a choice made when compiling, not baked into the file
        ov.save_model(model, str(Path(tmp) / "model.xml"), compress_to_fp16=False)
        atomic_write_bytes(binary, (Path(tmp) / "model.bin").read_bytes())
        atomic_write_bytes(xml, (Path(tmp) / "model.xml").read_bytes())
    return xml, binary


def load_ir(xml_path: str | os.PathLike[str]) -> Any:
    """Read an IR written by ``save_ir`` (or ``easnet export --format openvino``)."""
    ov = _openvino()
    return ov.Core().read_model(str(xml_path))


class OpenVinoSubnet:
    """An extracted sub-network compiled with OpenVINO, called like the torch one: ``(left, right) -> [B, H, W]``.

    The graph has the fixed input size it was exported at; ``arch`` is kept so evaluation code can report it.
    """

    def __init__(self, compiled: Any, arch: Any) -> None:
        """Wrap ``compiled`` (from ``compile_model``) running ``arch``."""
        self.compiled = compiled
        self.arch = arch
        self._request = compiled.create_infer_request()

    @classmethod
    def from_subnet(
        cls, sub: Any, resolution: tuple[int, int], dtype: str = "float32", threads: int = 0, deform: str = "deformconv"
    ) -> OpenVinoSubnet:
        """Export ``sub`` (an ``EASNetSubnet``) at ``resolution`` (``deform``: the deformable convolutions' form),
        quantize it when ``dtype`` is int8, and compile it."""
        return cls(compile_model(subnet_model(sub, resolution, dtype, deform), dtype, threads), sub.arch)

    def eval(self) -> OpenVinoSubnet:
        """No-op (a compiled graph is always in inference mode); here so evaluation code can call it."""
        return self

    def __call__(self, left: Any, right: Any) -> Any:
        """Disparity of a normalised pair (torch tensors in, a torch tensor out)."""
        import torch

        out = self._request.infer([left.detach().float().numpy(), right.detach().float().numpy()])
        return torch.from_numpy(np.array(out[self.compiled.output(0)]))


def subnet_model(
    sub: Any,
    resolution: tuple[int, int],
    dtype: str = "float32",
    deform: str = "deformconv",
    keep: tuple[str, ...] | None = None,
) -> Any:
    """The ``openvino.Model`` of ``sub`` at ``resolution``: the exported graph, quantized for an int8 ``dtype``
    (``keep``: the operation types left in floating point; None: the shipped recipe's)."""
    if dtype not in PRECISIONS:
        raise ValueError(f"unknown dtype {dtype!r} for OpenVINO; accepted: {sorted(PRECISIONS)}")
    if dtype in QUANTIZED:
        recipe = QuantizeRecipe() if keep is None else QuantizeRecipe(keep_types=tuple(keep))
        return quantize_subnet(sub, resolution, recipe, deform=deform).model
    return read_onnx(subnet_onnx(sub, resolution, deform))


def quantize_subnet(
    sub: Any, resolution: tuple[int, int], recipe: QuantizeRecipe | None = None, deform: str = "deformconv"
) -> QuantizeReport:
    """The INT8 OpenVINO model of ``sub`` (an extracted ``EASNetSubnet``) at ``resolution`` (``deform``: the
    deformable convolutions' export form)."""
    recipe = recipe or QuantizeRecipe()
    model = read_onnx(subnet_onnx(sub, resolution, deform))
    return quantize_model(model, calibration_inputs(resolution, recipe.samples, recipe.seed), recipe)


def export_openvino(
    module: EASNetSubnet,
    path: str | os.PathLike[str],
    resolution: tuple[int, int] = (540, 960),
    precision: str = "float32",
    deform: str = "deformconv",
) -> list[Path]:
    """Write ``module`` as OpenVINO IR (``path`` ``.xml`` + its ``.bin``): the ONNX graph read into OpenVINO, fp32
    weights (bf16 or f32 is chosen when the model is compiled), quantized first when ``precision`` is int8;
    ``deform``: the deformable convolutions' form (``ops.deform_conv.EXPORT_FORMS``). The paths written."""
    if not isinstance(module, EASNetSubnet):
        raise ValueError(
            f"export_openvino takes an extracted sub-network (EASNet.extract(arch)), got {type(module).__name__}"
        )
    if Path(path).suffix != ".xml":
        raise ValueError(f"an OpenVINO IR is written as NAME.xml (+ NAME.bin), got {str(path)!r}")
    h, w = check_resolution(resolution)
    written = save_ir(subnet_model(module, (h, w), precision, deform), path)
    log.info("exported %s at %dx%d to %s (OpenVINO IR, %s)", module.arch.summary(), h, w, path, precision)
    return list(written)
