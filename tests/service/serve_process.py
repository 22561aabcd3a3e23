"""Start a real ``easnet serve`` process on loopback for the end-to-end and fault tests, and the Pareto fronts of
their one small table, built once per session."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
from service_fakes import real_table_json

STARTUP_S = 180
#: the one latency table of the real-server tests
TABLE = "tiny-cpu-96x192"
#: budgets of the tests' fronts: few, since a front answers every feasible budget whatever their number (it holds
#: the table's fastest sub-network); 4 build in seconds where the default took a minute of the 2-core VM
FRONT_BUDGETS = 4


def slower_table_json(factor: float) -> dict[str, Any]:
    """``real_table_json()`` profiled ``factor`` times slower (every mean and median)."""
    doc = real_table_json()
    for entry in doc["entries"].values():
        entry["median_ms"] *= factor
        entry["mean_ms"] *= factor
    return doc


def build_fronts(folder: Path, docs: Sequence[dict[str, Any]]) -> Path:
    """``folder`` holding the front of each of ``docs`` (as table ``TABLE``) for the shipped predictor: a server
    given it as ``EASNET_FRONTS_DIR`` answers by lookup at once, instead of building the front in the background,
    where it held the cores (unlike the niced build worker) for a minute of every server's first build."""
    from easnet_search.latency import LatencyTable
    from easnet_search.search.front import build_front
    from easnet_search.search.front_store import save_front
    from easnet_search.search.predictor import AccuracyPredictor

    predictor = AccuracyPredictor.default()
    for doc in docs:
        save_front(build_front(LatencyTable.from_json(doc, name=TABLE), predictor, FRONT_BUDGETS), folder)
    return folder


def free_port() -> int:
    """A TCP port free on loopback now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class ServeProcess:
    """A running server: its process (a session leader, so its build workers go with it), URL and log."""

    proc: subprocess.Popen[bytes]
    base: str
    log_path: Path

    def log(self) -> str:
        """What the server wrote so far."""
        return self.log_path.read_text(errors="replace")

    def kill_hard(self) -> None:
        """``kill -9`` the server and its worker processes."""
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(30)

    def stop(self) -> int:
        """Ctrl-C, as an operator's terminal sends it (to the whole process group, build workers too); the exit
        code."""
        if self.proc.poll() is not None:
            return self.proc.returncode
        os.killpg(self.proc.pid, signal.SIGINT)
        try:
            return self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            return self.proc.wait()


def start_server(tmp_path: Path, env: dict[str, str], log_name: str = "server.log") -> ServeProcess:
    """``easnet serve`` with ``env`` on a free port, once ``/readyz`` says ready."""
    port = free_port()
    log_path = tmp_path / log_name
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "easnet_search", "serve", "--host", "127.0.0.1", "--port", str(port)],
            env={**os.environ, **env},
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    server = ServeProcess(proc, f"http://127.0.0.1:{port}", log_path)
    deadline = time.monotonic() + STARTUP_S
    while True:
        if proc.poll() is not None:
            raise AssertionError(f"server exited: {server.log()}")
        try:
            if httpx.get(f"{server.base}/readyz", timeout=2).status_code == 200:
                return server
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline:
            server.kill_hard()
            raise AssertionError(f"not ready in {STARTUP_S} s: {server.log()}")
        time.sleep(0.25)
