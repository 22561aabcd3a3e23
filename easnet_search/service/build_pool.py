"""Sub-network builds in spawned, low-priority processes: in threads of the server process, extraction, BN
recalibration and export held the GIL and the cores for seconds, and cached answers waited (p99 122 ms on 2 cores)."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import resource
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TYPE_CHECKING, Any

from easnet_search.arch import Arch
from easnet_search.service.builder import WEIGHTS_FILE

if TYPE_CHECKING:
    from easnet_search.latency.table import LatencyTable

log = logging.getLogger(__name__)

_builder = None  # the worker process's SubnetBuilder (set by _init_worker)
_memory_mb = 0  # the worker process's address-space ceiling (0: none)
_prerender: threading.Thread | None = None  # renders the recalibration scenes while the worker waits for work
_kept: tuple[str, Any] | None = None  # (folder, sub-network) of the weights this worker wrote last
ORPHAN_CHECK_S = 1.0  #: how often a worker checks that its server is alive
#: what torch and the libraries under it say when an allocation fails (under RLIMIT_AS: the ceiling was reached)
ALLOCATION_FAILURES = ("can't allocate memory", "bad_alloc", "out of memory", "Cannot allocate memory")


class BuildMemoryExceeded(MemoryError):
    """A build needed more memory than the build worker's ceiling (``EASNET_BUILD_MEMORY_MB``); its worker is
    replaced."""


def limit_memory(megabytes: int) -> None:
    """Cap this process's address space at ``megabytes`` MiB (``RLIMIT_AS``; 0: leave it), within the hard limit."""
    if megabytes <= 0:
        return
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    soft = megabytes * 1024 * 1024
    if hard != resource.RLIM_INFINITY:
        soft = min(soft, hard)
    resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def start_orphan_watch(parent: int, interval: float = ORPHAN_CHECK_S) -> threading.Thread:
    """In a worker process: exit at once when the process ``parent`` (its server) is gone."""
    # a server killed with SIGKILL cannot stop its workers, and one mid-build would run on for minutes

    def watch() -> None:
        while True:
            time.sleep(interval)
            if os.getppid() != parent:
                os._exit(3)

    thread = threading.Thread(target=watch, name="orphan-watch", daemon=True)
    thread.start()
    return thread


def _init_worker(
    weights: str | None, recalibrate: int, threads: int, nice: int, parent: int | None = None, memory_mb: int = 0
) -> None:
    """Exit with the server, cap the memory, load the supernet once per worker process, cap torch's threads, lower
    the priority."""
    global _builder, _memory_mb, _prerender
    # a Ctrl-C reaches the whole process group: the server stops its workers itself (``close``), and a worker that
    # died of it mid-build sent the KeyboardInterrupt back into the server's event loop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent is not None:
        start_orphan_watch(parent)
    # before anything is loaded: the ceiling bounds the whole worker, whose supernet is part of what a build costs
    limit_memory(memory_mb)
    _memory_mb = memory_mb
    import torch

    from easnet_search.service.builder import SubnetBuilder
    from easnet_search.supernet import EASNet

    if nice:
        os.nice(nice)
    torch.set_num_threads(threads)
    net = EASNet.load(weights) if weights is not None else EASNet.from_pretrained()
    _builder = SubnetBuilder(net, recalibrate)
    if recalibrate > 0:
        _prerender = start_prerender(recalibrate)


def start_prerender(batches: int) -> threading.Thread:
    """Render the ``batches`` recalibration batches (memoised per process) in a thread, before the first build."""
    # the worker's first build does not wait for its scenes (seconds: a tenth of it on the 2-core VM)

    def render() -> None:
        from easnet_search.deploy import recalibration_batches

        for _ in recalibration_batches(batches):
            pass

    thread = threading.Thread(target=render, name="prerender-recalibration", daemon=True)
    thread.start()
    return thread


def _rendered() -> None:
    """Wait until the scenes are rendered: a build would render them a second time, a timing would be disturbed."""
    if _prerender is not None:
        _prerender.join()


def _calibrate(table_json: dict[str, Any], name: str, repetitions: int) -> tuple[dict[str, Any], dict[str, Any]]:
    from easnet_search.latency import LatencyTable
    from easnet_search.latency.calibrate import calibrate_table

    assert _builder is not None, "build worker not initialised"
    _rendered()
    report = calibrate_table(LatencyTable.from_json(table_json, name, name=name), _builder.net, repetitions=repetitions)
    return report.table.to_json(), report.figures()


def _fingerprint(resolution: tuple[int, int], dtype: str) -> dict[str, Any]:
    from easnet_search.latency.fingerprint import measure_fingerprint

    _rendered()
    return measure_fingerprint((int(resolution[0]), int(resolution[1])), dtype)


def _ping() -> int:
    return os.getpid()


@contextlib.contextmanager
def _memory_guard() -> Iterator[None]:
    """An allocation that failed under the worker's ceiling as ``BuildMemoryExceeded``, naming the setting."""
    try:
        yield
    except (MemoryError, RuntimeError) as exc:
        if _memory_mb and (isinstance(exc, MemoryError) or any(m in str(exc) for m in ALLOCATION_FAILURES)):
            raise BuildMemoryExceeded(
                f"the build needed more than the build worker's memory ceiling of {_memory_mb} MB "
                f"(EASNET_BUILD_MEMORY_MB): {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
            ) from None
        raise


