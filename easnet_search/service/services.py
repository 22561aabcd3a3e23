"""What the service runs on: the table catalog, the search (``SearchAdapter``: ``best_subnet`` with the service's
predictor, seed and fronts, the missing fronts built in the background), the sub-network builder, and their loader
(``load_services``, called from the app's lifespan; tests pass their own loader with small fakes)."""

from __future__ import annotations

import functools
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from easnet_search.io import sha256_file
from easnet_search.latency.catalog import TableCatalog
from easnet_search.latency.table import LatencyTable
from easnet_search.service.settings import Settings

if TYPE_CHECKING:
    from easnet_search.latency.entry import Table
    from easnet_search.search.find import SubnetChoice

log = logging.getLogger(__name__)

#: the answer for one table within a budget (``SearchAdapter``, or a test's fake); raises ``NoFeasibleArch``
SearchFn = Callable[["Table", float], "SubnetChoice"]

#: ``build(arch, camera resolution, folder[, run_resolution=(H, W)][, openvino=variant])``
ArchBuildFn = Callable[..., None]


@dataclass
class Services:
    """The heavy, injected parts of the service (built once per process, in the lifespan)."""

    catalog: TableCatalog
    #: the answer for one table (``search.SearchAdapter``); ``choose_subnet`` walks a camera's run resolutions
    search: SearchFn
    build: ArchBuildFn
    supernet_id: str
    recalibrate: int
    #: called once at shutdown (e.g. stopping the build processes)
    close: Callable[[], None] | None = None
    #: ``calibrate(table, repetitions) -> (table, figures)``: refits a table on this machine (None: not offered)
    calibrate: Callable[..., tuple[Any, dict[str, Any]]] | None = None
    #: ``fingerprint(resolution, dtype)``: this machine's fingerprint (None: measured in the server process)
    fingerprint: Callable[[tuple[int, int], str], dict[str, Any]] | None = None
    #: torch threads the builds run with: BN recalibration sums in that many parts, so a build's weights differ in
    #: their last bits from another thread count's, and the cache key names it (None: left out of the key)
    build_threads: int | None = None
    #: the search of another objective than epe (bad3, d1: their shipped predictors); None: epe only
    objective_search: Callable[[str], SearchFn] | None = None

    def search_for(self, objective: str) -> SearchFn | None:
        """The search of ``objective`` (None when this service answers epe only)."""
        if objective == "epe":
            return self.search
        return self.objective_search(objective) if self.objective_search is not None else None


class SearchAdapter:
    """The service's search: a lookup on the table's stored Pareto front when there is one, else ``find_subnet``
    with the service's predictor and seed (both raise ``NoFeasibleArch`` for infeasible budgets)."""

    def __init__(self, predictor: Any, seed: int, fronts_dir: Path | None = None) -> None:
        from easnet_search.search.front_store import FrontIndex, default_front_dirs

        self.predictor = predictor
        self.seed = seed
        self.fronts_dir = fronts_dir
        shipped, *rest = default_front_dirs()
        dirs = [shipped, *([fronts_dir] if fronts_dir is not None else []), *rest]
        self.fronts = FrontIndex(predictor, dirs)
        self._building = threading.Lock()

    def __call__(self, table: Table, budget_ms: float) -> SubnetChoice:
        """The best sub-network of ``table`` within ``budget_ms`` (``easnet_search.search.find.best_subnet``)."""
        from easnet_search.search.find import best_subnet

        return best_subnet(table, budget_ms, self.predictor, seed=self.seed, fronts=self.fronts)[0]

    def looks_up(self, tables: list[Table]) -> bool:
        """Whether the answers for ``tables`` are lookups on fronts already in memory (well under a millisecond:
        the service runs them on its event loop), not a search or a file read."""
        return self.seed == 0 and all(isinstance(t, LatencyTable) and self.fronts.loaded(t) for t in tables)

    def build_missing_fronts(self, tables: list[Table]) -> int:
        """Build and store the front of every table that has none (one at a time); how many were built."""
        from easnet_search.search.front import build_front
        from easnet_search.search.front_store import save_front

        built = 0
        with self._building:
            for table in tables:
                # a front is built of a LatencyTable's entries (a test's fake table is searched per budget)
                if not isinstance(table, LatencyTable) or self.fronts.get(table) is not None:
                    continue
                front = build_front(table, self.predictor)
                save_front(front, self.fronts_dir)
                self.fronts.add(front)
                built += 1
                log.info(
                    "built the Pareto front of %s: %d points in %.1f s", table.name, len(front.points), front.seconds
                )
        return built


