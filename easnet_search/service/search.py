"""The service's per-table search (``SearchAdapter``: ``best_subnet`` with the service's predictor, seed and fronts;
``answers`` walks a camera's run resolutions with it through ``choose_subnet``, as the CLI does), and the building
of missing Pareto fronts in the background."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from easnet_search.latency.table import LatencyTable

if TYPE_CHECKING:
    from easnet_search.latency.catalog import TableCatalog
    from easnet_search.latency.entry import Table
    from easnet_search.search.find import SubnetChoice

log = logging.getLogger(__name__)

#: the answer for one table within a budget (``SearchAdapter``, or a test's fake); raises ``NoFeasibleArch``
SearchFn = Callable[["Table", float], "SubnetChoice"]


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


def start_front_builds(search: SearchAdapter, catalog: TableCatalog) -> threading.Thread:
    """Build the missing fronts of ``catalog``'s tables in a daemon thread (budgets are answered by the per-budget
    search until a table's front is ready, then by lookup)."""
    thread = threading.Thread(target=_build_fronts, args=(search, catalog), name="easnet-fronts", daemon=True)
    thread.start()
    return thread


def _build_fronts(search: SearchAdapter, catalog: TableCatalog) -> None:
    try:
        search.build_missing_fronts(catalog.tables())
    except Exception:  # noqa: BLE001 - a failed front only means per-budget searches; never kill the service
        log.exception("building the Pareto fronts failed; budgets are answered by per-budget search")
