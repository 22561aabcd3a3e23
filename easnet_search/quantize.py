"""INT8 sub-networks: post-training quantization of an extracted sub-network's OpenVINO graph with NNCF.

The graph is the one ``easnet export --format openvino`` writes (BN folded, fixed input size). NNCF inserts
``FakeQuantize`` nodes before the convolutions and matrix products, with ranges measured on calibration inputs;
OpenVINO's CPU plugin then runs those operations on 8-bit integers and the rest (deformable convolution, the
soft-argmax regression, the warp, the resizes) in the precision it is compiled at. The calibration inputs are the
deployment recipe's synthetic scenes (``deploy.recalibration_batches``) rendered at the graph's own size, so nothing
is read or downloaded. ``KEEP`` names what stays in floating point, chosen by measurement (BENCHMARKS.md,
"INT8").
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

#: calibration scenes per quantization (NNCF's statistics and its bias correction both pass over them)
CALIBRATION_SAMPLES = 16
#: operation types kept in floating point (BENCHMARKS.md "INT8", measured on the real pair): the residual and branch
#: additions (quantized too, EASNet-S at 270x480 ran 5 % slower) and the depthwise convolutions, which OpenVINO's
#: CPU plugin ran 3.4x slower quantized than in f32 on a CPU without 8-bit dot products (S: 0.67-0.72x the f32
#: time with them kept, 0.80-0.85x without). Latency tables record the set they were profiled with.
KEEP: tuple[str, ...] = ("Add", "GroupConvolution")


class QuantizationUnavailable(RuntimeError):
    """The ``nncf`` package is not installed."""


def _nncf() -> Any:
    # NNCF's telemetry client is never started: nothing here talks to the network (NNCF reads NNCF_CI for that)
    os.environ.setdefault("NNCF_CI", "1")
    try:
        import nncf
    except ImportError as exc:  # pragma: no cover - nncf is a dependency; this names the fix if it is missing
        raise QuantizationUnavailable("INT8 needs the nncf package: pip install nncf") from exc
    # NNCF reports every node it leaves out at INFO: a quantization is one line here (quantize_model's)
    nncf.set_log_level(max(logging.WARNING, log.getEffectiveLevel()))
    return nncf


@dataclass(frozen=True)
class QuantizeRecipe:
    """How a sub-network is quantized: calibration scenes, what stays in floating point, NNCF's preset."""

    samples: int = CALIBRATION_SAMPLES
    keep_types: tuple[str, ...] = KEEP  #: OpenVINO operation types left unquantized
    keep_patterns: tuple[str, ...] = ()  #: regular expressions of node names left unquantized (e.g. a module's)
    #: NNCF ``QuantizationPreset``: "mixed" (asymmetric activations: the LeakyReLU outputs are one-sided; with the
    #: symmetric "performance" EPE moved by +0.21 px on EASNet-S at 270x480) or "performance"
    preset: str = "mixed"
    fast_bias_correction: bool = True
    #: False: no bias correction at all (the values only: the graph, and so its latency, is the same)
    bias_correction: bool = True
    seed: int = 7  #: the calibration scenes' seed (the deployment recipe's)

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise ValueError(f"INT8 calibration needs at least 1 scene, got {self.samples}")
        if self.preset not in ("performance", "mixed"):
            raise ValueError(f"unknown NNCF preset {self.preset!r}; accepted: 'performance', 'mixed'")


@dataclass
class QuantizeReport:
    """A quantized ``openvino.Model`` and what making it cost."""

    model: Any
    seconds: float
    recipe: QuantizeRecipe
    fake_quantize_nodes: int = 0
    kept: dict[str, int] = field(default_factory=dict)  #: kept operation type -> count in the graph


def calibration_inputs(resolution: tuple[int, int], samples: int, seed: int = 7) -> list[list[np.ndarray]]:
    """``samples`` normalised ``[left, right]`` pairs at ``resolution``: the deployment recipe's synthetic scenes."""
    from easnet_search.deploy import recalibration_batches

    out: list[list[np.ndarray]] = []
    for left, right in recalibration_batches(samples, batch_size=1, crop=tuple(resolution), seed=seed, scene=None):
        out.append([left.numpy().astype(np.float32), right.numpy().astype(np.float32)])
    return out


def fold_constants(model: Any) -> Any:
    """``model`` with its constant subgraphs folded, in place: the exported graph computes shapes at run time
    (``ShapeOf``, ``If`` on them), which a fixed-size graph does not need and NNCF would walk through."""
    from openvino import passes

    manager = passes.Manager()
    manager.register_pass(passes.ConstantFolding())
    manager.run_passes(model)
    return model


def quantize_model(model: Any, inputs: Sequence[Sequence[np.ndarray]], recipe: QuantizeRecipe) -> QuantizeReport:
    """``model`` (an ``openvino.Model`` of a sub-network) quantized to INT8 on ``inputs``."""
    nncf = _nncf()
    t0 = time.perf_counter()
    model = fold_constants(model)
    keep = recipe.keep_types or recipe.keep_patterns
    ignored = (
        nncf.IgnoredScope(types=list(recipe.keep_types), patterns=list(recipe.keep_patterns), validate=False)
        if keep
        else None
    )
    # NNCF draws its progress bars on stdout, which is the JSON of ``--json`` commands: they go to stderr
    with contextlib.redirect_stdout(sys.stderr):
        quantized = _quantize(nncf, model, inputs, recipe, ignored)
    seconds = time.perf_counter() - t0
    types = [op.get_type_name() for op in quantized.get_ops()]
    kept = {t: types.count(t) for t in recipe.keep_types if t in types}
    report = QuantizeReport(quantized, seconds, recipe, types.count("FakeQuantize"), kept)
    log.info("quantized to INT8 in %.1f s: %d FakeQuantize nodes", seconds, report.fake_quantize_nodes)
    return report


def _quantize(
    nncf: Any, model: Any, inputs: Sequence[Sequence[np.ndarray]], recipe: QuantizeRecipe, ignored: Any
) -> Any:
    preset = {"performance": nncf.QuantizationPreset.PERFORMANCE, "mixed": nncf.QuantizationPreset.MIXED}
    return nncf.quantize(
        model,
        nncf.Dataset(list(inputs)),
        preset=preset[recipe.preset],
        subset_size=len(inputs),
        fast_bias_correction=recipe.fast_bias_correction,
        ignored_scope=ignored,
        advanced_parameters=None
        if recipe.bias_correction
        else nncf.AdvancedQuantizationParameters(disable_bias_correction=True),
    )