def _build_fronts(search: SearchAdapter, catalog: TableCatalog) -> None:
    try:
        search.build_missing_fronts(catalog.tables())
    except Exception:  # noqa: BLE001 - a failed front only means per-budget searches; never kill the service
        log.exception("building the Pareto fronts failed; budgets are answered by per-budget search")


ServicesLoader = Callable[[Settings], Services]


def load_services(settings: Settings) -> Services:
    """Load the supernet, the latency tables and the accuracy predictor named by ``settings``."""
    from easnet_search.search.predictor import AccuracyPredictor
    from easnet_search.supernet import EASNet, pretrained_path

    weights = settings.supernet_weights if settings.supernet_weights is not None else pretrained_path()
    supernet_id = sha256_file(Path(weights))
    catalog = TableCatalog(local_dirs=settings.extra_tables_dirs, upload_dir=settings.resolved_upload_dir)
    catalog.load()
    predictor = AccuracyPredictor.open(settings.accuracy_predictor)
    what = f"EASNET_SUPERNET_WEIGHTS {weights}" if settings.supernet_weights is not None else "the shipped supernet"
    predictor.check_supernet(supernet_id, what)  # the ranking must describe the supernet the service extracts from
    search = SearchAdapter(predictor, settings.search_seed, settings.data_dir / "fronts")
    objective_search = None
    if settings.accuracy_predictor is None:  # the shipped predictors: each objective's, made at its first request

        @functools.cache
        def objective_search(objective: str) -> SearchFn:
            other = AccuracyPredictor.for_objective(objective)
            other.check_supernet(supernet_id, what)
            return SearchAdapter(other, settings.search_seed, settings.data_dir / "fronts")

    if settings.build_fronts and settings.search_seed == 0:
        # budgets are answered by search until a table's front is ready, then by lookup
        threading.Thread(target=_build_fronts, args=(search, catalog), name="easnet-fronts", daemon=True).start()
    build: ArchBuildFn
    if settings.build_processes > 0:
        from easnet_search.service.build_pool import ProcessSubnetBuilder

        pool = ProcessSubnetBuilder(
            settings.supernet_weights,
            settings.recalibrate,
            settings.build_processes,
            settings.build_threads,
            memory_mb=settings.build_memory_mb,
        )
        pool.start()  # loads the supernet in the worker: a broken file fails loading here
        build, close, calibrate, fingerprint = pool, pool.close, pool.calibrate, pool.fingerprint
        threads = settings.build_threads
    else:
        from easnet_search.service.builder import SubnetBuilder

        net = EASNet.load(weights) if settings.supernet_weights is not None else EASNet.from_pretrained()
        builder = SubnetBuilder(net, settings.recalibrate)
        build, close, calibrate, fingerprint = builder, None, builder.calibrate, None
        import torch

        threads = torch.get_num_threads()
    log.info("supernet %s (sha256 %s), %d latency tables", weights, supernet_id[:12], len(catalog.names()))
    return Services(
        catalog=catalog,
        search=search,
        build=build,
        supernet_id=supernet_id,
        recalibrate=settings.recalibrate,
        close=close,
        calibrate=calibrate,
        fingerprint=fingerprint,
        build_threads=threads,
        objective_search=objective_search,
    )
