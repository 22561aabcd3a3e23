"""Onboarding's sample as a user runs it: each sub-network exported as an IR file (by worker processes), compiled
with OpenVINO's default options, and a call that times one inference."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from easnet_search.arch import Arch
from easnet_search.latency.timing import time_runs

if TYPE_CHECKING:
    from easnet_search.quantize import QuantizeRecipe
    from easnet_search.supernet import EASNet

#: ``(progress phase, done, total)``
Progress = Callable[[str, int, int], None]


def compile_exported(
    net: EASNet, arch: Arch, resolution: tuple[int, int], variant: str, warmup: int, xml: Path | None = None
) -> Callable[[], float]:
    """``arch``'s exported IR (``variant``) at ``resolution`` as a user runs it: written to a file (or ``xml``,
    written already by ``export_all``), read back, compiled with OpenVINO's default options, ``warmup`` untimed
    calls made; returns a call that times one inference (ms)."""
    run = _compiled_run(net, arch, resolution, variant, xml)
    for _ in range(warmup):
        run()
    return lambda: time_runs(run, 1)[0]


def _compiled_run(
    net: EASNet, arch: Arch, resolution: tuple[int, int], variant: str, xml: Path | None = None
) -> Callable[[], object]:
    if xml is not None:
        return compiled_call(xml, resolution)
    with tempfile.TemporaryDirectory(prefix="easnet-onboard-") as tmp:
        xml = Path(tmp) / "model.xml"
        _write(net, arch, resolution, variant, xml)
        return compiled_call(xml, resolution)  # compiled before the folder goes: the call needs no file


def compiled_call(xml: Path, resolution: tuple[int, int]) -> Callable[[], object]:
    """One inference of the IR ``xml`` compiled with OpenVINO's default options, as a user runs the exported
    file, on a fixed random pair at ``resolution``."""
    import openvino as ov

    core = ov.Core()
    compiled = core.compile_model(core.read_model(str(xml)), "CPU")
    request = compiled.create_infer_request()
    gen = np.random.default_rng(0)
    feeds = [gen.standard_normal((1, 3, *resolution), dtype=np.float32) for _ in range(2)]
    return lambda: request.infer(feeds)


def _write(net: EASNet, arch: Arch, resolution: tuple[int, int], variant: str, xml: Path) -> None:
    from easnet_search import openvino_ir
    from easnet_search.artifacts import parse_ir_variant, write_ir

    sub = net.extract(arch, recalibrate=None).eval()  # timing: the statistics do not matter
    precision, deform, keep = parse_ir_variant(variant)
    if precision not in openvino_ir.QUANTIZED:
        write_ir(sub, resolution, xml, variant)
        return
    # the INT8 graph of the deployment recipe, calibrated on one scene without bias correction: the same nodes
    # where the same FakeQuantize sit, so the same latency, in 10 s instead of 75 s at 540x960 (on the EPYC)
    model = openvino_ir.quantize_subnet(sub, resolution, timing_recipe(keep), deform=deform).model
    openvino_ir.save_ir(model, xml)


def timing_recipe(keep: tuple[str, ...] | None) -> QuantizeRecipe:
    """The deployment recipe (``keep``: the types it leaves in float) with the least calibration: its graph."""
    from easnet_search.quantize import QuantizeRecipe

    recipe = QuantizeRecipe() if keep is None else QuantizeRecipe(keep_types=tuple(keep))
    return replace(recipe, samples=1, bias_correction=False)


# the supernet of an export worker process
_EXPORTER: dict[str, Any] = {}


def _init_exporter(state: dict[str, Any]) -> None:
    import torch

    from easnet_search.supernet import EASNet

    torch.set_num_threads(1)
    net = EASNet()
    net.load_state_dict(state)
    _EXPORTER["net"] = net.eval()


def _export_one(item: tuple[int, dict, tuple[int, int], str, str]) -> tuple[int, str]:
    index, arch_json, resolution, variant, folder = item
    xml = Path(folder) / f"job{index}.xml"
    _write(_EXPORTER["net"], Arch.from_json(arch_json), resolution, variant, xml)
    return index, str(xml)


def export_all(
    net: EASNet,
    jobs: list[tuple[Arch, tuple[int, int], str]],
    folder: Path,
    workers: int,
    progress: Progress | None = None,
) -> list[Path]:
    """Each ``(arch, resolution, variant)`` of ``jobs`` exported as an IR file into ``folder`` by ``workers``
    processes (tracing the export runs on one core; the cores are idle until the timing starts)."""
    import multiprocessing as mp

    items = [(i, a.to_json(), res, v, str(folder)) for i, (a, res, v) in enumerate(jobs)]
    out: list[Path] = [folder] * len(jobs)
    ctx = mp.get_context("spawn")  # fresh interpreters: no forked torch thread pools
    with ctx.Pool(workers, initializer=_init_exporter, initargs=(net.state_dict(),)) as pool:
        for done, (i, xml) in enumerate(pool.imap_unordered(_export_one, items)):
            out[i] = Path(xml)
            if progress:
                progress("exporting", done + 1, len(items))
    return out
