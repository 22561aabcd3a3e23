"""The one call behind ``easnet-search --budget`` and the HTTP service: the best sub-network for a device and budget."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from easnet_search.arch import REFINE_CHOICES, Arch
from easnet_search.latency import machine
from easnet_search.search.budget import NoFeasibleArch
from easnet_search.search.encoding import arch_flops, arch_params
from easnet_search.search.evolution import EvolutionConfig, evolutionary_search
from easnet_search.search.scoring import AccuracyModel, SearchResult, accuracy_at
from easnet_search.stereo import MAX_DISP, format_resolution

if TYPE_CHECKING:
    from easnet_search.latency.catalog import TableCatalog
    from easnet_search.latency.entry import Table, TableEntry
    from easnet_search.latency.family import TableFamily

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SubnetChoice:
    """The chosen sub-network with its predictions and exact cost at the table's resolution."""

    arch: Arch
    predicted_epe: float
    predicted_latency_ms: float
    params: int
    flops: int
    table_name: str
    #: the camera's resolution: the deployed network's input and disparity
    resolution: tuple[int, int]
    #: what ``predicted_epe`` measures (the predictor's target, ``AccuracyPredictor.unit``)
    epe_unit: str = "px"
    #: the resolution the network runs at inside (its table's); None: the camera's
    run_resolution: tuple[int, int] | None = None
    #: of ``predicted_latency_ms``, what the in-graph resizes add (0 when run at the camera's resolution)
    resize_ms: float = 0.0
    #: whose latency it is (``latency.machine.LATENCY_SOURCES``): measured-here, onboarded or other-machine
    latency_source: str = "other-machine"
    #: the machine key the table was measured under (``meta.machine_key``), None when it records none
    profiled_on: dict[str, Any] | None = None
    #: the error the answer minimises (``accuracy_target.OBJECTIVES``): ``predicted_epe`` is of it
    objective: str = "epe"

    @property
    def run(self) -> tuple[int, int]:
        """The run resolution (the camera's when it was not lowered)."""
        return self.run_resolution if self.run_resolution is not None else self.resolution

    def at_camera(self, camera: tuple[int, int], resize_ms: float) -> SubnetChoice:
        """This choice (made at its table's resolution) serving a ``camera`` pair: the resizes added."""
        return replace(
            self,
            resolution=camera,
            run_resolution=self.run,
            predicted_latency_ms=self.predicted_latency_ms + resize_ms,
            resize_ms=resize_ms,
        )

    def to_json(self) -> dict[str, Any]:
        """``{"arch", "predicted_epe", "predicted_epe_unit", "predicted_latency_ms", "params", "flops" (at the run
        resolution), "device", "resolution": camera "HxW", "run_resolution": "HxW", "resize_ms", "latency_source",
        "profiled_on", "objective", "max_disparity_px": the widest disparity of the camera the network resolves,
        192 px at the run resolution}``."""
        return {
            "arch": self.arch.to_json(),
            "predicted_epe": self.predicted_epe,
            "predicted_epe_unit": self.epe_unit,
            "predicted_latency_ms": self.predicted_latency_ms,
            "params": self.params,
            "flops": self.flops,
            "device": self.table_name,
            "resolution": format_resolution(self.resolution),
            "run_resolution": format_resolution(self.run),
            "resize_ms": self.resize_ms,
            "latency_source": self.latency_source,
            "profiled_on": self.profiled_on,
            "objective": self.objective,
            "max_disparity_px": self.max_disparity_px,
        }

    @property
    def max_disparity_px(self) -> float:
        """The widest disparity of the camera's pair the network resolves: its 192 px at the run resolution,
        scaled by the camera's width over the run's (a pair stretched up to the run size resolves less)."""
        return round(MAX_DISP * self.resolution[1] / self.run[1], 1)


#: the latency given to a sub-network the caller ruled out (fewer refinement stages than asked): no budget meets it
EXCLUDED_MS = 1e12


class _TableLatency:
    """A table as a ``LatencyModel``: ``predict`` as the call, ``fastest`` and ``name`` for the budget check.

    Sub-networks with fewer than ``min_refinement`` refinement stages are ruled out by a latency no budget meets.
    """

    def __init__(self, table: Table, min_refinement: int = 0) -> None:
        self.table = table
        self.name = table.name
        self.resolution = table.resolution
        self.min_refinement = min_refinement

    def __call__(self, arch: Arch) -> float:
        return self.table.predict(arch) if arch.r >= self.min_refinement else EXCLUDED_MS

    def fastest(self) -> tuple[Arch, float]:
        arch, ms = self.table.fastest()
        if arch.r >= self.min_refinement:
            return arch, ms
        # a stage's cost adds to the rest: the fastest allowed arch is the fastest one with the fewest stages allowed
        arch = arch.with_refinement(self.min_refinement)
        return arch, self.table.predict(arch)


