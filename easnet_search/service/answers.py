"""The one operation behind ``POST /subnet``: route -> ``subnet_record`` -> ``search.find.subnet_for`` (the
catalog and the fronts, the rule of the CLI and ``easnet_search.lookup_subnet`` too) -> the answer, stored, whose
files are built once, behind it (``answer_files.answer``)."""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from easnet_search.arch import Arch
from easnet_search.artifacts import table_ir_variant
from easnet_search.latency.entry import TableEntry
from easnet_search.latency.family import TableFamily
from easnet_search.search.find import subnet_for
from easnet_search.service.answer_files import FileWork, answer, stored_or_pending
from easnet_search.service.builder import ARTIFACT_FORMAT, DEFAULT_IR
from easnet_search.service.cache import ArtifactCache, MemoLRU
from easnet_search.service.offload import BuildTracker, Offload
from easnet_search.service.services import Services
from easnet_search.stereo import format_resolution

if TYPE_CHECKING:
    from easnet_search.latency.catalog import TableCatalog

log = logging.getLogger(__name__)

#: the fields of ``SubnetChoice.to_json`` an answer run at its camera's resolution leaves out of its id
LOWERED_FIELDS = ("run_resolution", "resize_ms")
#: the fields an id never depends on: they follow from the table (in the id as its variant), this server (its
#: machine, its predictor; a bad3 or d1 objective is added back) and the camera and run resolutions (in the id)
NOT_IN_ID = ("latency_source", "profiled_on", "objective", "max_disparity_px")
#: memos of tables are bounded: uploads replaced many times must not grow them for ever
MEMO_TABLES = 256


def artifact_key(
    arch: Arch,
    supernet_id: str,
    resolution: tuple[int, int],
    recalibrate: int,
    run_resolution: tuple[int, int] | None = None,
    openvino: str | None = None,
    threads: int | None = None,
) -> str:
    """The cache key of a built sub-network: everything its files' bytes depend on."""
    # the run resolution only when lowered, so a network run at its camera's keeps its key; the IR variant only
    # for OpenVINO tables' answers; the builds' torch thread count when known (the weights' last bits depend on it)
    payload = f"{ARTIFACT_FORMAT}|{arch.id}|{supernet_id}|{format_resolution(resolution)}|recalibrate={recalibrate}"
    if threads is not None:
        payload += f"|threads={threads}"
    if run_resolution is not None and tuple(run_resolution) != tuple(resolution):
        payload += f"|run={format_resolution(run_resolution)}"
    if openvino:  # the default variant keeps the key it had before variants existed
        payload += "|openvino-ir" if openvino == DEFAULT_IR else f"|openvino-ir={openvino}"
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


def wants_openvino_ir(entry: TableEntry) -> str | None:
    """The OpenVINO IR variant answers for ``entry``'s table ship (``artifacts.table_ir_variant``: the graph the
    table was profiled on), None for none."""
    return table_ir_variant(getattr(entry.table, "meta", None) or {})


@dataclass(frozen=True)
class Plan:
    """What the answer for one (tables, camera, budget) is, worked out once and memoised: the chosen
    sub-network, the cache key of its files, the answer's record (before the state of its files) and what a
    build of it is given."""

    arch: Arch
    camera: tuple[int, int]
    key: str
    record: dict[str, Any]  #: never changed once made: answers copy it
    meta: dict[str, Any]
    options: dict[str, Any]


@dataclass
class Planner:
    """One app's memos of its answers (made in its lifespan, never shared between apps): the plan per (tables,
    camera, budget), each table's variant, and the (tables, camera) already planned once in the pool."""

    memo: MemoLRU[Any, Plan]
    #: ``variant`` per (table fingerprint, lowered): hashing a table's JSON was a third of a new budget's search
    variants: dict[tuple[str, bool], str] = field(default_factory=dict)
    #: planned once in the pool, the memos a plan fills the first time (the variant, the front read from disk) are
    #: full: while the fronts stay loaded, later budgets are planned on the event loop
    planned: dict[tuple[Any, ...], None] = field(default_factory=dict)

    def variant(self, entry: TableEntry, lowered: bool) -> str:
        """What of ``entry``'s table an answer depends on: all of it, less the resize costs for an answer run at
        the camera's resolution (so adding resize figures to a table keeps those answers' ids)."""
        memo_key = (entry.fingerprint, lowered)
        variant = self.variants.get(memo_key)
        if variant is None:
            doc = entry.table.to_json()
            if lowered or "resize" not in doc:
                variant = entry.fingerprint
            else:
                doc.pop("resize")
                variant = hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()
            if len(self.variants) >= MEMO_TABLES:
                self.variants.clear()
            self.variants[memo_key] = variant
        return variant

    def remember_planned(self, family_key: tuple[Any, ...]) -> None:
        """Note that ``family_key`` was planned in the pool once."""
        if len(self.planned) >= MEMO_TABLES:
            self.planned.clear()
        self.planned[family_key] = None


