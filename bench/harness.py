"""The shared harness of the bench scripts: timing rounds, the report writer, the real pair and common options.

Timing follows what every bench here has always done: each compared variant is prepared first, warmed up, then
timed in rounds that run every variant once in turn (alternation), in one process, so a VM whose speed drifts
biases none of them; the figure is the median per variant (``time.perf_counter``).

Every script writes its JSON through :func:`write_report`: atomically, with the command line, the machine (CPU
model, cores), the date, the git commit and the figures.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from easnet_search.io import atomic_write_bytes
from easnet_search.latency.machine import cpu_features

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results"
REPORT_SCHEMA = "easnet-bench-report"

Clock = Callable[[], float]


# --- timing --------------------------------------------------------------------------------------------------------


def time_call(fn: Callable[[], object], clock: Clock = time.perf_counter) -> float:
    """Seconds of one call of ``fn``."""
    t0 = clock()
    fn()
    return clock() - t0


def alternate(
    variants: Mapping[str, Callable[[], object]],
    rounds: int,
    warmup: int = 1,
    before: Callable[[str], None] | None = None,
    clock: Clock = time.perf_counter,
) -> dict[str, list[float]]:
    """Warm every variant up ``warmup`` times, then ``rounds`` rounds that each call every variant once, in order.

    Returns the seconds of every timed call per variant. ``before(name)`` runs untimed before each call of
    ``name`` (e.g. to switch a global code path), so switching costs nothing in the figures.
    """
    if rounds < 1 or warmup < 0:
        raise ValueError(f"rounds must be >= 1 and warmup >= 0, got {rounds} and {warmup}")
    for name, fn in variants.items():
        for _ in range(warmup):
            if before is not None:
                before(name)
            fn()
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(rounds):
        for name, fn in variants.items():
            if before is not None:
                before(name)
            times[name].append(time_call(fn, clock))
    return times


def medians(times: Mapping[str, Sequence[float]]) -> dict[str, float]:
    """The median of each variant's times."""
    return {name: statistics.median(t) for name, t in times.items()}


def ratios(values: Mapping[str, float], base: str) -> dict[str, float]:
    """Every value over the value of ``base``."""
    return {name: v / values[base] for name, v in values.items()}


def median_seconds(fn: Callable[[], object], rounds: int, warmup: int = 1) -> float:
    """Median seconds of ``fn`` alone over ``rounds`` calls after ``warmup`` calls."""
    return statistics.median(alternate({"fn": fn}, rounds, warmup)["fn"])


# --- the report ----------------------------------------------------------------------------------------------------


def cpu_model() -> str:
    """This machine's CPU model name, as latency tables record it (``easnet_search.latency.machine``)."""
    from easnet_search.latency.machine import machine_model

    return machine_model("cpu")


def machine() -> dict[str, Any]:
    """What describes the machine: CPU model, cores, architecture, Python and the versions of loaded libraries."""
    out: dict[str, Any] = {
        "cpu": cpu_model(),
        "cpu_features": list(cpu_features()),  # the kernels a backend picks: a model string hides them
        "cores": os.cpu_count(),
        "arch": platform.machine(),
        "python": platform.python_version(),
    }
    # only libraries the script already imported: the description must not load heavy ones itself
    for lib in ("torch", "onnxruntime", "openvino", "nncf"):
        module = sys.modules.get(lib)
        if module is not None and hasattr(module, "__version__"):
            out[lib] = module.__version__
    torch = sys.modules.get("torch")
    if torch is not None:
        out["torch_threads"] = torch.get_num_threads()
    return out


def git_commit(repo: Path = REPO) -> str | None:
    """The checkout's commit (with ``+dirty`` when tracked files under ``bench/`` or the package differ)."""
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True)
        if head.returncode != 0:
            return None
        diff = subprocess.run(
            ["git", "-C", str(repo), "diff", "--quiet", "HEAD", "--", "bench", "easnet_search"], capture_output=True
        )
    except OSError:  # no git here
        return None
    return head.stdout.strip() + ("+dirty" if diff.returncode == 1 else "")


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command that ran, as one would type it from the repository root."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0]) if argv else Path("?")
    try:
        script = script.resolve().relative_to(REPO)
    except ValueError:
        pass
    return shlex.join(["python", str(script), *argv[1:]])