def subnet_cost(arch: Arch, resolution: tuple[int, int]) -> tuple[int, int]:
    """Exact (parameters, FLOPs at ``resolution``) of ``arch``, as ``easnet info`` reports them."""
    return arch_params(arch), arch_flops(arch, resolution)


def epe_unit(predictor: Any) -> str:
    """What ``predictor``'s EPEs measure (its ``unit``; "px" for a model that does not say)."""
    unit = getattr(predictor, "unit", None)
    return unit if isinstance(unit, str) and unit else "px"


def choice_of(
    table: Table, arch: Arch, predicted_epe: float, predicted_latency_ms: float, unit: str = "px"
) -> SubnetChoice:
    """The ``SubnetChoice`` of ``arch`` on ``table`` (exact parameters and FLOPs at its resolution)."""
    resolution = tuple(int(v) for v in table.resolution)
    params, flops = subnet_cost(arch, resolution)  # type: ignore[arg-type]
    source = machine.source_json(getattr(table, "meta", None) or {})
    return SubnetChoice(
        arch=arch,
        predicted_epe=float(predicted_epe),
        predicted_latency_ms=float(predicted_latency_ms),
        params=params,
        flops=flops,
        table_name=table.name,
        resolution=(resolution[0], resolution[1]),
        epe_unit=unit,
        latency_source=source["latency_source"],
        profiled_on=source["profiled_on"],
    )


def lookup_subnet(
    table: Table, budget_ms: float, predictor: AccuracyModel | None = None, fronts: Any = None
) -> SubnetChoice | None:
    """The answer of ``table``'s stored Pareto front for ``budget_ms`` (a bisection), or None when no front of this
    table and predictor is stored (``easnet front`` builds one). Raises ``NoFeasibleArch`` like ``find_subnet``.
    ``fronts``: a ``FrontIndex`` of ``predictor`` to look in (default: the shipped and the user's folders)."""
    from easnet_search.search.front_store import stored_front

    if predictor is None:
        from easnet_search.search.predictor import AccuracyPredictor

        predictor = AccuracyPredictor.default()
    front = fronts.get(table) if fronts is not None else stored_front(table, predictor)
    if front is None:
        return None
    best = front.lookup(table, budget_ms)
    unit = epe_unit(accuracy_at(predictor, table.resolution))
    return choice_of(table, best.arch, best.predicted_epe, best.predicted_latency_ms, unit)


