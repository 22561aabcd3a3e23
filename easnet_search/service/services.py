"""What the service runs on: the latency-table registry, the search, the sub-network builder, and their loader.

Everything heavy is built by ``load_services(settings)`` (called from the app's lifespan) and injected through
``Services``; tests pass their own loader with small fakes.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import threading
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from easnet_search.arch import Arch
from easnet_search.service.cache import sha256_file
from easnet_search.service.settings import Settings

if TYPE_CHECKING:
    from torch import nn

    from easnet_search.supernet import EASNet

log = logging.getLogger(__name__)

WEIGHTS_FILE = "weights.safetensors"
ONNX_FILE = "model.onnx"
ARTIFACT_FORMAT = "easnet-service-artifact/1"
TABLE_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
TABLE_NAME_RULE = "1-128 characters from A-Z a-z 0-9 . _ -, starting with a letter or digit"


class Table(Protocol):
    """What the service needs of a latency table (``easnet_search.latency.LatencyTable``)."""

    @property
    def name(self) -> str: ...
    @property
    def resolution(self) -> tuple[int, int]: ...
    @property
    def meta(self) -> dict[str, Any]: ...
    @property
    def validation(self) -> dict[str, Any] | None: ...
    def fastest(self) -> tuple[Arch, float]: ...
    def slowest(self) -> tuple[Arch, float]: ...
    def to_json(self) -> dict[str, Any]: ...
    def save(self, path: str | os.PathLike[str]) -> None: ...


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


class BudgetTooTight(ValueError):
    """No sub-network meets the latency budget; ``fastest_ms`` is the fastest achievable latency."""

    def __init__(self, message: str, fastest_ms: float) -> None:
        super().__init__(message)
        self.fastest_ms = float(fastest_ms)


class DeviceNotFound(LookupError):
    """No latency table of that name (or device); ``known`` lists the table names."""

    def __init__(self, device: str, known: list[str]) -> None:
        shown = ", ".join(known) if known else "none (upload one with POST /devices/{name}/latency-table)"
        super().__init__(f"unknown device {device!r}; known latency tables: {shown}")
        self.known = known


class ResolutionMismatch(ValueError):
    """The tables of the device are profiled at other resolutions than the one asked for."""


SearchFn = Callable[[Table, float], Choice]
ArchBuildFn = Callable[[Arch, tuple[int, int], Path], None]
ListTablesFn = Callable[[Sequence[Path]], list[Table]]
ParseTableFn = Callable[[dict[str, Any], str, str], Table]  # (JSON, source for messages, name)


def format_resolution(resolution: Sequence[int]) -> str:
    """``(540, 960)`` -> ``"540x960"``."""
    return f"{int(resolution[0])}x{int(resolution[1])}"


def table_fingerprint(table: Table) -> str:
    """SHA-256 of the table's canonical JSON (changes whenever its content does)."""
    return hashlib.sha256(json.dumps(table.to_json(), sort_keys=True, default=str).encode()).hexdigest()


@dataclass(frozen=True)
class TableEntry:
    """A loaded latency table with what the service derives from it."""

    table: Table
    fingerprint: str
    source: str  # "shipped" (easnet's own table folders) or "local" (the service's upload and extra folders)
    fastest_ms: float
    slowest_ms: float

    @property
    def name(self) -> str:
        """The table's name (what ``device`` refers to)."""
        return self.table.name

    @property
    def resolution(self) -> tuple[int, int]:
        """``(H, W)`` the table was profiled at."""
        h, w = self.table.resolution
        return int(h), int(w)


