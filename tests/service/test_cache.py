"""The disk cache and the single-flight helpers on their own."""

from __future__ import annotations

import asyncio
import json
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from service_fakes import leftovers

from easnet_search.service.cache import ArtifactCache, MemoLRU, SingleFlight

KEY = "0123456789abcdef01234567"


def slow_writer(calls: list[int], delay: float = 0.3, size: int = 100):
    def build(folder: Path, publish: object = None) -> None:
        calls.append(1)
        time.sleep(delay)
        (folder / "a.bin").write_bytes(b"a" * size)

    return build


def test_two_worker_processes_build_one_key_once(tmp_path: Path) -> None:
    # two caches on one folder stand for two `--workers` processes: the file lock serialises their builds
    first, second = ArtifactCache(tmp_path, 10**6), ArtifactCache(tmp_path, 10**6)
    first.prepare()
    calls: list[int] = []
    with ThreadPoolExecutor(2) as pool:
        a, b = pool.map(lambda c: c._build_sync(KEY, slow_writer(calls), {}), (first, second))
    assert calls == [1] and a.files == b.files and first.builds + second.builds == 1
    assert leftovers(tmp_path) == []


def test_entries_hold_hashes_and_records(tmp_path: Path) -> None:
    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    entry = asyncio.run(cache.ensure(KEY, slow_writer([], 0), {"x": 1}, None))
    assert entry.files["a.bin"]["bytes"] == 100 and len(entry.sha256("a.bin")) == 64 and entry.meta == {"x": 1}
    rid = cache.record_id(KEY, {"device": "d"})
    assert rid.startswith(KEY + "-") and rid == cache.record_id(KEY, {"device": "d"}) != cache.record_id(KEY, {})
    cache.put_record(rid, {"hello": 1})
    assert cache.get_record(rid) == {"hello": 1}
    assert cache.get_record(KEY + "-" + "0" * 12) is None and cache.get_record("../../x") is None
    with pytest.raises(ValueError, match="24 hex"):
        asyncio.run(cache.ensure("../escape", slow_writer([], 0), {}, None))


def test_eviction_keeps_the_newest_and_the_protected(tmp_path: Path) -> None:
    cache = ArtifactCache(tmp_path, 2500)
    cache.prepare()
    keys = [f"{i:024x}" for i in range(4)]
    for k in keys:
        cache._build_sync(k, slow_writer([], 0, size=1000), {})
        time.sleep(0.01)
    left = [k for _, _, k in cache.entries()]
    assert left == keys[-2:] and cache.total_bytes() <= 2500
    assert cache.evict(protect=keys[-2]) == []


def test_single_flight_survives_a_cancelled_caller() -> None:
    async def scenario() -> tuple[int, list[int]]:
        flight: SingleFlight[str, int] = SingleFlight()
        runs = []

        async def compute() -> int:
            runs.append(1)
            await asyncio.sleep(0.1)
            return 7

        first = asyncio.create_task(flight.run("k", compute))
        await asyncio.sleep(0.01)
        second = asyncio.create_task(flight.run("k", compute))
        await asyncio.sleep(0.01)
        first.cancel()
        value = await second
        assert len(flight) == 0
        return value, runs

    value, runs = asyncio.run(scenario())
    assert value == 7 and runs == [1]


def test_memo_is_bounded_and_does_not_keep_errors() -> None:
    async def scenario() -> list[str]:
        memo: MemoLRU[int, int] = MemoLRU(2)
        calls: list[str] = []

        def compute(k: int):
            async def run() -> int:
                calls.append(f"c{k}")
                if k < 0:
                    raise ValueError("no")
                return k * 10

            return run

        assert await memo.get(1, compute(1)) == 10
        assert await memo.get(1, compute(1)) == 10
        await memo.get(2, compute(2))
        await memo.get(3, compute(3))  # evicts 1
        await memo.get(1, compute(1))
        for _ in range(2):
            with pytest.raises(ValueError):
                await memo.get(-1, compute(-1))
        assert len(memo) == 2
        return calls

    assert asyncio.run(scenario()) == ["c1", "c2", "c3", "c1", "c-1", "c-1"]