def find_subnet(
    table: Table,
    budget_ms: float,
    predictor: AccuracyModel | None = None,
    seed: int = 0,
    config: EvolutionConfig | None = None,
    min_refinement: int = 0,
) -> tuple[SubnetChoice, SearchResult]:
    """The sub-network of lowest predicted EPE whose predicted latency on ``table`` is within ``budget_ms``.

    ``predictor`` defaults to the shipped ``AccuracyPredictor``; the search is deterministic per ``seed``.
    ``min_refinement`` (0, 1 or 2) rules out sub-networks running fewer refinement stages (2: the paper's space).
    Raises ``NoFeasibleArch`` (a ``ValueError`` naming the table and its fastest latency) if nothing fits.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if isinstance(min_refinement, bool) or min_refinement not in REFINE_CHOICES:
        raise ValueError(f"min_refinement must be one of {list(REFINE_CHOICES)}, got {min_refinement!r}")
    if predictor is None:
        from easnet_search.search.predictor import AccuracyPredictor

        predictor = AccuracyPredictor.default()
    predictor = accuracy_at(predictor, table.resolution)
    latency = _TableLatency(table, int(min_refinement))
    result = evolutionary_search(latency, predictor, budget_ms, config, np.random.default_rng(int(seed)))
    best = result.best
    choice = choice_of(table, best.arch, best.predicted_epe, best.predicted_latency_ms, epe_unit(predictor))
    log.info(
        "%s within %.3f ms on %s: EPE %.3f px, %.3f ms, %d evaluations",
        best.arch.summary(),
        budget_ms,
        table.name,
        best.predicted_epe,
        best.predicted_latency_ms,
        result.evaluations,
    )
    return choice, result


def best_subnet(
    table: Table,
    budget_ms: float,
    predictor: AccuracyModel | None = None,
    *,
    seed: int = 0,
    min_refinement: int = 0,
    refine: bool = False,
    fronts: Any = None,
) -> tuple[SubnetChoice, SearchResult | None]:
    """The product's answer, one rule for the CLI, the service and Python: the stored front's (``lookup_subnet``)
    when one exists and nothing rules it out, else ``find_subnet``'s, with its ``SearchResult``.

    Fronts are built with seed 0 over the whole space, so a non-zero ``seed``, a ``min_refinement`` or ``refine``
    (the caller wants the per-budget search, e.g. for its Pareto plot) searches."""
    if not (refine or seed or min_refinement):
        looked_up = lookup_subnet(table, budget_ms, predictor, fronts)
        if looked_up is not None:
            return looked_up, None
    return find_subnet(table, budget_ms, predictor, seed=seed, min_refinement=min_refinement)


def best_over_runs(
    family: TableFamily, budget_ms: float, search: Callable[[Table, float], Any]
) -> tuple[Any, TableEntry, float]:
    """``(choice, entry, resize_ms)``: of ``search(table, budget less its resizes)`` over ``family``'s run
    resolutions, the answer of lowest predicted EPE (equal EPEs: the faster, resizes included). The predictor scores
    every run resolution at the camera's, so the answers compare; each table's stored front shifted by its resize
    cost is one front of the camera, and this is its lookup. ``NoFeasibleArch`` over all run resolutions."""
    best: tuple[tuple[float, float], Any, TableEntry, float] | None = None
    fastest: list[float] = []  # per table, resizes included: what the searches said, else the table's fastest
    for entry in family.entries:
        resize_ms = family.resize_ms(entry)
        if entry.fastest_ms + resize_ms > budget_ms:
            fastest.append(entry.fastest_ms + resize_ms)
            continue
        try:
            choice = search(entry.table, budget_ms - resize_ms)
        except NoFeasibleArch as exc:  # a restriction (min_refinement) can rule out the table's fastest
            fastest.append(exc.fastest_ms + resize_ms)
            continue
        rank = (float(choice.predicted_epe), float(choice.predicted_latency_ms) + resize_ms)
        if best is None or rank < best[0]:
            best = (rank, choice, entry, resize_ms)
    if best is None:
        # one table at its own resolution: named alone, as before cameras were searched
        alone = len(family.entries) == 1 and family.top.resolution == family.camera
        raise NoFeasibleArch(budget_ms, min(fastest), family.name, None if alone else format_resolution(family.camera))
    return best[1], best[2], best[3]


def choose_subnet(
    family: TableFamily,
    budget_ms: float,
    predictor: AccuracyModel | None = None,
    *,
    seed: int = 0,
    min_refinement: int = 0,
    refine: bool = False,
    fronts: Any = None,
    search: Callable[[Table, float], SubnetChoice] | None = None,
) -> tuple[SubnetChoice, SearchResult | None]:
    """The product's answer for ``family``'s camera within ``budget_ms`` (CLI, service and Python): the run
    resolution and the architecture chosen together (``best_over_runs`` of ``best_subnet``), as the camera sees it
    (``SubnetChoice.resolution`` the camera's, ``run_resolution`` the chosen one, the resizes in the latency).

    ``search(table, budget)``, when given, answers for one table in place of ``best_subnet`` (the service's
    configured search, or a test's fake); the other options are then its business and no ``SearchResult`` comes
    back."""
    results: dict[str, SearchResult | None] = {}
    if search is None and predictor is None:
        from easnet_search.search.predictor import AccuracyPredictor

        predictor = AccuracyPredictor.default()

    def best(table: Table, budget: float) -> SubnetChoice:
        choice, results[table.name] = best_subnet(
            table, budget, predictor, seed=seed, min_refinement=min_refinement, refine=refine, fronts=fronts
        )
        return choice

    choice, entry, resize_ms = best_over_runs(family, budget_ms, search if search is not None else best)
    # whose latency it is, from the table it runs on (whatever search made the choice)
    source = machine.source_json(getattr(entry.table, "meta", None) or {})
    choice = replace(choice, latency_source=source["latency_source"], profiled_on=source["profiled_on"])
    log.info("%s: run at %s for a %s camera", choice.arch.summary(), format_resolution(choice.run),
             format_resolution(family.camera))  # fmt: skip
    return choice.at_camera(family.camera, resize_ms), results.get(entry.name)


def subnet_for(
    device: str | None,
    budget_ms: float,
    camera: tuple[int, int] | None = None,
    *,
    catalog: TableCatalog | None = None,
    allow_paths: bool = True,
    adjust: Callable[[TableFamily], TableFamily] | None = None,
    objective: str = "epe",
    **options: Any,
) -> tuple[SubnetChoice, SearchResult | None, TableFamily]:
    """The one answer of the CLI, the service and ``easnet_search.lookup_subnet``: ``device`` resolved by
    ``catalog`` (``TableCatalog.resolve_family``; default: every table folder), mapped by ``adjust`` (the CLI's
    ``--adjust-to-machine``), then ``choose_subnet`` with ``options``; with the family searched. ``objective``
    (epe, bad3 or d1) picks the shipped predictor of that error unless ``options`` give a predictor."""
    from easnet_search.search.predictor import AccuracyPredictor

    if options.get("predictor") is None and options.get("search") is None:
        options["predictor"] = AccuracyPredictor.for_objective(objective)  # an unknown objective: before any lookup
    if catalog is None:
        from easnet_search.latency.catalog import TableCatalog

        catalog = TableCatalog()
    family = catalog.resolve_family(device, camera, allow_paths=allow_paths)
    family = adjust(family) if adjust is not None else family
    choice, result = choose_subnet(family, budget_ms, **options)
    return replace(choice, objective=objective), result, family
