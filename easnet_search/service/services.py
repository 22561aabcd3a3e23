"""What the service runs on: the table catalog, the search, the sub-network builder and their loader (the
operation behind ``POST /subnet`` is ``easnet_search.service.answers.subnet_record``).

Everything heavy is built by ``load_services(settings)`` (called from the app's lifespan) and injected through
``Services``; tests pass their own loader with small fakes.
"""

from __future__ import annotations

import hashlib
import logging
import re
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from easnet_search.arch import Arch
from easnet_search.io import sha256_file
from easnet_search.latency.catalog import Table, TableCatalog
from easnet_search.service.settings import Settings

if TYPE_CHECKING:
    from torch import nn

    from easnet_search.supernet import EASNet

log = logging.getLogger(__name__)

WEIGHTS_FILE = "weights.safetensors"
ONNX_FILE = "model.onnx"
#: the OpenVINO IR of an answer for an OpenVINO table (the graph its latencies were measured with)
IR_XML_FILE = "model.xml"
#: the OpenVINO IR variant ("<precision>:<deformable-conv form>") read from the served ONNX file itself
DEFAULT_IR = "float32:deformconv"
IR_BIN_FILE = "model.bin"
ARTIFACT_FORMAT = "easnet-service-artifact/1"
#: matched with ``fullmatch``: ``$`` alone would accept a trailing newline (``nl%0A`` made the file ``nl\n.json``)
TABLE_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")
TABLE_NAME_RULE = "1-128 characters from A-Z a-z 0-9 . _ -, starting with a letter or digit"


class Choice(Protocol):
    """What the service needs of a search result (``easnet_search.search.find.SubnetChoice``)."""

    @property
    def arch(self) -> Arch: ...
    @property
    def predicted_epe(self) -> float: ...
    @property
    def predicted_latency_ms(self) -> float: ...
    @property
    def params(self) -> int: ...
    @property
    def flops(self) -> int: ...


SearchFn = Callable[[Table, float], Choice]
#: ``build(arch, camera resolution, folder[, run_resolution=(H, W)])``
ArchBuildFn = Callable[..., None]


def state_dict_sha256(net: nn.Module) -> str:
    """SHA-256 over a module's state dict (names, dtypes, shapes and bytes, in name order)."""
    import torch

    h = hashlib.sha256()
    for name, tensor in sorted(net.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(dtype=torch.uint8).numpy().tobytes())
    return h.hexdigest()


class SubnetBuilder:
    """Extract a sub-network (BN-recalibrated), write its safetensors and its ONNX export into a folder."""

    def __init__(self, net: EASNet, recalibrate: int) -> None:
        self.net = net
        self.recalibrate = recalibrate
        self._export_lock = threading.Lock()  # torch.onnx.export keeps module-level state: one export at a time

    def __call__(
        self,
        arch: Arch,
        resolution: tuple[int, int],
        folder: Path,
        run_resolution: tuple[int, int] | None = None,
        openvino: str | None = None,
    ) -> None:
        """Write ``folder/weights.safetensors`` (+ ``.json``) and ``folder/model.onnx`` for ``arch``, taking a
        ``resolution`` pair (run at ``run_resolution`` inside when given); with ``openvino`` (an IR variant,
        ``"<precision>:<deform form>"``), its IR too."""
        from easnet_search.export import export_onnx

        sub = self.net.extract(arch, self.recalibrate).eval().running_at(run_resolution)
        sub.save(folder / WEIGHTS_FILE)
        with self._export_lock, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the tracer's constant-shape warnings are expected at a fixed size
            export_onnx(sub, folder / ONNX_FILE, resolution)
        if not openvino:
            return
        from easnet_search import openvino_ir

        if openvino == DEFAULT_IR:  # read from the very ONNX file served beside it
            openvino_ir.save_ir(openvino_ir.read_onnx((folder / ONNX_FILE).read_bytes()), folder / IR_XML_FILE)
            return
        precision, _, deform = openvino.partition(":")
        with self._export_lock, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = openvino_ir.subnet_model(sub, resolution, precision, deform)
        openvino_ir.save_ir(model, folder / IR_XML_FILE)