def test_a_crash_between_files_and_index_leaves_no_entry(tmp_path: Path) -> None:
    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    stop = threading.Event()

    def crashing(folder: Path, publish: object = None) -> None:
        (folder / "a.bin").write_bytes(b"half")
        stop.set()
        raise KeyboardInterrupt  # not even an Exception: the staging folder still goes

    with pytest.raises(KeyboardInterrupt):
        cache._build_sync(KEY, crashing, {})
    assert stop.is_set() and cache.lookup(KEY) is None and leftovers(tmp_path) == []


def test_files_published_before_the_build_ends_are_served_only_while_intact(tmp_path: Path) -> None:
    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    seen: dict[str, object] = {}

    def build(folder: Path, publish) -> None:  # type: ignore[no-untyped-def]
        (folder / "weights.safetensors").write_bytes(b"w" * 100)
        assert cache.open_early(KEY, "weights.safetensors") is None  # not published yet
        assert cache.known_early_sha256(KEY) == {} and cache.absent(KEY)  # said by stats alone
        publish()
        assert cache.known_early_sha256(KEY) is None  # published: to be read and checked (early_sha256)
        entry, handle = cache.open_early(KEY, "weights.safetensors")  # type: ignore[misc]
        with handle:
            seen["early"] = (handle.read(), entry.sha256("weights.safetensors"))
        seen["sha"] = cache.early_sha256(KEY)
        assert cache.lookup(KEY) is None  # the entry itself is not complete
        (folder / "weights.safetensors").write_bytes(b"x" * 100)  # altered after publication: not served
        seen["altered"] = cache.open_early(KEY, "weights.safetensors")
        (folder / "weights.safetensors").write_bytes(b"w" * 100)
        (folder / "model.onnx").write_bytes(b"o" * 10)

    entry = cache._build_sync(KEY, build, {})
    body, sha = seen["early"]  # type: ignore[misc]
    assert body == b"w" * 100 and sha == entry.sha256("weights.safetensors")
    assert seen["sha"] == {"weights.safetensors": sha} and seen["altered"] is None
    # once the entry is complete nothing is early any more
    assert cache.open_early(KEY, "weights.safetensors") is None and cache.early_sha256(KEY) == {}
    assert not cache.absent(KEY) and cache.known_early_sha256(KEY) == {}


def test_an_early_marker_naming_another_folder_is_ignored(tmp_path: Path) -> None:
    import json

    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    (tmp_path / "secret").write_bytes(b"s")
    sha = "0" * 64
    doc = {"key": KEY, "files": {"secret": {"bytes": 1, "sha256": sha}}, "meta": {"folder": "."}}
    (tmp_path / ".early" / f"{KEY}.json").write_text(json.dumps(doc))
    assert cache.open_early(KEY, "secret") is None and cache.early_sha256(KEY) == {}


def test_a_lookup_marks_its_entry_used_at_most_once_per_interval(tmp_path: Path, monkeypatch) -> None:
    from easnet_search.service import cache as cache_module

    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    cache._build_sync(KEY, slow_writer([], 0), {})
    marker = tmp_path / KEY / "entry.json"
    old = marker.stat().st_mtime_ns - 10**9 * 3600  # used an hour ago
    os.utime(marker, ns=(old, old))
    assert cache.lookup(KEY) is not None and marker.stat().st_mtime_ns > old  # an old mark is renewed
    renewed = marker.stat().st_mtime_ns
    monkeypatch.setattr(cache_module, "TOUCH_EVERY_S", 3600.0)
    assert cache.lookup(KEY) is not None and marker.stat().st_mtime_ns == renewed  # a fresh one is left


