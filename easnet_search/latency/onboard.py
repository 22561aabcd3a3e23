"""``easnet onboard``: this machine's latency tables in minutes, by few-shot transfer from the shipped ones.

A designed sample of sub-networks is exported as a user gets them (``artifacts.write_ir``), compiled with
OpenVINO's default options and timed end to end at every run resolution, in interleaved rounds; ``transfer.fit_transfer`` adapts the
closest shipped tables' per-operation times to them; held-out sub-networks, measured the same way, validate
the result. Every round of measurements is written to a state file at once (atomically), so an interrupted run
resumes where it stopped. Only a validated family is written: tables (this machine's key in their meta, the transfer
and validation recorded), their resize costs and their Pareto fronts, into one folder that
``EASNET_TABLES_DIR`` makes this machine's default.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from easnet_search.arch import Arch
from easnet_search.io import atomic_write_bytes
from easnet_search.latency import machine
from easnet_search.latency.calibrate import validation_figures
from easnet_search.latency.onboard_export import Progress, compile_exported, export_all
from easnet_search.latency.onboard_plan import (
    BAR,
    RESOLUTIONS,
    OnboardingFailed,
    OnboardPlan,
    OnboardResult,
    design_archs,
    job_id,
    precisions_for,
    sample_plan,
    source_tables,
    table_name,
)
from easnet_search.latency.table import LatencyTable
from easnet_search.latency.transfer import Sample, TransferModel, fit_transfer
from easnet_search.stereo import format_resolution

if TYPE_CHECKING:
    from easnet_search.supernet import EASNet

__all__ = [
    "BAR",
    "RESOLUTIONS",
    "OnboardPlan",
    "OnboardResult",
    "OnboardState",
    "OnboardingFailed",
    "compile_exported",
    "design_archs",
    "onboard",
    "precisions_for",
    "sample_plan",
    "source_tables",
    "table_name",
]

log = logging.getLogger(__name__)

STATE_FILE = ".onboard-state"  # no .json: the catalog reads every DIR/*.json as a table
STATE_FORMAT = "easnet-onboard-state/2"  # 2: rounds (a job's runs appended round by round)


class OnboardState:
    """The measurements made so far, in ``DIR/.onboard-state`` (rewritten atomically after each round)."""

    def __init__(self, folder: Path, key: machine.MachineKey, plan: OnboardPlan) -> None:
        self.path = folder / STATE_FILE
        self.header = {"format": STATE_FORMAT, "machine_key": key.to_json(), "plan": plan.to_json()}
        self.measured: dict[str, dict[str, Any]] = {}
        self.resumed = 0
        if self.path.exists():
            try:
                doc = json.loads(self.path.read_text())
            except (OSError, ValueError) as exc:
                log.warning("%s is not readable (%s): starting over", self.path, exc)
                return
            if {k: doc.get(k) for k in self.header} == self.header and isinstance(doc.get("measured"), dict):
                self.measured = doc["measured"]
                self.resumed = len(self.measured)
            else:  # another machine or another plan: what it measured says nothing of this run
                log.warning("%s is of another machine or plan: starting over", self.path)

    def times(self, job_id: str) -> list[float]:
        """The timed runs of ``job_id`` so far (ms)."""
        return list(self.measured.get(job_id, {}).get("times", []))

    def add(self, records: dict[str, dict[str, Any]]) -> None:
        """Keep measurements (job id -> record), on disk at once."""
        self.measured.update(records)
        body = {**self.header, "measured": self.measured}
        atomic_write_bytes(self.path, (json.dumps(body, indent=1) + "\n").encode())


def _variant(dtype: str) -> str:
    from easnet_search.artifacts import ir_variant
    from easnet_search.quantize import KEEP

    return ir_variant("int8", "deformconv", KEEP) if dtype == "int8" else ir_variant("float32", "deformconv")


def run_measurements(net: EASNet, plan: OnboardPlan, state: OnboardState, progress: Progress | None = None) -> None:
    """Time every job of ``plan`` in ``plan.repetitions`` interleaved rounds, resuming what ``state`` holds.

    Every unfinished job is compiled (and warmed up) first; each round then runs each once, in a shuffled order.
    The EPYC VM's speed moves by up to 1.7x for tens of seconds at a time: runs of one sub-network in a row all
    land in one such spell, rounds spread every sub-network's runs over the whole run, so a spell weighs on all
    alike. The state is written after every round."""
    jobs = [(job_id(d, res, arch, role), d, res, arch, role) for d, res, arch, role in sample_plan(plan)]
    todo = [j for j in jobs if len(state.times(j[0])) < plan.repetitions]
    if not todo:
        return
    runs: dict[str, Callable[[], float]] = {}
    with tempfile.TemporaryDirectory(prefix="easnet-onboard-") as tmp:
        files: list[Path | None] = [None] * len(todo)
        if plan.export_workers > 1 and hasattr(net, "state_dict"):
            jobs_ = [(arch, res, _variant(dtype)) for _job, dtype, res, arch, _role in todo]
            files = list(export_all(net, jobs_, Path(tmp), plan.export_workers, progress))
        for i, (job, dtype, res, arch, _role) in enumerate(todo):
            runs[job] = compile_exported(net, arch, res, _variant(dtype), plan.warmup, files[i])
            if progress:
                progress("compiling", i + 1, len(todo))
    rng = np.random.default_rng(plan.seed + len(state.measured))
    times = {job: state.times(job) for job, *_ in todo}
    for r in range(min(len(t) for t in times.values()), plan.repetitions):
        for k in rng.permutation(len(todo)):
            job, _dtype, res, arch, role = todo[k]
            if len(times[job]) <= r:
                times[job].append(round(runs[job](), 3))
        state.add({job: _record(arch, times[job]) for job, _d, _res, arch, _role in todo})
        if progress:
            progress("timing rounds", r + 1, plan.repetitions)
    for job, _d, res, arch, role in todo:
        log.info("%s at %s (%s): %.1f ms", arch.summary(), format_resolution(res), role, state.measured[job]["ms"])


def _record(arch: Arch, times: list[float]) -> dict[str, Any]:
    return {"arch": arch.to_json(), "ms": statistics.median(times), "times": list(times)}


def round_levels(state: OnboardState) -> list[float]:
    """The machine's level in each round, 1 = its median: the median over sub-networks of a run / that
    sub-network's median run (every round runs every sub-network, so the level is common to all of them)."""
    rows = [m["times"] for m in state.measured.values() if m.get("times")]
    rounds = min((len(t) for t in rows), default=0)
    levels = [statistics.median(t[r] / statistics.median(t) for t in rows) for r in range(rounds)]
    mid = statistics.median(levels) if levels else 1.0
    return [lv / mid for lv in levels]


