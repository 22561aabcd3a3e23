"""Options and helpers shared by several commands: ``--arch``, ``--resolution``, ``--supernet``, export writing."""

from __future__ import annotations

import argparse
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from easnet_search import Arch, EASNet, EASNetSubnet
from easnet_search.cli.core import CommandError
from easnet_search.export import export_onnx
from easnet_search.openvino_ir import export_openvino
from easnet_search.stereo import parse_resolution

FORMATS: dict[str, str] = {".onnx": "onnx", ".safetensors": "safetensors", ".xml": "openvino"}  # suffix -> format


def parse_arch(text: str) -> Arch:
    """An ``Arch`` from ``--arch`` text; the ``ValueError`` names the option."""
    try:
        return Arch.parse(text)
    except ValueError as exc:
        raise ValueError(f"--arch: {exc}") from exc


def parse_resolution_option(text: str, option: str = "--resolution") -> tuple[int, int]:
    """``(H, W)`` from ``HxW`` text; the ``ValueError`` names the option."""
    try:
        return parse_resolution(text)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from exc


def non_negative(option: str, value: int) -> int:
    """``value``, or a ``ValueError`` naming ``option`` when it is negative."""
    if value < 0:
        raise ValueError(f"{option} must be >= 0, got {value}")
    return value


def check_suffix(option: str, path: str | None, suffix: str) -> None:
    """``ValueError`` unless ``path`` (when given) ends in ``suffix``."""
    if path is not None and Path(path).suffix.lower() != suffix:
        raise ValueError(f"{option} writes a {suffix} file; give a path ending in {suffix}, got {path!r}")


def resolve_format(output: str, fmt: str | None) -> str:
    """The export format: ``fmt`` if given (checked against a known suffix), else inferred from ``output``."""
    suffix = Path(output).suffix.lower()
    accepted = ", ".join(FORMATS)
    inferred = FORMATS.get(suffix)
    if fmt is None:
        if inferred is None:
            raise ValueError(
                f"cannot infer the export format from {output!r}: the suffix must be one of {accepted} "
                f"(or pass --format {{{','.join(FORMATS.values())}}})"
            )
        return inferred
    if fmt not in FORMATS.values():
        raise ValueError(f"unknown export format {fmt!r}; accepted formats: {sorted(FORMATS.values())}")
    if inferred is not None and inferred != fmt:
        raise ValueError(f"--format {fmt} disagrees with the output suffix {suffix!r} (which means {inferred})")
    if fmt == "safetensors" and suffix == ".json":
        raise ValueError(f"output {output!r} would be overwritten by its own .json sidecar; use a .safetensors name")
    return fmt


def load_supernet(path: str | None) -> EASNet:
    """The supernet in ``path``, else the shipped one; ``CommandError`` saying why when it cannot be loaded.

    There is no fallback to random weights: a sub-network of an untrained supernet is garbage.
    """
    try:
        return EASNet.load(path) if path is not None else EASNet.from_pretrained()
    except FileNotFoundError:
        raise CommandError(f"--supernet: no such file {path!r}") from None
    except (OSError, ValueError, RuntimeError) as exc:
        what = f"the supernet {path!r}" if path is not None else "the shipped supernet"
        raise CommandError(f"cannot load {what}: {exc}") from exc


def export_subnet(
    sub: EASNetSubnet,
    output: str,
    fmt: str,
    resolution: tuple[int, int],
    show_warnings: bool = False,
    precision: str = "float32",
    ir_variant: str | None = None,
) -> list[Path]:
    """Write ``sub`` as ONNX or OpenVINO IR at ``resolution``, or as safetensors (+ .json sidecar); the paths written.
    ``precision`` int8 quantizes an OpenVINO IR (the other formats are float32); ``ir_variant`` (an
    ``artifacts.table_ir_variant``: the graph a table was profiled on) decides the IR in its place."""
    if fmt not in WRITERS:
        raise ValueError(f"unknown export format {fmt!r}; accepted formats: {sorted(WRITERS)}")
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; accepted: {list(PRECISIONS)}")
    if precision != "float32" and fmt != "openvino":
        raise ValueError(f"--precision {precision} is an OpenVINO IR precision; {fmt} files are float32")
    with warnings.catch_warnings():
        if not show_warnings:  # the tracer's constant-shape warnings are expected for a fixed-size export
            warnings.simplefilter("ignore")
        if fmt == "openvino" and ir_variant is not None:
            from easnet_search.artifacts import write_ir

            return write_ir(sub, resolution, Path(output), ir_variant)
        return WRITERS[fmt](sub, Path(output), resolution, precision)


def _write_onnx(sub: EASNetSubnet, path: Path, resolution: tuple[int, int], precision: str) -> list[Path]:
    export_onnx(sub, path, resolution)
    return [path]


def _write_safetensors(sub: EASNetSubnet, path: Path, resolution: tuple[int, int], precision: str) -> list[Path]:
    sub.save(path)
    return [path, path.with_suffix(".json")]


def _write_openvino(sub: EASNetSubnet, path: Path, resolution: tuple[int, int], precision: str) -> list[Path]:
    return export_openvino(sub, path, resolution, precision)