class TableRegistry:
    """The latency tables the service knows: shipped ones plus those in its tables folder and extra folders.

    ``refresh_if_changed`` reloads when a folder changed (an upload by another worker process).
    """

    def __init__(self, list_tables: ListTablesFn, writable_dir: Path, extra_dirs: Sequence[Path] = ()) -> None:
        self._list_tables = list_tables
        self.writable_dir = Path(writable_dir)
        self.dirs = [self.writable_dir, *(Path(d) for d in extra_dirs)]
        self._entries: dict[str, TableEntry] = {}
        self._signature: tuple[tuple[str, int], ...] | None = None
        self._lock = threading.Lock()

    def load(self) -> None:
        """(Re)load every table; raises what ``list_tables`` raises, keeping the old tables in that case."""
        with self._lock:
            signature = self._dir_signature()
            builtin = {t.name: table_fingerprint(t) for t in self._list_tables(())}
            entries: dict[str, TableEntry] = {}
            for table in self._list_tables(self.dirs):  # a later folder's table shadows one of the same name
                _, fastest = table.fastest()
                _, slowest = table.slowest()
                fingerprint = table_fingerprint(table)
                source = "shipped" if builtin.get(table.name) == fingerprint else "local"
                entries[table.name] = TableEntry(table, fingerprint, source, float(fastest), float(slowest))
            self._entries = entries
            self._signature = signature
        log.info("loaded %d latency tables: %s", len(entries), ", ".join(entries) or "none")

    def changed(self) -> bool:
        """Whether a tables folder changed since the last load."""
        return self._dir_signature() != self._signature

    def refresh_if_changed(self) -> None:
        """Reload if a folder changed; a failing reload is logged and the old tables kept."""
        if not self.changed():
            return
        try:
            self.load()
        except Exception:
            log.exception("reloading the latency tables failed; keeping the previous ones")

    def _dir_signature(self) -> tuple[tuple[str, int], ...]:
        sig = []
        for d in self.dirs:
            try:
                sig.append((str(d), os.stat(d).st_mtime_ns))
            except OSError:
                sig.append((str(d), -1))
        return tuple(sig)

    def entries(self) -> list[TableEntry]:
        """Every table, by name."""
        return [self._entries[n] for n in sorted(self._entries)]

    def names(self) -> list[str]:
        """The table names, sorted."""
        return sorted(self._entries)

    def get(self, name: str) -> TableEntry | None:
        """The table called ``name``, or None."""
        return self._entries.get(name)

    def resolve(self, device: str, resolution: tuple[int, int] | None) -> TableEntry:
        """The table for ``device`` (a table name, or a device name from the tables' metadata) at ``resolution``."""
        entry = self._entries.get(device)
        candidates = (
            [entry] if entry is not None else [e for e in self.entries() if e.table.meta.get("device") == device]
        )
        if not candidates:
            raise DeviceNotFound(device, self.names())
        if resolution is None:
            if len(candidates) == 1:
                return candidates[0]
            offered = ", ".join(f"{e.name} ({format_resolution(e.resolution)})" for e in candidates)
            raise ResolutionMismatch(
                f"device {device!r} has latency tables at several resolutions ({offered}); "
                "give resolution, or name one table as device"
            )
        matching = [e for e in candidates if e.resolution == tuple(resolution)]
        if len(matching) == 1:
            return matching[0]
        if matching:
            names = ", ".join(e.name for e in matching)
            raise ResolutionMismatch(
                f"device {device!r} has several latency tables at {format_resolution(resolution)} ({names}); "
                "name one of them as device"
            )
        offered = ", ".join(f"{e.name}: {format_resolution(e.resolution)}" for e in candidates)
        raise ResolutionMismatch(
            f"no latency table of {device!r} is profiled at {format_resolution(resolution)} (available: {offered}); "
            "latencies hold only at the resolution a table was measured at: omit resolution, or profile the device "
            f"at {format_resolution(resolution)} with `easnet profile` and upload the table"
        )


def state_dict_sha256(net: nn.Module) -> str:
    """SHA-256 over a module's state dict (names, dtypes, shapes and bytes, in name order)."""
    import torch

    h = hashlib.sha256()
    for name, tensor in sorted(net.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(dtype=torch.uint8).numpy().tobytes())
    return h.hexdigest()