def _samples(plan: OnboardPlan, state: OnboardState, dtype: str, role: str) -> list[Sample]:
    """The measurements of ``dtype`` and ``role``: each sub-network's median over the rounds of its runs, each
    divided by its round's level (``round_levels``): what the machine runs at its median level."""
    levels = round_levels(state)
    out = []
    for d, res, arch, r in sample_plan(plan):
        if d == dtype and r == role:
            times = state.measured[job_id(d, res, arch, r)]["times"]
            ms = statistics.median(t / lv for t, lv in zip(times, levels)) if levels else statistics.median(times)
            out.append(Sample(arch, res, float(ms)))
    return out


def adapt_family(
    key: machine.MachineKey,
    plan: OnboardPlan,
    state: OnboardState,
    dtype: str,
    sources: dict[str, LatencyTable],
) -> tuple[dict[str, LatencyTable], TransferModel, dict[str, Any]]:
    """The adapted tables of ``dtype`` (by name), the transfer model, and the validation on held-out samples."""
    fit = _samples(plan, state, dtype, "fit")
    held = _samples(plan, state, dtype, "validate")
    model = fit_transfer(sources, fit)
    now = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    tables: dict[str, LatencyTable] = {}
    for res in plan.resolutions:
        res_name = format_resolution(res)
        source = sources[res_name]
        adapted = model.adapt(source, fit)
        mine = [s for s in held if s.resolution == res]
        predicted = [adapted.predict(s.arch) for s in mine]
        measured = [s.measured_ms for s in mine]
        validation = {
            **validation_figures(predicted, measured),
            "method": (
                f"held-out sub-networks, exported IR compiled with OpenVINO's default options, median of "
                f"{plan.repetitions} interleaved rounds, each run divided by its round's level"
            ),
            "round_levels": [round(lv, 4) for lv in round_levels(state)],
            "date": now,
            "samples": [
                {"arch": s.arch.to_json(), "predicted_ms": p, "measured_ms": s.measured_ms}
                for s, p in zip(mine, predicted)
            ],
        }
        name = table_name(key, dtype, res)
        meta = {
            **source.meta,
            "device_model": key.model,
            "machine_key": key.to_json(),
            "dtype": dtype,
            "backend_options": {**(source.meta.get("backend_options") or {}), "dtype": dtype},
            "threads": key.cores,
            "date": now,
            "onboarding": {"source": source.name, "transfer": model.to_json(), "plan": plan.to_json()},
        }
        for stale in ("fingerprint", "level", "profile_seconds", "chunks"):
            meta.pop(stale, None)
        if dtype != "int8":
            meta["backend_options"].pop("keep", None)
        table = LatencyTable(meta, adapted.entries, adapted.calibration, validation, name)
        tables[name] = table
    pooled_p = [s for t in tables.values() for s in t.validation["samples"]]  # type: ignore[index]
    pooled = validation_figures([s["predicted_ms"] for s in pooled_p], [s["measured_ms"] for s in pooled_p])
    return tables, model, pooled


