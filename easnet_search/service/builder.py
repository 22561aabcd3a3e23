"""The service's builder: extract a sub-network and write its safetensors, its ONNX export and (for OpenVINO
tables) its IR into a cache folder (``SubnetBuilder``; ``build_pool`` runs it in worker processes, the default)."""

from __future__ import annotations

import hashlib
import threading
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from easnet_search import artifacts
from easnet_search.arch import Arch

if TYPE_CHECKING:
    from torch import nn

    from easnet_search.latency.table import LatencyTable
    from easnet_search.subnet import EASNetSubnet
    from easnet_search.supernet import EASNet

WEIGHTS_FILE = "weights.safetensors"
ONNX_FILE = "model.onnx"
#: the OpenVINO IR of an answer for an OpenVINO table (the graph its latencies were measured with)
IR_XML_FILE = "model.xml"
#: the OpenVINO IR variant (``artifacts.ir_variant``) read from the served ONNX file itself
DEFAULT_IR = artifacts.DEFAULT_IR
IR_BIN_FILE = "model.bin"
#: /2: BN recalibration runs channels-last, so weights differ from /1's in their last bits
ARTIFACT_FORMAT = "easnet-service-artifact/2"


def state_dict_sha256(net: nn.Module) -> str:
    """SHA-256 over a module's state dict (names, dtypes, shapes and bytes, in name order)."""
    import torch

    h = hashlib.sha256()
    for name, tensor in sorted(net.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(dtype=torch.uint8).numpy().tobytes())
    return h.hexdigest()


class SubnetBuilder:
    """Extract a sub-network (BN-recalibrated), write its safetensors and its ONNX export into a folder."""

    def __init__(self, net: EASNet, recalibrate: int) -> None:
        self.net = net
        self.recalibrate = recalibrate
        self._export_lock = threading.Lock()  # torch.onnx.export keeps module-level state: one export at a time

    def __call__(
        self,
        arch: Arch,
        resolution: tuple[int, int],
        folder: Path,
        run_resolution: tuple[int, int] | None = None,
        openvino: str | None = None,
        on_weights: Callable[[], None] | None = None,
    ) -> None:
        """Write ``folder/weights.safetensors`` (+ ``.json``) and ``folder/model.onnx`` for ``arch``, taking a
        ``resolution`` pair (run at ``run_resolution`` inside when given); with ``openvino`` (an IR variant,
        ``"<precision>:<deform form>"``), its IR too. ``on_weights()`` is called once the weights are written."""
        sub = self.weights(arch, folder, run_resolution)
        if on_weights is not None:
            on_weights()
        self.exports(sub, resolution, folder, openvino)

    def calibrate(self, table: LatencyTable, repetitions: int = 3) -> tuple[LatencyTable, dict[str, Any]]:
        """``table`` recalibrated in this process (``easnet onboard --quick``), and the report's figures."""
        from easnet_search.latency.calibrate import calibrate_table

        report = calibrate_table(table, self.net, repetitions=repetitions)
        return report.table, report.figures()

    def weights(self, arch: Arch, folder: Path, run_resolution: tuple[int, int] | None = None) -> EASNetSubnet:
        """Extract ``arch`` (BN-recalibrated) and write ``folder/weights.safetensors``; the sub-network."""
        sub: EASNetSubnet = self.net.extract(arch, self.recalibrate).eval().running_at(run_resolution)
        sub.save(folder / WEIGHTS_FILE)
        return sub

    def exports(
        self, sub: EASNetSubnet, resolution: tuple[int, int], folder: Path, openvino: str | None = None
    ) -> None:
        """Write ``folder/model.onnx`` of ``sub`` at ``resolution`` and, with ``openvino``, its IR."""
        from easnet_search.export import export_onnx

        with self._export_lock, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the tracer's constant-shape warnings are expected at a fixed size
            export_onnx(sub, folder / ONNX_FILE, resolution)
        if not openvino:
            return
        from easnet_search import openvino_ir

        if openvino == DEFAULT_IR:  # read from the very ONNX file served beside it
            openvino_ir.save_ir(openvino_ir.read_onnx((folder / ONNX_FILE).read_bytes()), folder / IR_XML_FILE)
            return
        with self._export_lock, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            artifacts.write_ir(sub, resolution, folder / IR_XML_FILE, openvino)