def artifact_key(arch: Arch, supernet_id: str, resolution: tuple[int, int], recalibrate: int) -> str:
    """The cache key of a built sub-network: canonical arch id, supernet hash, export resolution, recalibration."""
    payload = f"{ARTIFACT_FORMAT}|{arch.id}|{supernet_id}|{format_resolution(resolution)}|recalibrate={recalibrate}"
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


class SubnetBuilder:
    """Extract a sub-network (BN-recalibrated), write its safetensors and its ONNX export into a folder."""

    def __init__(self, net: EASNet, recalibrate: int) -> None:
        self.net = net
        self.recalibrate = recalibrate
        self._export_lock = threading.Lock()  # torch.onnx.export keeps module-level state: one export at a time

    def __call__(self, arch: Arch, resolution: tuple[int, int], folder: Path) -> None:
        """Write ``folder/weights.safetensors`` (+ ``.json``) and ``folder/model.onnx`` for ``arch``."""
        from easnet_search.evaluate import prepare_subnet
        from easnet_search.export import export_onnx

        sub = prepare_subnet(self.net, arch, self.recalibrate)
        sub.save(folder / WEIGHTS_FILE)
        with self._export_lock, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the tracer's constant-shape warnings are expected at a fixed size
            export_onnx(sub, folder / ONNX_FILE, resolution)


class SearchAdapter:
    """``find_subnet`` with the service's predictor and seed, raising ``BudgetTooTight`` for infeasible budgets."""

    def __init__(self, predictor: Any, seed: int) -> None:
        self.predictor = predictor
        self.seed = seed

    def __call__(self, table: Table, budget_ms: float) -> Choice:
        """The best sub-network of ``table`` within ``budget_ms``."""
        from easnet_search.search.evolution import NoFeasibleArch
        from easnet_search.search.find import find_subnet

        try:
            choice, _ = find_subnet(table, budget_ms, predictor=self.predictor, seed=self.seed)
        except NoFeasibleArch as exc:
            raise BudgetTooTight(str(exc), exc.fastest_ms) from exc
        return choice


@dataclass
class Services:
    """The heavy, injected parts of the service (built once per process, in the lifespan)."""

    tables: TableRegistry
    search: SearchFn
    build: ArchBuildFn
    parse_table: ParseTableFn
    supernet_id: str
    recalibrate: int
    info: dict[str, Any] = field(default_factory=dict)


ServicesLoader = Callable[[Settings], Services]


def _parse_latency_table(doc: dict[str, Any], source: str, name: str) -> Table:
    """``LatencyTable.from_json`` under ``name``."""
    from easnet_search.latency import LatencyTable

    return LatencyTable.from_json(doc, source, name=name)


def load_services(settings: Settings) -> Services:
    """Load the supernet, the latency tables and the accuracy predictor named by ``settings``."""
    from easnet_search.latency import list_tables
    from easnet_search.search.predictor import AccuracyPredictor
    from easnet_search.supernet import EASNet, pretrained_path

    weights = settings.supernet_weights if settings.supernet_weights is not None else pretrained_path()
    net = EASNet.load(weights) if settings.supernet_weights is not None else EASNet.from_pretrained()
    supernet_id = sha256_file(Path(weights))
    registry = TableRegistry(list_tables, settings.resolved_upload_dir, settings.extra_tables_dirs)
    registry.load()
    predictor = AccuracyPredictor.default()
    log.info("supernet %s (sha256 %s), %d latency tables", weights, supernet_id[:12], len(registry.names()))
    return Services(
        tables=registry,
        search=SearchAdapter(predictor, settings.search_seed),
        build=SubnetBuilder(net, settings.recalibrate),
        parse_table=_parse_latency_table,
        supernet_id=supernet_id,
        recalibrate=settings.recalibrate,
        info={"supernet": str(weights), "supernet_sha256": supernet_id},
    )
