"""Anything that turns a stereo pair into a disparity, behind one call: an arch of the supernet (a preset, JSON, a
``sub.json``), a saved sub-network (``.safetensors``), an exported ONNX graph (``.onnx``) or OpenVINO IR (``.xml``).

Exported graphs have a fixed input size: they run at it whatever the pair's size (the pair resized to it, the
disparity resized back with its values rescaled), as a torch network runs at the resolution it is asked for.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from easnet_search.arch import _PRESETS, Arch
from easnet_search.stereo import check_resolution

__all__ = ["MODEL_FILES", "StereoRunner", "load_runner", "runner_label"]

log = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]
#: a normalised ``[1, 3, h, w]`` pair -> ``[1, h, w]`` disparity at the same size
PairFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
#: the supernet to extract an arch from: the network, its file, a function loading it, or None (the shipped one)
SupernetLike = Any


@dataclass
class StereoRunner:
    """A disparity function with what reports say about it; ``predict`` runs it at the right size."""

    #: what a report calls it: EASNet-L, EASNet <arch id>, or the file's name
    name: str
    fn: PairFn
    #: torch, onnx or openvino
    kind: str
    arch: Arch | None = None
    #: the fixed input ``(H, W)`` of an exported graph; None: any size
    fixed: tuple[int, int] | None = None

    def run_size(self, resolution: tuple[int, int] | None, size: tuple[int, int]) -> tuple[int, int]:
        """The size the network runs at for a pair of ``size``: the graph's own, else ``resolution``, else ``size``."""
        return self.fixed or (tuple(resolution) if resolution is not None else tuple(size))  # type: ignore[return-value]

    def predict(
        self, left: torch.Tensor, right: torch.Tensor, resolution: tuple[int, int] | None = None
    ) -> torch.Tensor:
        """Disparity ``[B, H, W]`` of a normalised pair at the pair's own size, the network run at ``run_size``."""
        from easnet_search.evaluate import predict_disparity

        size = (int(left.shape[-2]), int(left.shape[-1]))
        with torch.inference_mode():
            return predict_disparity(self.fn, left, right, self.run_size(resolution, size))  # type: ignore[arg-type]


def runner_label(arch: Arch) -> str:
    """``EASNet-L`` for a preset, else ``EASNet`` and the arch's short id."""
    preset = next((name for name in _PRESETS if Arch.preset(name) == arch), None)
    return f"EASNet-{preset}" if preset else f"EASNet {arch.id[:8]}"


def _supernet(supernet: SupernetLike) -> Any:
    from easnet_search.supernet import EASNet

    if supernet is None:
        return EASNet.from_pretrained()
    if isinstance(supernet, EASNet):
        return supernet
    if isinstance(supernet, (str, os.PathLike)):
        return EASNet.load(supernet)
    return supernet()  # a loader (the CLI's, which turns a bad file into its own error)


def _torch_runner(module: torch.nn.Module, name: str | None = None) -> StereoRunner:
    module.eval()
    arch = getattr(module, "arch", None)
    label = name or (runner_label(arch) if isinstance(arch, Arch) else type(module).__name__)
    return StereoRunner(label, module, "torch", arch if isinstance(arch, Arch) else None)


def _static_size(shape: Any, path: Path) -> tuple[int, int]:
    """``(H, W)`` of a graph input ``[1, 3, H, W]``; ``ValueError`` when it is not a fixed pair input."""
    dims = list(shape)
    if len(dims) != 4 or not all(isinstance(d, int) and d > 0 for d in dims[2:]):
        raise ValueError(f"{path}: expected inputs of fixed shape [1, 3, H, W] (easnet export), got {dims}")
    return check_resolution((int(dims[2]), int(dims[3])))


def _onnx_runner(path: Path, **_: Any) -> StereoRunner:
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.log_severity_level = 3
    try:
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types for a damaged or foreign graph
        raise ValueError(f"{path}: cannot load the ONNX graph: {exc}") from exc
    inputs = session.get_inputs()
    if len(inputs) != 2:
        raise ValueError(f"{path}: expected a stereo graph with two inputs (left, right), got {len(inputs)}")
    fixed = _static_size(inputs[0].shape, path)
    names = [i.name for i in inputs]

    def run(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        feeds = {names[0]: left.float().numpy(), names[1]: right.float().numpy()}
        return torch.from_numpy(np.asarray(session.run(None, feeds)[0]))

    return StereoRunner(path.name, run, "onnx", None, fixed)


def _openvino_runner(path: Path, dtype: str = "float32", **_: Any) -> StereoRunner:
    from easnet_search.openvino_ir import OpenVinoSubnet, compile_model, load_ir

    if not path.with_suffix(".bin").is_file():
        raise FileNotFoundError(f"{path}: the IR's weights {path.with_suffix('.bin')} are missing")
    try:
        model = load_ir(path)
    except RuntimeError as exc:  # OpenVINO reports a damaged IR as a RuntimeError
        raise ValueError(f"{path}: cannot read the OpenVINO IR: {exc}") from exc
    if len(model.inputs) != 2:
        raise ValueError(f"{path}: expected a stereo graph with two inputs (left, right), got {len(model.inputs)}")
    shape = model.inputs[0].get_partial_shape()
    fixed = _static_size(shape.to_shape() if shape.is_static else [str(d) for d in shape], path)
    return StereoRunner(path.name, OpenVinoSubnet(compile_model(model, dtype), None), "openvino", None, fixed)


def _safetensors_runner(path: Path, **_: Any) -> StereoRunner:
    from easnet_search.subnet import load_subnet

    return _torch_runner(load_subnet(path))


#: a model file's suffix -> its loader (path, **options) -> runner
MODEL_FILES: dict[str, Callable[..., StereoRunner]] = {
    ".onnx": _onnx_runner,
    ".xml": _openvino_runner,
    ".safetensors": _safetensors_runner,
}


def load_runner(
    model: StereoRunner | Arch | torch.nn.Module | PathLike,
    supernet: SupernetLike = None,
    recalibrate: int | None = 8,
    dtype: str = "float32",
) -> StereoRunner:
    """A runner for ``model``: a runner (as is), an ``Arch`` (extracted from ``supernet`` with ``recalibrate``
    BN batches), a torch module (an extracted sub-network), a model file (``MODEL_FILES``; ``dtype``: an IR's
    compiled precision) or text ``Arch.parse`` reads (a preset, a JSON object, a JSON file)."""
    if isinstance(model, StereoRunner):
        return model
    if isinstance(model, torch.nn.Module):
        return _torch_runner(model)
    if isinstance(model, (str, os.PathLike)) and not isinstance(model, Arch):
        path = Path(model)
        loader = MODEL_FILES.get(path.suffix.lower())
        if loader is not None:
            if not path.is_file():
                raise FileNotFoundError(f"no such model file: {path}")
            log.info("loading %s (%s)", path, path.suffix)
            return loader(path, dtype=dtype)
        try:
            model = Arch.parse(str(model))
        except ValueError as exc:
            raise ValueError(f"{exc}, nor a model file ({', '.join(MODEL_FILES)})") from None
    if not isinstance(model, Arch):
        raise ValueError(f"cannot run {type(model).__name__}: expected an Arch, a module, a model file or arch text")
    sub = _supernet(supernet).extract(model, recalibrate).eval()
    return _torch_runner(sub)
