"""Builds in a spawned worker process: the same files as in-process, and a killed worker is replaced."""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from easnet_search import Arch, EASNet, load_subnet
from easnet_search.service.build_pool import BuildMemoryExceeded, ProcessSubnetBuilder, _ping
from easnet_search.service.builder import ONNX_FILE, WEIGHTS_FILE

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")]


@contextlib.contextmanager
def _started_pool(
    tmp_path: Path, recalibrate: int = 0, **options: int
) -> Iterator[tuple[EASNet, ProcessSubnetBuilder]]:
    """A seeded random supernet saved under ``tmp_path`` and a started one-worker pool on it (closed after)."""
    torch.manual_seed(0)
    net = EASNet().eval()
    weights = tmp_path / "supernet.safetensors"
    net.save(weights)
    pool = ProcessSubnetBuilder(weights, recalibrate=recalibrate, processes=1, threads=1, nice=0, **options)
    try:
        pool.start()
        yield net, pool
    finally:
        pool.close()


def test_a_worker_process_builds_what_the_server_would_and_survives_a_killed_worker(tmp_path: Path) -> None:
    with _started_pool(tmp_path) as (net, pool):
        arch = Arch.preset("S")
        for attempt in ("first", "after-kill"):
            folder = tmp_path / attempt
            folder.mkdir()
            pool(arch, (96, 192), folder)
            assert (folder / ONNX_FILE).stat().st_size > 0
            got, expected = load_subnet(folder / WEIGHTS_FILE).state_dict(), net.extract(arch, None).state_dict()
            assert set(got) == set(expected) and all(torch.equal(got[k], expected[k]) for k in got)
            if attempt == "first":
                os.kill(pool._pool.submit(_ping).result(), signal.SIGKILL)
        # the machine check's fingerprint is taken in the worker too, with the worker's torch threads, and like
        # every call into the pool (calibrate too) it survives a killed worker
        os.kill(pool._pool.submit(_ping).result(), signal.SIGKILL)
        fingerprint = pool.fingerprint((48, 96), "float32")
        assert set(fingerprint["ops_ms"]) == {"gemm", "conv3x3", "grid_sample", "memcopy"}
        assert fingerprint["resolution"] == [48, 96] and fingerprint["threads"] == 1


def test_a_worker_publishes_the_weights_before_the_exports_and_they_are_the_recipes(tmp_path: Path) -> None:
    """With ``on_weights`` the weights come first (the ONNX file is not there yet when it is called), recalibrated
    on the scenes the worker rendered at start: the very tensors ``EASNet.extract`` gives in this process."""
    with _started_pool(tmp_path, recalibrate=1) as (net, pool):
        arch = Arch.preset("S")
        seen: list[set[str]] = []
        pool(arch, (96, 192), tmp_path, on_weights=lambda: seen.append({p.name for p in tmp_path.iterdir()}))
        assert WEIGHTS_FILE in seen[0] and ONNX_FILE not in seen[0] and (tmp_path / ONNX_FILE).stat().st_size > 0
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # as the worker: BN statistics summed by other threads differ in their last bits
        try:
            expected = net.extract(arch, 1).state_dict()
        finally:
            torch.set_num_threads(threads)
        got = load_subnet(tmp_path / WEIGHTS_FILE).state_dict()
        assert set(got) == set(expected) and all(torch.equal(got[k], expected[k]) for k in got)


def test_a_build_over_the_memory_ceiling_fails_naming_it_and_its_worker_is_replaced(tmp_path: Path) -> None:
    # the worker loads torch and the supernet in about 0.8 GiB of address space; a small build fits the rest
    with _started_pool(tmp_path, memory_mb=1536) as (_, pool):
        arch = Arch.preset("S")
        (tmp_path / "small").mkdir()
        pool(arch, (96, 192), tmp_path / "small")
        worker = pool._pool.submit(_ping).result()
        (tmp_path / "huge").mkdir()
        with pytest.raises(BuildMemoryExceeded, match=r"memory ceiling of 1536 MB \(EASNET_BUILD_MEMORY_MB\)"):
            pool(arch, (4800, 9600), tmp_path / "huge")  # its input pair alone is 1.1 GB
        (tmp_path / "after").mkdir()
        pool(arch, (96, 192), tmp_path / "after")  # a new worker builds
        assert (tmp_path / "after" / ONNX_FILE).stat().st_size > 0
        assert pool._pool.submit(_ping).result() != worker


_SERVER = """
import os, sys, time, multiprocessing
from concurrent.futures import ProcessPoolExecutor
from easnet_search.service.build_pool import start_orphan_watch

pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), initializer=start_orphan_watch,
                           initargs=(os.getpid(), 0.2))
print(pool.submit(os.getpid).result(), flush=True)
pool.submit(time.sleep, 120)  # a long build in flight when the server dies
time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is gone in all but name
        return f.read().split(")")[-1].split()[0] != "Z"


def test_a_busy_worker_exits_when_its_server_is_killed() -> None:
    import subprocess
    import sys
    import time

    server = subprocess.Popen([sys.executable, "-c", _SERVER], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(server.stdout.readline())  # type: ignore[union-attr]
        time.sleep(0.5)  # the sleep task has started
        assert _alive(worker)
        server.kill()  # SIGKILL: the server cannot clean up
        server.wait(10)
        deadline = time.monotonic() + 10
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(worker), "the build worker outlived its server"
    finally:
        server.kill()


def test_ctrl_c_reaches_the_server_alone_and_close_stops_a_call_in_flight(tmp_path: Path) -> None:
    """A Ctrl-C reaches the whole process group: the worker ignores it, and the server's ``close`` ends the call in
    flight (said as the server stopping) and the worker with it, leaving no child whose queues leak at exit."""
    import multiprocessing
    import threading
    import time
    from concurrent.futures.process import BrokenProcessPool

    with _started_pool(tmp_path) as (_, pool):
        worker = pool._pool.submit(_ping).result()
        failed: list[BaseException] = []

        def call() -> None:
            try:
                pool._run(time.sleep, 60)
            except BaseException as exc:  # noqa: BLE001 - what the call in flight ends with is the point
                failed.append(exc)

        thread = threading.Thread(target=call)
        thread.start()
        time.sleep(0.5)  # the sleep has started in the worker
        os.kill(worker, signal.SIGINT)
        time.sleep(0.5)
        assert _alive(worker), "the worker died of the Ctrl-C meant for its server"
        pool.close()
        thread.join(30)
    assert not thread.is_alive() and len(failed) == 1 and isinstance(failed[0], BrokenProcessPool), failed
    assert "the server is stopping" in str(failed[0])
    # alive, not listed: a child the pool's own thread reaped first stays listed by multiprocessing as "started"
    assert not _alive(worker) and not [p for p in multiprocessing.active_children() if p.pid and _alive(p.pid)]