def _drift(state: OnboardState) -> float:
    """How far the machine's level moved between rounds (``round_levels``): slowest / fastest round - 1, in %."""
    levels = round_levels(state)
    return 100 * (max(levels) / min(levels) - 1) if len(levels) > 1 else 0.0


def _spread(state: OnboardState) -> float:
    spreads = [(max(m["times"]) - min(m["times"])) / m["ms"] for m in state.measured.values() if m.get("times")]
    return 100 * statistics.median(spreads) if spreads else 0.0


def onboard(
    folder: str | Path,
    net: EASNet | None = None,
    plan: OnboardPlan | None = None,
    progress: Progress | None = None,
    fronts: bool = True,
    resize_repetitions: int = 15,
    clock: Callable[[], float] = time.perf_counter,
) -> OnboardResult:
    """Onboard this machine into ``folder``: measure (resuming what a state file there holds), adapt, validate,
    and, if the held-out sub-networks meet ``BAR``, write the tables, their resize costs and fronts. Raises
    ``OnboardingFailed`` (with the result) when they do not: the tables go to ``folder/rejected/`` instead."""
    from easnet_search.latency.catalog import TableCatalog
    from easnet_search.latency.folders import shipped_dir

    started = clock()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key0 = machine.this_machine("openvino" if plan is None else plan.backend)
    plan = plan if plan is not None else OnboardPlan(dtypes=precisions_for(key0))
    key = machine.this_machine(plan.backend)
    if net is None:
        from easnet_search.supernet import EASNet

        net = EASNet.from_pretrained()
    state = OnboardState(folder, key, plan)
    run_measurements(net, plan, state, progress)
    shipped = TableCatalog(shipped_dirs=[shipped_dir()]).entries()
    tables: dict[str, LatencyTable] = {}
    pooled: list[dict[str, Any]] = []
    per_table: dict[str, dict[str, Any]] = {}
    for dtype in plan.dtypes:
        sources = source_tables(shipped, plan.backend, dtype, plan.resolutions)
        adapted, model, _ = adapt_family(key, plan, state, dtype, sources)
        log.info("transfer of %s: %s", dtype, model.to_json())
        tables.update(adapted)
    for name, table in tables.items():
        v = table.validation or {}
        pooled += v.get("samples", [])
        per_table[name] = {k: v.get(k) for k in ("n", "within_10pct", "mape", "max_abs_pct", "kendall_tau")}
    validation = validation_figures([s["predicted_ms"] for s in pooled], [s["measured_ms"] for s in pooled])
    result = OnboardResult(
        folder,
        sorted(tables),
        validation,
        per_table,
        0.0,
        len(state.measured),
        state.resumed,
        False,
        _spread(state),
        _drift(state),
    )
    if validation["within_10pct"] < BAR:
        rejected = folder / "rejected"
        rejected.mkdir(exist_ok=True)
        for name, table in tables.items():
            table.save(rejected / f"{name}.json")
        result.seconds = clock() - started
        raise OnboardingFailed(result)
    final: dict[str, LatencyTable] = {}
    for i, (name, table) in enumerate(sorted(tables.items())):
        final[name] = _with_resize(table, net, resize_repetitions)
        if progress:
            progress("resize costs", i + 1, len(tables))
    for name, table in final.items():
        table.save(folder / f"{name}.json")
    if fronts:
        _build_fronts(final, folder / "fronts", progress)
    result.written = True
    result.seconds = clock() - started
    return result


def _with_resize(table: LatencyTable, net: EASNet, repetitions: int) -> LatencyTable:
    from easnet_search.latency.profile_resize import DEFAULT_CAMERAS, profile_resize

    run = table.resolution
    cameras = [c for c in DEFAULT_CAMERAS if c[0] >= run[0] and c[1] >= run[1] and c != run]
    if not cameras:
        return table
    return profile_resize(table, net, cameras, validate=0, repetitions=repetitions)


def _build_fronts(tables: dict[str, LatencyTable], folder: Path, progress: Progress | None) -> None:
    from easnet_search.search.front import FRONT_METHODS
    from easnet_search.search.front_store import save_front
    from easnet_search.search.predictor import AccuracyPredictor

    predictor = AccuracyPredictor.default()
    folder.mkdir(parents=True, exist_ok=True)
    for i, table in enumerate(tables.values()):
        for old in folder.glob(f"{table.name}-*.json"):  # a front of an earlier onboarding's entries
            old.unlink()
        # the one-seed sweep: 12 s a table on 2 cores, where the union's 77 s would take the run past 5 minutes
        # (`easnet front --device NAME -o DIR/fronts` builds the union later)
        save_front(FRONT_METHODS["evolution-sweep"](table, predictor), folder)
        if progress:
            progress("Pareto fronts", i + 1, len(tables))