def plan_answer(
    services: Services, planner: Planner, device: str, family: TableFamily, budget_ms: float, objective: str = "epe"
) -> Plan:
    """``subnet_for`` ``device`` and ``family``'s camera within ``budget_ms`` (least in ``objective``) and
    everything its answer derives from the choice (in the CPU pool unless a lookup in memory: the search is the
    expensive part)."""
    search = services.search_for(objective)
    if search is None:
        raise ValueError("this service answers objective 'epe' only (its predictor is EASNET_ACCURACY_PREDICTOR)")
    choice, _, searched = subnet_for(
        device, budget_ms, family.camera, catalog=services.catalog, allow_paths=False, search=search,
        objective=objective,
    )  # fmt: skip
    entry = next(e for e in searched.entries if e.name == choice.table_name)
    camera, run = searched.camera, entry.resolution
    lowered = run != camera
    openvino = wants_openvino_ir(entry)
    key = artifact_key(
        choice.arch, services.supernet_id, camera, services.recalibrate, run, openvino, services.build_threads
    )
    record: dict[str, Any] = choice.to_json()
    # an answer run at its camera's resolution keeps the id it had before run resolutions were searched
    variant_fields = {
        k: v for k, v in record.items() if (lowered or k not in LOWERED_FIELDS) and k not in NOT_IN_ID
    } | {"table": planner.variant(entry, lowered)}
    if objective != "epe":  # another predictor's record of maybe the same files: its own id (epe keeps its ids)
        variant_fields["objective"] = objective
    record["subnet_id"] = ArtifactCache.record_id(key, variant_fields)
    if openvino:
        record["openvino_ir"] = True  # the answer links the IR (its key already tells which the entry holds)
    meta: dict[str, Any] = {
        "arch": choice.arch.to_json(),
        "arch_id": choice.arch.id,
        "resolution": format_resolution(camera),
    }
    if lowered:
        meta["run_resolution"] = format_resolution(run)
    options: dict[str, Any] = {"run_resolution": run} if lowered else {}
    if openvino:
        meta["openvino_ir"] = True
        options["openvino"] = openvino
    return Plan(choice.arch, camera, key, record, meta, options)


class AnswerState(Protocol):
    """What ``subnet_record`` reads of the app's state (``deps.AppState``; named here, not imported: deps
    imports this module)."""

    planner: Planner
    cache: ArtifactCache
    builds: BuildTracker
    offload: Offload


async def subnet_record(
    state: AnswerState,
    services: Services,
    catalog: TableCatalog,
    device: str,
    camera: tuple[int, int] | None,
    budget_ms: float,
    wait_s: float = 0.0,
    objective: str = "epe",
) -> dict[str, Any]:
    """``SubnetChoice.to_json`` (what ``easnet-search --json`` prints) of the best sub-network for ``device`` and
    ``camera`` within ``budget_ms``, with its id and the state of its files; memoised per (tables, camera, budget)."""
    planner, offload = state.planner, state.offload
    family = catalog.resolve_family(device, camera, allow_paths=False)
    tables = tuple((e.name, e.fingerprint) for e in family.entries)
    files: list[FileWork] = []

    async def compute() -> Plan:
        if (tables, family.camera, objective) in planner.planned and _looks_up(services, family, objective):
            # a lookup on fronts in memory (a few tenths of a millisecond) is answered here: a trip to the pool
            # would send the request behind a round of the other requests' work, once out and once back
            return plan_answer(services, planner, device, family, budget_ms, objective)
        # a new budget's file work rides along with its search: one trip to the threads instead of two
        plan, work = await offload.cpu(
            _plan_with_files, services, planner, device, family, budget_ms, state.cache, objective
        )
        files.append(work)
        planner.remember_planned((tables, family.camera, objective))
        return plan

    plan = await planner.memo.get((tables, family.camera, budget_ms, objective), compute)

    def build(folder: Path, publish: Callable[[], None]) -> None:  # the weights are published once written
        services.build(plan.arch, plan.camera, folder, on_weights=publish, **plan.options)

    done = files[0] if files else None  # only for the request that searched (others sharing it look themselves)
    return await answer(state.cache, state.builds, offload, plan.key, build, plan.meta, dict(plan.record), wait_s, done)


def _looks_up(services: Services, family: TableFamily, objective: str = "epe") -> bool:
    """Whether every answer of ``family`` is a lookup on a front in memory (``SearchAdapter.looks_up``; a search
    without that method, e.g. a test's, is never run on the loop)."""
    looks_up = getattr(services.search_for(objective), "looks_up", None)
    return callable(looks_up) and bool(looks_up([e.table for e in family.entries]))


def _plan_with_files(
    services: Services,
    planner: Planner,
    device: str,
    family: TableFamily,
    budget_ms: float,
    cache: ArtifactCache,
    objective: str = "epe",
) -> tuple[Plan, FileWork]:
    """``plan_answer`` and the file work of its answer (``stored_or_pending``), in one call."""
    plan = plan_answer(services, planner, device, family, budget_ms, objective)
    return plan, stored_or_pending(cache, plan.key, dict(plan.record))
