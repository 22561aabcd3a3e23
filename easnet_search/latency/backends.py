"""Execution backends a latency table is profiled on: the way a deployed sub-network runs there.

A backend turns a module and example inputs into a zero-argument callable that runs it once and returns when
the result is ready (on CUDA it synchronises), so a timer can wrap it. The same ``prepare`` serves a piece of
the network and a whole extracted sub-network, which is what lets the sum of pieces match the whole.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import torch
from torch import nn

from easnet_search.export import onnx_bytes

log = logging.getLogger(__name__)

DTYPES: dict[str, torch.dtype] = {"float32": torch.float32, "bfloat16": torch.bfloat16}

RunOnce = Callable[[], object]


class Backend(Protocol):
    """Something that can run a module the way it is deployed."""

    name: str
    device: str
    dtype: str

    def prepare(self, module: nn.Module, inputs: tuple[torch.Tensor, ...]) -> RunOnce:
        """A callable running ``module(*inputs)`` once (synchronised)."""
        ...

    def threads(self) -> int:
        """Threads the backend computes with."""
        ...


def check_device(device: str) -> str:
    """``cpu`` or ``cuda`` / ``cuda:N`` (present on this machine), else a ``ValueError`` saying what is accepted."""
    if device == "cpu":
        return device
    if device == "cuda" or (device.startswith("cuda:") and device[5:].isdigit()):
        if not torch.cuda.is_available():
            raise ValueError(f"device {device!r}: CUDA is not available on this machine (torch {torch.__version__})")
        index = int(device[5:]) if ":" in device else 0
        if index >= torch.cuda.device_count():
            raise ValueError(f"device {device!r}: only {torch.cuda.device_count()} CUDA device(s) here")
        return f"cuda:{index}"
    raise ValueError(f"unknown device {device!r}; accepted: cpu, cuda, cuda:N")


def check_dtype(dtype: str) -> str:
    """A dtype name from ``DTYPES``, else a ``ValueError``."""
    if dtype not in DTYPES:
        raise ValueError(f"unknown dtype {dtype!r}; accepted: {sorted(DTYPES)}")
    return dtype


def _synchronize(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize(device)


@dataclass(frozen=True)
class TorchBackend:
    """Eager PyTorch: eval, no_grad, channels_last, bf16 through autocast (loss-free parts stay fp32)."""

    device: str = "cpu"
    dtype: str = "float32"
    channels_last: bool = True
    name: str = "torch"

    def __post_init__(self) -> None:
        check_device(self.device)
        check_dtype(self.dtype)

    def _input(self, x: torch.Tensor) -> torch.Tensor:
        x = x.to(self.device)
        if self.channels_last and x.dim() == 4:
            x = x.contiguous(memory_format=torch.channels_last)
        return x

    def prepare(self, module: nn.Module, inputs: tuple[torch.Tensor, ...]) -> RunOnce:
        """Move ``module`` and ``inputs`` to the device (channels_last) and return a synchronised single run."""
        module = module.eval().to(self.device)
        if self.channels_last:
            module = module.to(memory_format=torch.channels_last)
        xs = tuple(self._input(x) for x in inputs)
        device_type = self.device.split(":")[0]
        autocast = self.dtype != "float32"
        dtype = DTYPES[self.dtype]
        device = self.device

        def run() -> object:
            with torch.no_grad(), torch.autocast(device_type, dtype=dtype, enabled=autocast):
                out = module(*xs)
            _synchronize(device)
            return out

        return run

    def threads(self) -> int:
        """Intra-op threads of torch on the CPU (on CUDA, what feeds the GPU)."""
        return torch.get_num_threads()


@dataclass(frozen=True)
class OnnxRuntimeBackend:
    """onnxruntime on the graph ``torch.onnx.export`` writes (as ``easnet export`` does), fp32 only."""

    device: str = "cpu"
    dtype: str = "float32"
    intra_op_threads: int = 0  # 0: onnxruntime's default (one per physical core)
    #: onnxruntime's CPU memory arena keeps ~1.2 GB per 540x960 session alive between runs; a profile holds dozens
    #: of sessions at once, so it runs with the arena off (measured: ~8 % slower per run for EASNet-L)
    mem_arena: bool = False
    name: str = "onnxruntime"

    def __post_init__(self) -> None:
        if self.dtype != "float32":
            raise ValueError(f"the onnxruntime backend profiles float32 graphs only, got dtype {self.dtype!r}")
        if self.device != "cpu" and not self.device.startswith("cuda"):
            raise ValueError(f"unknown device {self.device!r}; accepted: cpu, cuda, cuda:N")

    def _providers(self) -> list:
        import onnxruntime as ort

        if self.device == "cpu":
            return ["CPUExecutionProvider"]
        if "CUDAExecutionProvider" not in ort.get_available_providers():
            raise ValueError(f"device {self.device!r}: this onnxruntime build has no CUDAExecutionProvider")
        index = int(self.device.split(":")[1]) if ":" in self.device else 0
        return [("CUDAExecutionProvider", {"device_id": index})]

    def session(self, model: bytes):  # noqa: ANN201 - onnxruntime.InferenceSession
        """An inference session on ``model`` with this backend's options."""
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = self.intra_op_threads
        options.enable_cpu_mem_arena = self.mem_arena
        options.log_severity_level = 3
        return ort.InferenceSession(model, options, providers=self._providers())

    def prepare(self, module: nn.Module, inputs: tuple[torch.Tensor, ...]) -> RunOnce:
        """Export ``module`` at ``inputs``' shapes, open a session, return a single run."""
        sess = self.session(onnx_bytes(module, inputs))
        feeds = {i.name: x.numpy() for i, x in zip(sess.get_inputs(), inputs)}

        def run() -> object:
            return sess.run(None, feeds)

        return run

    def threads(self) -> int:
        """Intra-op threads the sessions use."""
        return self.intra_op_threads or (os.cpu_count() or 1)