def test_an_edited_entry_json_is_read_again_and_a_forged_hash_caught(tmp_path: Path) -> None:
    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    cache._build_sync(KEY, slow_writer([], 0), {})
    assert cache.lookup(KEY) is not None
    marker = tmp_path / KEY / "entry.json"
    st = marker.stat()
    forged = json.loads(marker.read_bytes())
    forged["files"]["a.bin"]["sha256"] = "0" * 64
    marker.write_text(json.dumps(forged))
    os.utime(marker, ns=(st.st_atime_ns, st.st_mtime_ns))  # the mtime put back: ctime and size still differ
    assert cache.lookup(KEY) is None and not (tmp_path / KEY).exists()  # moved aside, rebuilt on request


def test_a_repeated_record_is_not_rewritten_and_a_damaged_one_is(tmp_path: Path) -> None:
    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    cache._build_sync(KEY, slow_writer([], 0), {})
    rid = cache.record_id(KEY, {"device": "d"})
    cache.put_record(rid, {"hello": 1})
    path = tmp_path / KEY / "records" / f"{rid}.json"
    first = path.stat().st_ino
    cache.put_record(rid, {"hello": 1})
    assert path.stat().st_ino == first  # the same file: nothing written
    path.write_bytes(b"{damaged")
    cache.put_record(rid, {"hello": 1})
    assert cache.get_record(rid) == {"hello": 1}
    cache.put_record(rid, {"hello": 2})  # another answer under the id replaces it
    assert cache.get_record(rid) == {"hello": 2}


def test_known_entry_answers_from_memory_only_while_nothing_changed(tmp_path: Path) -> None:
    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    cache._build_sync(KEY, slow_writer([], 0), {})
    fresh = ArtifactCache(tmp_path, 10**6)
    assert fresh.known_entry(KEY) is None  # nothing read by this process yet: lookup first
    assert fresh.lookup(KEY) is not None and fresh.known_entry(KEY) == fresh.lookup(KEY)
    data = tmp_path / KEY / "a.bin"
    st = data.stat()
    flipped = bytearray(data.read_bytes())
    flipped[0] ^= 1
    data.write_bytes(bytes(flipped))
    os.utime(data, ns=(st.st_atime_ns, st.st_mtime_ns))  # same size and mtime: the ctime tells
    assert fresh.known_entry(KEY) is None and fresh.lookup(KEY) is None  # re-hashed, found forged, moved aside


def test_a_record_is_known_only_as_last_stored_with_no_pending_left(tmp_path: Path) -> None:
    from easnet_search.service.cache_records import record_bytes

    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    cache._build_sync(KEY, slow_writer([], 0), {})
    rid = cache.record_id(KEY, {"device": "d"})
    cache.put_pending(rid, {"hello": 0})
    cache.put_record(rid, {"hello": 1})
    assert not cache.record_known(rid, record_bytes({"hello": 1}))  # its pending answer is still there
    cache.drop_pending(rid)
    assert cache.record_known(rid, record_bytes({"hello": 1}))
    assert not cache.record_known(rid, record_bytes({"hello": 2}))
    (tmp_path / KEY / "records" / f"{rid}.json").write_bytes(record_bytes({"hello": 1}))  # rewritten by another
    assert not cache.record_known(rid, record_bytes({"hello": 1}))


def test_records_written_without_fsync_are_synced_once(tmp_path: Path, monkeypatch) -> None:
    from easnet_search.service import cache_records

    synced: list[Path] = []
    monkeypatch.setattr(cache_records, "fsync_file", synced.append)
    cache = ArtifactCache(tmp_path, 10**6)
    cache.prepare()
    cache._build_sync(KEY, slow_writer([], 0), {})
    fast, durable = cache.record_id(KEY, {"device": "d"}), cache.record_id(KEY, {"device": "e"})
    cache.put_record(fast, {"hello": 1}, durable=False)
    assert cache.get_record(fast) == {"hello": 1}  # visible before it is synced
    cache.put_record(fast, {"hello": 1}, durable=False)  # the same bytes: nothing written, nothing more to sync
    cache.put_record(durable, {"hello": 2})  # fsynced as it was written
    assert cache.sync_records() == 1 and [p.name for p in synced] == [f"{fast}.json"]
    assert cache.sync_records() == 0
