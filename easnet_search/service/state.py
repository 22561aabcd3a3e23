"""The app's typed state: one ``AppState`` per app, made in the lifespan and reached by routes only through the
dependencies of ``deps``."""

from __future__ import annotations

import asyncio
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field

from easnet_search.service.answers import Planner
from easnet_search.service.builds import BuildTracker
from easnet_search.service.cache import ArtifactCache
from easnet_search.service.machine_checks import MachineChecks
from easnet_search.service.offload import Offload
from easnet_search.service.server_limits import RefusalCounter
from easnet_search.service.services import Services
from easnet_search.service.settings import Settings


@dataclass
class AppState:
    """Everything the routes share: settings, the loaded services (None until loaded), caches, pools and locks."""

    settings: Settings
    cache: ArtifactCache
    #: the memos of the answers (``answers.subnet_record``)
    planner: Planner
    #: the bounded pool for search, extraction, export and calibration
    executor: Executor
    #: the threads that wait on builds (apart, so that searches never queue behind them)
    build_executor: Executor
    builds: BuildTracker
    #: runs blocking work in ``executor`` (searches), ``build_executor`` (builds) and small file I/O apart
    offload: Offload = field(init=False)
    machine_checks: MachineChecks = field(default_factory=MachineChecks)
    #: uvicorn's refusals over ``EASNET_MAX_CONNECTIONS``, counted from its log while this app runs
    refusals: RefusalCounter = field(default_factory=RefusalCounter)
    #: one table upload at a time (the conflict check and the write are one step)
    upload_lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    #: one calibration at a time (it times the machine)
    calibrate_lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    services: Services | None = None
    #: why loading failed (``"<type>: <message>"``), None while loading or once loaded
    load_error: str | None = None
    loading: asyncio.Task[None] | None = None
    calibrating: asyncio.Future[None] | Future[None] | None = None

    def __post_init__(self) -> None:
        self.offload = Offload(self.executor, self.build_executor)