@dataclass(frozen=True)
class OpenVinoBackend:
    """OpenVINO on the exported ONNX graph (``easnet_search.openvino_ir``), CPU, latency hint, f32, bf16 or int8.

    One compiled model and infer request per prepared module, reused for every run, as a deployment keeps them.
    ``deform`` is the form the deformable convolutions are exported in (``ops.deform_conv.EXPORT_FORMS``); int8
    quantizes each prepared graph with NNCF on its own example inputs (an operation's INT8 time does not depend on
    the ranges the calibration finds, only on which operations are quantized).
    """

    device: str = "cpu"
    dtype: str = "float32"
    threads_hint: int = 0  # 0: OpenVINO's choice for the latency hint (the physical cores)
    deform: str = "deformconv"
    #: int8: the operation types kept in floating point (None: ``quantize.KEEP``, written out so the table says)
    keep: tuple[str, ...] | None = None
    name: str = "openvino"

    def __post_init__(self) -> None:
        from easnet_search import openvino_ir
        from easnet_search.ops.deform_conv import EXPORT_FORMS
        from easnet_search.quantize import KEEP

        if self.device != "cpu":
            raise ValueError(f"the openvino backend profiles the CPU only, got device {self.device!r}; accepted: cpu")
        if self.dtype not in openvino_ir.PRECISIONS:
            raise ValueError(f"unknown dtype {self.dtype!r} for openvino; accepted: {sorted(openvino_ir.PRECISIONS)}")
        if self.deform not in EXPORT_FORMS:
            raise ValueError(f"unknown deformable-conv form {self.deform!r}; accepted: {list(EXPORT_FORMS)}")
        if self.dtype in openvino_ir.QUANTIZED:  # a table's JSON gives a list
            object.__setattr__(self, "keep", tuple(str(t) for t in (KEEP if self.keep is None else self.keep)))

    def prepare(self, module: nn.Module, inputs: tuple[torch.Tensor, ...]) -> RunOnce:
        """Export ``module`` at ``inputs``' shapes (quantized for int8), compile it, return one synchronous inference."""
        from easnet_search import openvino_ir
        from easnet_search.ops.deform_conv import export_form

        with export_form(self.deform):
            model = openvino_ir.read_onnx(onnx_bytes(module, inputs))
        if self.dtype in openvino_ir.QUANTIZED:
            from easnet_search.quantize import QuantizeRecipe, quantize_model

            example = [x.numpy() for x in inputs]
            recipe = QuantizeRecipe(samples=2, keep_types=self.keep or ())
            model = quantize_model(model, [example, example], recipe).model
        compiled = openvino_ir.compile_model(model, self.dtype, self.threads_hint)
        request = compiled.create_infer_request()
        feeds = [x.numpy() for x in inputs]

        def run() -> object:
            return request.infer(feeds)

        return run

    def threads(self) -> int:
        """Threads OpenVINO computes with."""
        return self.threads_hint or (os.cpu_count() or 1)


BACKENDS: dict[str, type] = {"torch": TorchBackend, "onnxruntime": OnnxRuntimeBackend, "openvino": OpenVinoBackend}


def make_backend(name: str, device: str = "cpu", dtype: str = "float32", **options: object) -> Backend:
    """The backend registered as ``name`` (``options``: its other fields); a ``ValueError`` lists the accepted ones."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; accepted: {sorted(BACKENDS)}")
    return BACKENDS[name](device=device, dtype=dtype, **options)


#: backend options that change the graph a table was measured on (and so must be reproduced when it is used)
GRAPH_OPTIONS = ("deform", "keep")


def table_backend(meta: dict, dtype: str | None = None) -> Backend:
    """The backend a table's ``meta`` was profiled on, with the options that define its graph (``dtype``: another)."""
    cls = BACKENDS.get(meta.get("backend", ""))
    stored = meta.get("backend_options") or {}
    fields = getattr(cls, "__dataclass_fields__", {})
    options = {k: stored[k] for k in GRAPH_OPTIONS if k in stored and k in fields}
    return make_backend(meta["backend"], meta["device"], dtype or meta["dtype"], **options)
