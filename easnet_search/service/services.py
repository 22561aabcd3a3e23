"""What the service runs on: the table catalog, the search, the sub-network builder, and their loader.

Everything heavy is built by ``load_services(settings)`` (called from the app's lifespan) and injected through
``Services``; tests pass their own loader with small fakes. The parts live by concern: ``builder`` (and
``build_pool``), ``search``, ``device_tables``, ``machine_checks``; the answer of ``POST /subnet`` is
``answers.subnet_record``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from easnet_search.io import sha256_file
from easnet_search.latency.catalog import TableCatalog
from easnet_search.service.search import SearchFn
from easnet_search.service.settings import Settings

log = logging.getLogger(__name__)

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
    info: dict[str, Any] = field(default_factory=dict)
    #: called once at shutdown (e.g. stopping the build processes)
    close: Callable[[], None] | None = None
    #: ``calibrate(table, repetitions) -> (table, figures)``: refits a table on this machine (None: not offered)
    calibrate: Callable[..., tuple[Any, dict[str, Any]]] | None = None
    #: ``fingerprint(resolution, dtype)``: this machine's fingerprint (None: measured in the server process)
    fingerprint: Callable[[tuple[int, int], str], dict[str, Any]] | None = None
    #: torch threads the builds run with: BN recalibration sums in that many parts, so a build's weights differ in
    #: their last bits from another thread count's, and the cache key names it (None: left out of the key)
    build_threads: int | None = None


ServicesLoader = Callable[[Settings], Services]


def load_services(settings: Settings) -> Services:
    """Load the supernet, the latency tables and the accuracy predictor named by ``settings``."""
    from easnet_search.search.predictor import AccuracyPredictor
    from easnet_search.service.search import SearchAdapter, start_front_builds
    from easnet_search.supernet import EASNet, pretrained_path

    weights = settings.supernet_weights if settings.supernet_weights is not None else pretrained_path()
    supernet_id = sha256_file(Path(weights))
    catalog = TableCatalog(local_dirs=settings.extra_tables_dirs, upload_dir=settings.resolved_upload_dir)
    catalog.load()
    predictor = AccuracyPredictor.open(settings.accuracy_predictor)
    what = f"EASNET_SUPERNET_WEIGHTS {weights}" if settings.supernet_weights is not None else "the shipped supernet"
    predictor.check_supernet(supernet_id, what)  # the ranking must describe the supernet the service extracts from
    search = SearchAdapter(predictor, settings.search_seed, settings.data_dir / "fronts")
    if settings.build_fronts and settings.search_seed == 0:
        start_front_builds(search, catalog)  # budgets are answered by search until a table's front is ready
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
        from easnet_search.service.builder import InProcessCalibrator, SubnetBuilder

        net = EASNet.load(weights) if settings.supernet_weights is not None else EASNet.from_pretrained()
        build, close = SubnetBuilder(net, settings.recalibrate), None
        calibrate, fingerprint = InProcessCalibrator(net).calibrate, None
        import torch

        threads = torch.get_num_threads()
    log.info("supernet %s (sha256 %s), %d latency tables", weights, supernet_id[:12], len(catalog.names()))
    return Services(
        catalog=catalog,
        search=search,
        build=build,
        supernet_id=supernet_id,
        recalibrate=settings.recalibrate,
        info={"supernet": str(weights), "supernet_sha256": supernet_id},
        close=close,
        calibrate=calibrate,
        fingerprint=fingerprint,
        build_threads=threads,
    )
