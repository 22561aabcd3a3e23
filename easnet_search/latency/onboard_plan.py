"""What ``easnet onboard`` measures and makes: the precisions for a machine, the designed sample of sub-networks
per run resolution (fitted on and held out), the tables it starts from, the names of those it makes, and its
result."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from easnet_search.arch import REFINE_CHOICES, SCALE_CHOICES, Arch
from easnet_search.latency import machine
from easnet_search.latency.entry import TableEntry, is_quantized
from easnet_search.latency.table import LatencyTable
from easnet_search.stereo import format_resolution

#: the validation bar: the share of held-out sub-networks within +/-10 %
BAR = 0.9
#: the run resolutions onboarded: every size the run-resolution search and the service offer
RESOLUTIONS: tuple[tuple[int, int], ...] = ((270, 480), (360, 640), (540, 960))


def precisions_for(key: machine.MachineKey) -> tuple[str, ...]:
    """What OpenVINO runs fastest here: bf16 only where the CPU has bf16 hardware (else float32), and INT8 too
    where VNNI or AMX makes it pay."""
    features = set(key.features)
    first = "bfloat16" if features & {"avx512_bf16", "amx_bf16"} else "float32"
    return (first, "int8") if features & {"avx512_vnni", "amx_int8"} else (first,)


@dataclass(frozen=True)
class OnboardPlan:
    """What one onboarding measures: per run resolution, the sub-networks fitted on and held out."""

    backend: str = "openvino"
    dtypes: tuple[str, ...] = ("float32",)
    resolutions: tuple[tuple[int, int], ...] = RESOLUTIONS
    #: per resolution "HxW": sub-networks the transfer is fitted on
    fit: dict[str, int] = field(default_factory=lambda: {"270x480": 8, "360x640": 3, "540x960": 3})
    #: per resolution "HxW": held-out sub-networks that validate it
    validate: dict[str, int] = field(default_factory=lambda: {"270x480": 4, "360x640": 3, "540x960": 3})
    #: untimed calls after compiling: OpenVINO runs a new graph's first call slow (25-60 %; ~40 % on the EPYC); the
    #: rounds' own runs come after every other sub-network's, so one is enough
    warmup: int = 1
    #: processes exporting the sample before it is compiled and timed (the export traces on one core)
    export_workers: int = 2
    #: interleaved rounds: timed runs per sub-network, each in a round that runs every sub-network once
    repetitions: int = 5
    seed: int = 0

    def to_json(self) -> dict[str, Any]:
        """The plan as the state file and the tables record it."""
        return {
            "backend": self.backend,
            "dtypes": list(self.dtypes),
            "resolutions": [format_resolution(r) for r in self.resolutions],
            "fit": self.fit,
            "validate": self.validate,
            "warmup": self.warmup,
            "repetitions": self.repetitions,
            "seed": self.seed,
        }


def design_archs(n: int, seed: int, presets: Sequence[str] = ("L", "S")) -> list[Arch]:
    """``n`` sub-networks spread over the space: the ``presets``, then random ones whose scale count and
    refinement depth cycle through every combination (so each group of operations varies)."""
    archs = [Arch.preset(p) for p in presets][:n]
    rng = np.random.default_rng(seed)
    combos = [(s, r) for r in REFINE_CHOICES for s in SCALE_CHOICES]
    rng.shuffle(combos)
    i = 0
    while len(archs) < n:
        s, r = combos[i % len(combos)]
        drawn = Arch.sample(rng)
        archs.append(Arch(ks=drawn.ks, e=drawn.e, d=drawn.d, s=int(s), r=int(r)).canonical())
        i += 1
    return archs


def sample_plan(plan: OnboardPlan) -> list[tuple[str, tuple[int, int], Arch, str]]:
    """Every measurement of ``plan`` as ``(dtype, resolution, arch, role)``, interleaved over resolutions so that
    a drifting machine weighs on none alone; role ``fit`` or ``validate`` (held out: never fitted on)."""
    jobs: list[tuple[str, tuple[int, int], Arch, str]] = []
    for dtype in plan.dtypes:
        per_res = []
        for k, res in enumerate(plan.resolutions):
            name = format_resolution(res)
            fit = design_archs(plan.fit.get(name, 0), plan.seed + 17 * k)
            held = design_archs(plan.validate.get(name, 0), plan.seed + 1000 + 17 * k, presets=("M",))
            per_res.append([(dtype, res, a, "fit") for a in fit] + [(dtype, res, a, "validate") for a in held])
        for i in range(max(len(p) for p in per_res)):
            jobs += [p[i] for p in per_res if i < len(p)]
    return jobs


def job_id(dtype: str, resolution: tuple[int, int], arch: Arch, role: str) -> str:
    """The state file's key of one measurement."""
    return f"{dtype}|{format_resolution(resolution)}|{role}|{arch.id}"