class InProcessCalibrator:
    """``easnet calibrate`` for the service when builds run in its own threads (``EASNET_BUILD_PROCESSES=0``)."""

    def __init__(self, net: EASNet) -> None:
        self.net = net

    def calibrate(self, table: Any, repetitions: int = 3) -> tuple[Any, dict[str, Any]]:
        """``table`` recalibrated here, and the report's figures."""
        from easnet_search.latency.calibrate import calibrate_table

        report = calibrate_table(table, self.net, repetitions=repetitions)
        return report.table, report.figures()


class SearchAdapter:
    """The service's search: a lookup on the table's stored Pareto front when there is one, else ``find_subnet``
    with the service's predictor and seed (both raise ``NoFeasibleArch`` for infeasible budgets)."""

    def __init__(self, predictor: Any, seed: int, fronts_dir: Path | None = None) -> None:
        from easnet_search.search.front import FrontIndex, shipped_fronts_dir, user_fronts_dir

        self.predictor = predictor
        self.seed = seed
        self.fronts_dir = fronts_dir
        dirs = [shipped_fronts_dir(), *([fronts_dir] if fronts_dir is not None else []), user_fronts_dir()]
        self.fronts = FrontIndex(predictor, dirs)
        self._building = threading.Lock()

    def __call__(self, table: Table, budget_ms: float) -> Choice:
        """The best sub-network of ``table`` within ``budget_ms`` (``easnet_search.search.find.best_subnet``)."""
        from easnet_search.search.find import best_subnet

        return best_subnet(table, budget_ms, self.predictor, seed=self.seed, fronts=self.fronts)[0]

    def build_missing_fronts(self, tables: list[Table]) -> int:
        """Build and store the front of every table that has none (one at a time); how many were built."""
        from easnet_search.search.front import build_front, save_front

        built = 0
        with self._building:
            for table in tables:
                if self.fronts.get(table) is not None:
                    continue
                front = build_front(table, self.predictor)
                save_front(front, self.fronts_dir)
                self.fronts.add(front)
                built += 1
                log.info(
                    "built the Pareto front of %s: %d points in %.1f s", table.name, len(front.points), front.seconds
                )
        return built


@dataclass
class Services:
    """The heavy, injected parts of the service (built once per process, in the lifespan)."""

    catalog: TableCatalog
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
    if settings.build_fronts and settings.search_seed == 0:
        # budgets are answered by the per-budget search until a table's front is ready, then by lookup
        threading.Thread(target=_build_fronts, args=(search, catalog), name="easnet-fronts", daemon=True).start()
    build: ArchBuildFn
    if settings.build_processes > 0:
        from easnet_search.service.build_pool import ProcessSubnetBuilder

        pool = ProcessSubnetBuilder(
            settings.supernet_weights, settings.recalibrate, settings.build_processes, settings.build_threads
        )
        pool.start()  # loads the supernet in the worker: a broken file fails loading here
        build, close, calibrate, fingerprint = pool, pool.close, pool.calibrate, pool.fingerprint
    else:
        net = EASNet.load(weights) if settings.supernet_weights is not None else EASNet.from_pretrained()
        build, close = SubnetBuilder(net, settings.recalibrate), None
        calibrate, fingerprint = InProcessCalibrator(net).calibrate, None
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
    )


def _build_fronts(search: SearchAdapter, catalog: TableCatalog) -> None:
    try:
        search.build_missing_fronts(catalog.tables())
    except Exception:  # noqa: BLE001 - a failed front only means per-budget searches; never kill the service
        log.exception("building the Pareto fronts failed; budgets are answered by per-budget search")


