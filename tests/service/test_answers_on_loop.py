"""What a new budget's answer does on the event loop: its lookup once the family's fronts are in memory, and its
file work when that is stats and one small write (the record made durable behind the answer)."""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from service_fakes import FakeBuild, FakeSearch, FakeTable, make_app, wait_ready

from easnet_search.service import cache_records
from easnet_search.service.cache import ArtifactCache
from easnet_search.service.offload import Offload

DEVICE = "cpu-fake"


def _on_event_loop() -> bool:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


class LookupSearch(FakeSearch):
    """A fake search that says whether its answers are lookups in memory, and records where it ran."""

    def __init__(self, loaded: bool) -> None:
        super().__init__()
        self.loaded = loaded
        self.on_loop: list[bool] = []

    def looks_up(self, tables: list[FakeTable]) -> bool:
        return self.loaded

    def __call__(self, table: FakeTable, budget_ms: float) -> Any:
        self.on_loop.append(_on_event_loop())
        return super().__call__(table, budget_ms)


def _recording(monkeypatch: pytest.MonkeyPatch, name: str) -> list[tuple[bool, dict[str, Any]]]:
    """Calls of ``ArtifactCache.<name>``: (on the event loop, keyword arguments)."""
    calls: list[tuple[bool, dict[str, Any]]] = []
    real = getattr(ArtifactCache, name)

    def wrapper(self: ArtifactCache, *args: Any, **kwargs: Any) -> Any:
        calls.append((_on_event_loop(), kwargs))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(ArtifactCache, name, wrapper)
    return calls


@pytest.mark.parametrize("loaded", [True, False])
def test_later_budgets_are_looked_up_on_the_loop_only_while_the_fronts_are_in_memory(
    tmp_path: Path, loaded: bool
) -> None:
    search = LookupSearch(loaded)
    app, _ = make_app(tmp_path, search=search)
    with TestClient(app) as client:
        wait_ready(client)
        out = [client.post("/subnet", json={"device": DEVICE, "latency_ms": ms}) for ms in (100, 101, 102)]
    assert [r.status_code for r in out] == [200] * 3
    # the first budget of a family fills its memos in the pool; later ones are a lookup, on the loop if in memory
    assert search.on_loop == [False, loaded, loaded]
    # the same answers either way
    reference, _ = make_app(tmp_path / "pool", search=LookupSearch(False))
    with TestClient(reference) as client:
        wait_ready(client)
        again = [client.post("/subnet", json={"device": DEVICE, "latency_ms": ms}).json() for ms in (100, 101, 102)]
    assert [r.json() for r in out] == again


def test_a_new_answer_of_a_built_entry_is_stored_on_the_loop_and_made_durable_behind_the_answer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    puts = _recording(monkeypatch, "put_record")
    synced: list[Path] = []
    monkeypatch.setattr(cache_records, "fsync_file", synced.append)
    app, fakes = make_app(tmp_path, search=LookupSearch(True))
    with TestClient(app) as client:
        wait_ready(client)
        first = client.post("/subnet", json={"device": DEVICE, "latency_ms": 100}).json()
        assert first["files"] == "ready" and len(fakes.build.counter) == 1
        # the board (3x slower) at another budget: its family's first plan, in the pool, another sub-network
        other = client.post("/subnet", json={"device": "board-fake", "latency_ms": 150}).json()
        assert other["arch"] != first["arch"] and len(fakes.build.counter) == 2
        assert [on_loop for on_loop, _ in puts] == [False, False]  # stored by the builds, durably, in threads
        # the board at 3x the budget: the first answer's sub-network (its files built), another answer (record)
        third = client.post("/subnet", json={"device": "board-fake", "latency_ms": 300}).json()
        assert third["arch"] == first["arch"] and third["subnet_id"] != first["subnet_id"]
        assert third["files"] == "ready" and third["sha256"] == first["sha256"]
        assert len(fakes.build.counter) == 2
        assert puts[2:] == [(True, {"durable": False})]  # the entry verified by this process: written on the loop
        assert client.get(f"/subnet/{third['subnet_id']}").json() == third  # visible at once
        deadline = time.monotonic() + 10
        while not synced and time.monotonic() < deadline:
            time.sleep(0.01)
        assert [p.name for p in synced] == [f"{third['subnet_id']}.json"]  # and then fsynced, off the loop
        assert client.post("/subnet", json={"device": "board-fake", "latency_ms": 301}).json() == third
        assert len(puts) == 3  # a repeated answer writes nothing


def test_a_new_budget_of_an_entry_being_built_is_kept_pending_on_the_loop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pendings = _recording(monkeypatch, "put_pending")
    gate = threading.Event()
    app, fakes = make_app(tmp_path, search=LookupSearch(True), build=FakeBuild(gate=gate), answer_wait_s=0)
    with TestClient(app) as client:
        wait_ready(client)
        first = client.post("/subnet", json={"device": DEVICE, "latency_ms": 100}).json()
        assert fakes.build.started.wait(10) and first["files"] == "building"
        second = client.post("/subnet", json={"device": DEVICE, "latency_ms": 100.5}).json()
        assert second["files"] == "building" and second["arch"] == first["arch"]
        assert [on_loop for on_loop, _ in pendings] == [False, True]  # nothing published yet: no file to read
        assert client.get(f"/subnet/{second['subnet_id']}").json()["files"] == "building"
        gate.set()
        deadline = time.monotonic() + 10
        while client.get(f"/subnet/{second['subnet_id']}").json()["files"] != "ready":
            assert time.monotonic() < deadline
            time.sleep(0.02)
    assert len(fakes.build.counter) == 1


def test_soon_runs_once_more_when_asked_while_running_and_logs_failures(caplog: pytest.LogCaptureFixture) -> None:
    async def run() -> tuple[int, int]:
        started, release = threading.Event(), threading.Event()
        runs: list[int] = []

        def work() -> None:
            runs.append(1)
            started.set()
            release.wait(10)

        def broken() -> None:
            raise OSError("disk gone")

        with ThreadPoolExecutor(2) as pool:
            offload = Offload(pool)
            offload.soon(work)
            await asyncio.to_thread(started.wait, 10)
            offload.soon(work)  # asked twice while it runs: one more run, not two
            offload.soon(work)
            release.set()
            offload.soon(broken)
            await offload.drain()
            first = len(runs)
            offload.soon(work)  # idle again: a new run
            await offload.drain()
            return first, len(runs)

    with caplog.at_level(logging.ERROR, logger="easnet_search.service.offload"):
        assert asyncio.run(run()) == (2, 3)
    assert "disk gone" in caplog.text and "background work" in caplog.text