def table_name(key: machine.MachineKey, dtype: str, resolution: tuple[int, int]) -> str:
    """``cpu-<model>-<features>-<cores>c-<backend>-<dtype>-HxW``: a name that says which machine it is of."""
    model = "".join(c if c.isalnum() else "-" for c in key.model.lower()).strip("-")
    model = "-".join(p for p in model.split("-") if p and p not in ("r", "tm", "processor", "cpu"))
    flags = "-".join(f.replace("_", "") for f in key.features) or "noavx2"
    short = {"float32": "fp32", "bfloat16": "bf16", "int8": "int8"}[dtype]
    return f"cpu-{model}-{flags}-{key.cores}c-{key.backend}-{short}-{format_resolution(resolution)}"


def source_tables(
    entries: Sequence[TableEntry], backend: str, dtype: str, resolutions: Sequence[tuple[int, int]]
) -> dict[str, LatencyTable]:
    """Per run resolution ``"HxW"``, the shipped table a transfer starts from: of ``backend``, quantized as
    ``dtype`` is, from the family covering most of ``resolutions``, then the closest machine key, then name."""
    wanted = {tuple(r) for r in resolutions}
    quantized = dtype == "int8"
    families: dict[str, list[TableEntry]] = {}
    for e in entries:
        meta = e.table.meta
        if meta.get("backend") == backend and is_quantized(e.table) == quantized and e.resolution in wanted:
            families.setdefault(e.family, []).append(e)
    if not families:
        raise ValueError(f"no {backend} table to transfer from at {sorted(format_resolution(r) for r in wanted)}")

    def rank(name: str) -> tuple:
        group = families[name]
        return (-len({e.resolution for e in group}), min(machine.key_distance(e.table.meta) for e in group), name)

    best = families[min(families, key=rank)]
    have = {tuple(e.resolution): e.table for e in best}
    out = {format_resolution(r): t for r, t in have.items()}
    for res in sorted(wanted - set(have)):  # e.g. the EPYC INT8 family: 270x480 and 540x960, no 360x640
        out[format_resolution(res)] = interpolated_table(list(have.values()), res)  # type: ignore[arg-type]
    return out


def interpolated_table(tables: Sequence[LatencyTable], resolution: tuple[int, int]) -> LatencyTable:
    """A source table at ``resolution`` from a family's tables at others: each operation's time interpolated
    (or extrapolated) log-linearly in the pixel count between the two nearest resolutions (the transfer then
    fits its level at ``resolution`` from the samples there); from one table alone, scaled by the pixels."""

    def pixels(t: LatencyTable) -> int:
        return t.resolution[0] * t.resolution[1]

    target = resolution[0] * resolution[1]
    near = sorted(tables, key=lambda t: (abs(math.log(pixels(t) / target)), pixels(t)))[:2]
    lo, hi = sorted(near, key=pixels)
    span = math.log(pixels(hi) / pixels(lo)) if len(near) == 2 else 0.0
    w = math.log(target / pixels(lo)) / span if span else 0.0

    def value(name: str, a: float, b: float) -> float:
        if not name.endswith("_ms"):
            return a
        if span == 0.0 or a <= 0 or b <= 0:
            return a * target / pixels(lo)
        return math.exp((1 - w) * math.log(a) + w * math.log(b))

    entries = {
        key: {name: value(name, v, hi.entries.get(key, entry).get(name, v)) for name, v in entry.items()}
        for key, entry in lo.entries.items()
    }
    meta = {**lo.meta, "resolution": list(resolution), "interpolated_from": [t.name for t in near]}
    return LatencyTable(meta, entries, name=f"{lo.name}@{format_resolution(resolution)}")


@dataclass
class OnboardResult:
    """What an onboarding wrote (or would have), with its validation and timings."""

    folder: Path
    tables: list[str]
    validation: dict[str, Any]
    per_table: dict[str, dict[str, Any]]
    seconds: float
    measured: int
    resumed: int
    written: bool
    spread_pct: float  #: median over sub-networks of (slowest - fastest run) / median run, in %
    drift_pct: float = 0.0  #: how far the machine's level moved between rounds (slowest / fastest round - 1, %)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "folder": str(self.folder),
            "tables": self.tables,
            "validation": self.validation,
            "per_table": self.per_table,
            "seconds": round(self.seconds, 1),
            "measured": self.measured,
            "resumed": self.resumed,
            "written": self.written,
            "spread_pct": round(self.spread_pct, 1),
            "drift_pct": round(self.drift_pct, 1),
        }


class OnboardingFailed(RuntimeError):
    """The measured tables do not hold on this machine (validation under the bar): nothing was written."""

    def __init__(self, result: OnboardResult) -> None:
        v = result.validation
        super().__init__(
            f"{100 * v['within_10pct']:.0f} % of {v['n']} held-out sub-networks within +/-10 % (bar "
            f"{100 * BAR:.0f} %); runs spread {result.spread_pct:.0f} %"
        )
        self.result = result