def calibratable(table: Any) -> str | None:
    """Why ``table`` cannot be calibrated on this machine (None: it can): calibration measures here, so only a
    CPU table profiled on this CPU model qualifies."""
    from easnet_search.latency.catalog import machine_model

    meta = table.meta
    here = machine_model("cpu")
    if meta.get("device") != "cpu" or meta.get("device_model") != here:
        return (
            f"{table.name} was profiled on {meta.get('device')} {meta.get('device_model')!r}; calibration measures "
            f"on this server ({here!r}), so it only refits CPU tables of this CPU model"
        )
    return None


def calibrate_and_store(services: Services, catalog: TableCatalog, table: Any, repetitions: int = 3) -> dict[str, Any]:
    """Recalibrate ``table`` on this machine, write it into the upload folder (where it shadows a shipped table of
    the same name, atomically) and reload the catalog; the figures of the refit."""
    assert services.calibrate is not None and catalog.upload_dir is not None
    new, figures = services.calibrate(table, repetitions)
    catalog.upload_dir.mkdir(parents=True, exist_ok=True)
    path = catalog.upload_dir / f"{table.name}.json"
    new.save(path)
    catalog.load()
    log.info(
        "calibrated %s in %.1f s: within +/-10 %% %.0f %% -> %.0f %% (slope %.4f)",
        table.name,
        figures["seconds"],
        100 * figures["before"]["within_10pct"],
        100 * figures["after"]["within_10pct"],
        figures["slope"],
    )
    return {"name": table.name, "path": str(path), **figures}


class MachineChecks:
    """The fingerprint check of each table of this machine, refreshed in the background at most every
    ``max_age_s`` (a check runs torch for a fraction of a second per resolution and precision)."""

    def __init__(self, max_age_s: float = 600.0) -> None:
        self.max_age_s = max_age_s
        self._checks: dict[str, tuple[float, dict[str, Any]]] = {}
        self._lock = threading.Lock()
        self._running = False

    def get(self, table: Any) -> dict[str, Any] | None:
        """The latest check of ``table`` (None until one ran, or for tables of other machines)."""
        found = self._checks.get(table.name)
        return None if found is None else found[1]

    def stale(self, tables: list[Any]) -> list[Any]:
        """The tables of this machine whose check is missing or older than ``max_age_s``."""
        now = time.monotonic()
        return [
            t
            for t in tables
            if calibratable(t) is None
            and (t.name not in self._checks or now - self._checks[t.name][0] > self.max_age_s)
        ]

    def refresh(
        self, tables: list[Any], measure: Callable[[tuple[int, int], str], dict[str, Any]] | None = None
    ) -> None:
        """Check every stale table (one refresh at a time; a second caller returns at once); ``measure(resolution,
        dtype)`` takes the fingerprint (default: in this process)."""
        from easnet_search.latency.fingerprint import compare, measure_fingerprint

        measure = measure if measure is not None else measure_fingerprint

        with self._lock:
            if self._running:
                return
            self._running = True
        try:
            measured: dict[tuple[tuple[int, int], str], dict[str, Any]] = {}
            for table in self.stale(tables):
                key = (tuple(table.resolution), str(table.meta.get("dtype", "float32")))
                if key not in measured:
                    measured[key] = measure(key[0], key[1])
                check = compare(table.name, table.meta.get("fingerprint"), measured[key])
                self._checks[table.name] = (
                    time.monotonic(),
                    {**check.to_json(), "checked_at": measured[key]["measured_at"], "message": check.message()},
                )
        finally:
            self._running = False


def calibrate_on_start(services: Services, catalog: TableCatalog) -> None:
    """``EASNET_CALIBRATE_ON_START``: refit every table of this machine, one after the other, in the background;
    requests are answered with the old calibration meanwhile."""
    for table in catalog.tables():
        if calibratable(table) is None:
            try:
                calibrate_and_store(services, catalog, table)
            except Exception:  # noqa: BLE001 - a failed calibration keeps the old one; never kill the service
                log.exception("calibrating %s at start failed; it keeps its calibration", table.name)