#: precisions a file can be written in (bf16 is chosen when an IR is compiled, not stored in it)
PRECISIONS = ("float32", "int8")
#: export format -> writer(sub, path, resolution, precision) -> paths written
WRITERS: dict[str, Callable[[EASNetSubnet, Path, tuple[int, int], str], list[Path]]] = {
    "onnx": _write_onnx,
    "safetensors": _write_safetensors,
    "openvino": _write_openvino,
}


def add_arch_option(parser: argparse.ArgumentParser, default: str | None = None) -> None:
    """``--arch``: a preset, a JSON object or a JSON file."""
    parser.add_argument(
        "--arch",
        required=default is None,
        default=default,
        help='sub-network: a preset (L, M, S), a JSON object {"ks": [16], "e": [16], "d": [4], "s": int} '
        'or the path of a JSON file holding one (as is, or under "arch": the .json beside --save-weights\' file, '
        "a --json answer)" + (f" (default: {default})" if default else ""),
    )


def add_device_option(parser: argparse.ArgumentParser, required: bool = False) -> None:
    """``--device``: the device a command is for, named as the catalog resolves it (and as HTTP's ``device``)."""
    parser.add_argument(
        "--device",
        required=required,
        default=None,
        metavar="DEVICE",
        help="a latency table's name (see `easnet-search --list-devices`), its family (the name without -HxW), a "
        "device (cpu, cuda, cuda:N) or a table file" + ("" if required else "; default: the table for this CPU"),
    )


def add_resolution_option(parser: argparse.ArgumentParser, default: str | None = "540x960", help: str = "") -> None:
    """``--resolution HxW``."""
    shown = help or f"input resolution HxW (default: {default})"
    parser.add_argument("--resolution", default=default, help=shown)


def add_supernet_option(parser: argparse.ArgumentParser) -> None:
    """``--supernet PATH``, the input supernet."""
    parser.add_argument(
        "--supernet",
        default=None,
        metavar="PATH",
        help="supernet weights (EASNet.save safetensors file); default: the shipped supernet",
    )


def add_predictor_option(parser: argparse.ArgumentParser) -> None:
    """``--predictor PATH``: the accuracy predictor (``easnet accuracy-predictor fit``); default: the shipped one."""
    parser.add_argument(
        "--predictor",
        default=None,
        metavar="PATH",
        help="accuracy predictor JSON (easnet accuracy-predictor fit); default: the shipped one, fitted on the "
        "shipped supernet (another --supernet needs its own)",
    )


def add_objective_option(parser: argparse.ArgumentParser) -> None:
    """``--objective epe|bad3|d1``: the error on real scenes the answer minimises (its shipped predictor)."""
    from easnet_search.search.accuracy_target import OBJECTIVES

    parser.add_argument(
        "--objective",
        default="epe",
        choices=tuple(OBJECTIVES),
        help="the error minimised: epe (default; end-point error, px), bad3 (%% of pixels off by > 3 px, "
        "Middlebury's and ETH3D's reading) or d1 (KITTI's D1: > 3 px and > 5 %%); not with --predictor",
    )


def load_predictor(path: str | None, supernet: str | None, objective: str = "epe") -> Any:
    """The accuracy predictor in ``path`` (else the shipped one of ``objective``), checked to describe the supernet
    ``supernet`` (else the shipped one): ``PredictorMismatch`` (a ``ValueError`` saying how to make the right one)
    if not."""
    from easnet_search.io import sha256_file
    from easnet_search.search.predictor import AccuracyPredictor
    from easnet_search.supernet import pretrained_path

    if path is not None and objective != "epe":
        raise ValueError("--objective picks a shipped predictor: give --objective or --predictor, not both")
    predictor = AccuracyPredictor.open(path) if path is not None else AccuracyPredictor.for_objective(objective)
    if path is None and supernet is None:
        return predictor  # the shipped pair (tests/search/test_predictor.py keeps them matched)
    try:
        sha = sha256_file(supernet if supernet is not None else pretrained_path())
    except FileNotFoundError:
        raise CommandError(f"--supernet: no such file {supernet!r}") from None
    predictor.check_supernet(sha, f"--supernet {supernet}" if supernet is not None else "the shipped supernet")
    return predictor


def add_recalibrate_option(parser: argparse.ArgumentParser, default: int = 8) -> None:
    """``--recalibrate N``: BN recalibration batches of the deployment recipe."""
    parser.add_argument(
        "--recalibrate", type=int, default=default, help=f"BN recalibration batches (0: off; default {default})"
    )


def tqdm_phases() -> Callable[[str, float, float], None]:
    """A progress callback ``(phase, done, total)`` drawing one tqdm bar per phase."""
    from tqdm import tqdm

    bars: dict[str, Any] = {}

    def progress(phase: str, done: float, total: float) -> None:
        bar = bars.get(phase)
        if bar is None or bar.disable:  # a phase may come back (a profile in chunks): its bar goes on from done
            for other in bars.values():
                other.close()
            bar = bars[phase] = tqdm(total=total, initial=done, desc=phase, unit="job")
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    return progress


def print_rows(rows: Sequence[tuple[str, str]]) -> None:
    """Print ``key  value`` rows with the keys aligned."""
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