def write_report(path: str | os.PathLike[str], figures: Any, argv: Sequence[str] | None = None) -> Path:
    """Write ``figures`` to ``path`` as JSON with the command line, machine, date and commit; atomically.

    The document is serialised before the file is touched, so a figure JSON cannot hold leaves the previous file
    as it was; the rename makes a reader see either the old file or the whole new one.
    """
    doc = {
        "schema": REPORT_SCHEMA,
        "command": command_line(argv),
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": machine(),
        "commit": git_commit(),
        "figures": figures,
    }
    data = (json.dumps(doc, indent=1, allow_nan=True) + "\n").encode()
    atomic_write_bytes(path, data)
    return Path(path)


def read_figures(path: str | os.PathLike[str]) -> Any | None:
    """The figures of a report :func:`write_report` wrote (None when there is no file), to resume a run."""
    p = Path(path)
    if not p.is_file():
        return None
    doc = json.loads(p.read_text())
    return doc["figures"] if isinstance(doc, dict) and doc.get("schema") == REPORT_SCHEMA else doc


# --- the real pair -------------------------------------------------------------------------------------------------


def real_pair(folder: str | os.PathLike[str] | None = None) -> list[dict[str, Any]]:
    """The real Scene Flow sample pair as a one-item list (the package's loader: ``$EASNET_SAMPLE_DIR``, else
    ``../shared/data/sceneflow-sample`` beside the checkout); its error says where it looked."""
    from easnet_search.data import SceneFlowSample

    return [SceneFlowSample(folder)[0]]


# --- options -------------------------------------------------------------------------------------------------------


def parse_presets(text: str) -> list[str]:
    """``"L,M,S"`` or ``"LMS"`` -> ``["L", "M", "S"]`` (checked against the known presets)."""
    from easnet_search import Arch

    names = [n.strip().upper() for n in (text.split(",") if "," in text else list(text)) if n.strip()]
    for n in names:
        Arch.preset(n)  # fail early on an unknown name
    return names


def parse_resolutions(text: str) -> list[tuple[int, int]]:
    """``"270x480,540x960"`` -> ``[(270, 480), (540, 960)]``."""
    from easnet_search.stereo import parse_resolution

    return [parse_resolution(r) for r in text.split(",") if r.strip()]


def add_presets(parser: argparse.ArgumentParser, default: str = "L,M,S") -> None:
    """``--presets`` (comma-separated or letters: ``L,M,S`` or ``LMS``)."""
    parser.add_argument("--presets", type=parse_presets, default=parse_presets(default), help=f"default {default}")


def add_resolutions(parser: argparse.ArgumentParser, default: str, name: str = "--resolutions") -> None:
    """``--resolutions`` (comma-separated HxW)."""
    parser.add_argument(name, type=parse_resolutions, default=parse_resolutions(default), help=f"default {default}")


def add_rounds(parser: argparse.ArgumentParser, rounds: int = 5, warmup: int = 1) -> None:
    """``--rounds`` (timed alternating rounds) and ``--warmup`` (untimed calls of each variant first)."""
    parser.add_argument("--rounds", type=int, default=rounds, help=f"timed alternating rounds (default {rounds})")
    parser.add_argument("--warmup", type=int, default=warmup, help=f"untimed calls per variant first ({warmup})")


def add_json(parser: argparse.ArgumentParser, default: str | None = None) -> None:
    """``--json PATH``: where the report goes (default: none, or ``default`` under ``bench/results``)."""
    parser.add_argument(
        "--json", default=default, help="write the report here" + (f" (default {default})" if default else "")
    )


def add_sample_dir(parser: argparse.ArgumentParser) -> None:
    """``--sample-dir``: the folder of the real pair (default ``$EASNET_SAMPLE_DIR`` or ``../shared``)."""
    parser.add_argument("--sample-dir", default=None, help="folder of the real pair (left.png, right.png, disp.pfm)")


Command = tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], object]]


def run_commands(description: str, commands: Mapping[str, Command], argv: Sequence[str] | None = None) -> object:
    """Parse ``argv`` with one sub-command per entry of ``commands`` (help, add its options, run) and run it."""
    parser = argparse.ArgumentParser(description=description)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (help_text, add, _) in commands.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add(p)
    args = parser.parse_args(argv)
    return commands[args.command][2](args)