def _build_weights(arch: dict[str, Any], folder: str, run: tuple[int, int] | None = None) -> None:
    """Extract ``arch`` and write its weights into ``folder`` (kept in memory for ``_build_exports``)."""
    global _kept
    assert _builder is not None, "build worker not initialised"
    _rendered()
    run_resolution = None if run is None else (int(run[0]), int(run[1]))
    _kept = None
    with _memory_guard():
        sub = _builder.weights(Arch.from_json(arch), Path(folder), run_resolution)
    _kept = (folder, sub)


def _build_exports(resolution: tuple[int, int], folder: str, openvino: str | None = None) -> None:
    """Write the ONNX export (and IR) of the weights in ``folder``: from memory when this worker wrote them,
    else read from the file (another worker did, or this one was replaced)."""
    global _kept
    from easnet_search.subnet import load_subnet

    assert _builder is not None, "build worker not initialised"
    kept, _kept = _kept, None
    with _memory_guard():
        sub = kept[1] if kept is not None and kept[0] == folder else load_subnet(Path(folder) / WEIGHTS_FILE)
        _builder.exports(
            sub, (int(resolution[0]), int(resolution[1])), Path(folder), str(openvino) if openvino else None
        )


class ProcessSubnetBuilder:
    """``builder(arch, resolution, folder)`` like ``SubnetBuilder``, run in a pool of ``processes`` workers."""

    def __init__(
        self,
        weights: Path | None,
        recalibrate: int,
        processes: int = 1,
        threads: int = 2,
        nice: int = 10,
        memory_mb: int = 0,
    ) -> None:
        self.args = (str(weights) if weights is not None else None, recalibrate, threads, nice)
        self.processes = processes
        self.memory_mb = memory_mb
        self._lock = threading.Lock()
        self._closed = False
        self._pool = self._new_pool()

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            self.processes,
            mp_context=multiprocessing.get_context("spawn"),  # never fork a process that runs threads
            initializer=_init_worker,
            initargs=(*self.args, os.getpid(), self.memory_mb),
        )

    def _replace_pool(self, pool: ProcessPoolExecutor) -> None:
        """A new pool in place of ``pool`` (unless another call replaced it already); ``pool``'s workers stop."""
        with self._lock:
            if self._pool is pool:
                self._pool = self._new_pool()
        pool.shutdown(wait=False, cancel_futures=False)

    def start(self, timeout: float = 300.0) -> None:
        """Start a worker and load the supernet in it now (a broken supernet fails loading, not the first build)."""
        pid = self._pool.submit(_ping).result(timeout=timeout)
        log.info("build worker process %d ready", pid)

    def _run(self, fn: Any, *args: Any) -> Any:
        """``fn(*args)`` in a worker; a dead worker (killed, out of memory) is replaced and the call made once more."""
        for attempt in (1, 2):
            pool = self._pool
            try:
                return pool.submit(fn, *args).result()
            except BuildMemoryExceeded as exc:
                # not run again (it would need as much); the worker goes: what it freed may not be given back
                log.warning("%s; replacing the build worker process", exc)
                self._replace_pool(pool)
                raise
            except BrokenProcessPool as exc:
                if self._closed:  # stopped by ``close``: no new pool
                    raise BrokenProcessPool(f"the server is stopping: {fn.__name__} was abandoned") from exc
                if attempt == 2:
                    if self.memory_mb:
                        raise BrokenProcessPool(
                            f"{exc}; the build worker died twice running {fn.__name__} (its memory ceiling is "
                            f"{self.memory_mb} MB, EASNET_BUILD_MEMORY_MB)"
                        ) from exc
                    raise
                log.warning("a build worker process died; starting a new pool and running %s again", fn.__name__)
                self._replace_pool(pool)
        raise AssertionError("unreachable")

    def __call__(
        self,
        arch: Arch,
        resolution: tuple[int, int],
        folder: Path,
        run_resolution: tuple[int, int] | None = None,
        openvino: str | None = None,
        on_weights: Callable[[], None] | None = None,
    ) -> None:
        """Build ``arch`` into ``folder`` in a worker, calling ``on_weights()`` between the weights and the exports."""
        run = None if run_resolution is None else tuple(run_resolution)
        self._run(_build_weights, arch.to_json(), str(folder), run)
        if on_weights is not None:
            on_weights()
        self._run(_build_exports, tuple(resolution), str(folder), openvino)

    def calibrate(self, table: LatencyTable, repetitions: int = 3) -> tuple[LatencyTable, dict[str, Any]]:
        """``table`` recalibrated on this machine by a worker (it holds the supernet), and the report's figures."""
        from easnet_search.latency import LatencyTable

        doc, figures = self._run(_calibrate, table.to_json(), table.name, repetitions)
        return LatencyTable.from_json(doc, f"calibrated {table.name}", name=table.name), figures

    def fingerprint(self, resolution: tuple[int, int], dtype: str) -> dict[str, Any]:
        """This machine's fingerprint at ``resolution`` and ``dtype``, measured in a worker (not the server
        process: its torch work would hold the cores the event loop answers on)."""
        measured: dict[str, Any] = self._run(_fingerprint, tuple(resolution), dtype)
        return measured

    def close(self) -> None:
        """Stop the workers (running builds are abandoned; their staging folders are cleaned at the next start),
        then release the pool's queues: left to the interpreter's exit, their semaphores were reported leaked."""
        self._closed = True
        pool = self._pool
        pool.shutdown(wait=False, cancel_futures=True)
        # one pool per server process, and its workers are the only multiprocessing children the server has
        for worker in multiprocessing.active_children():
            worker.terminate()
            worker.join(10)
        pool.shutdown(wait=True)
