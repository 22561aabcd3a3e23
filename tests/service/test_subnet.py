"""POST /subnet and the downloads, on fake services: answers, errors, caching, concurrency, eviction."""

from __future__ import annotations

import dataclasses
import hashlib
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from service_fakes import FakeBuild, Fakes, FakeSearch, FakeTable, leftovers, make_app, wait_ready

from easnet_search.arch import Arch
from easnet_search.service import cache as cache_module

Served = tuple[TestClient, Fakes, Path]


def post(client: TestClient, **body: object) -> dict:
    r = client.post("/subnet", json=body)
    assert r.status_code == 200, r.text
    return r.json()


def test_post_subnet_answers_the_issue_fields(served: Served) -> None:
    client, fakes, _ = served
    out = post(client, device="cpu-fake", latency_ms=100)
    assert set(out) == {
        "subnet_id", "arch", "predicted_epe", "predicted_epe_unit", "predicted_latency_ms", "params", "flops",
        "device", "resolution", "run_resolution", "resize_ms", "weights_url", "onnx_url", "sha256", "files",
        "files_error", "artifacts", "openvino_xml_url", "openvino_bin_url", "latency_source", "profiled_on",
        "objective", "max_disparity_px",
    }  # fmt: skip
    assert out["latency_source"] == "other-machine" and out["profiled_on"] is None  # a fake table records no key
    assert out["openvino_xml_url"] is None  # an onnxruntime table: no OpenVINO IR
    assert out["files"] == "ready" and out["files_error"] is None
    assert out["sha256"]["weights"] and out["sha256"]["onnx"] and out["sha256"]["openvino_xml"] is None
    assert out["predicted_epe_unit"]  # what the EPE measures, said with it
    table = FakeTable("cpu-fake")
    arch = Arch.from_json(out["arch"])
    assert out["predicted_latency_ms"] == pytest.approx(table.predict(arch)) and out["predicted_latency_ms"] <= 100
    assert out["device"] == "cpu-fake" and out["resolution"] == "96x192"
    assert out["run_resolution"] == "96x192" and out["resize_ms"] == 0  # run at the camera's resolution
    assert out["weights_url"].endswith(f"/subnet/{out['subnet_id']}/weights")
    assert out["onnx_url"].endswith(f"/subnet/{out['subnet_id']}/onnx")
    assert client.get(f"/subnet/{out['subnet_id']}").json() == out
    assert len(fakes.build.counter) == 1


def test_downloads_match_their_sha256_and_carry_etag_and_length(client: TestClient) -> None:
    out = post(client, device="cpu-fake", latency_ms=100)
    for kind, url in (("weights", out["weights_url"]), ("onnx", out["onnx_url"])):
        r = client.get(url)
        assert r.status_code == 200
        digest = hashlib.sha256(r.content).hexdigest()
        assert digest == out["sha256"][kind]
        assert r.headers["etag"] == f'"{digest}"'
        assert int(r.headers["content-length"]) == len(r.content) > 0
        again = client.get(url, headers={"If-None-Match": r.headers["etag"]})
        assert again.status_code == 304 and again.content == b""
        assert client.get(url, headers={"If-None-Match": '"other"'}).status_code == 200


def test_resolution_defaults_to_the_table_and_a_larger_camera_needs_resize_figures(client: TestClient) -> None:
    assert post(client, device="cpu-fake", latency_ms=100, resolution="96x192")["resolution"] == "96x192"
    r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100, "resolution": "540x960"})
    assert r.status_code == 422 and "96x192" in r.json()["detail"] and "easnet profile" in r.json()["detail"]
    for bad in ("abc", "96x", "96X192x3", "10x10", "0x0", " 96x192"):
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100, "resolution": bad})
        assert r.status_code == 422, (bad, r.text)


def test_a_device_name_from_the_metadata_picks_its_table_by_resolution(client: TestClient) -> None:
    assert post(client, device="board", latency_ms=1000, resolution="192x384")["device"] == "board-fake-192x384"
    assert post(client, device="board", latency_ms=1000, resolution="96x192")["device"] == "board-fake"
    # no camera given and no table at 540x960: the family's largest resolution is the camera (the fakes have
    # no resize figures, so the 96x192 table cannot serve it)
    assert post(client, device="board", latency_ms=1000)["device"] == "board-fake-192x384"
    assert post(client, device="cpu", latency_ms=100)["device"] == "cpu-fake"


def test_unknown_device_is_404_listing_the_known_tables(client: TestClient) -> None:
    r = client.post("/subnet", json={"device": "toaster", "latency_ms": 100})
    assert r.status_code == 404
    assert "toaster" in r.json()["detail"] and r.json()["known"] == ["board-fake", "board-fake-192x384", "cpu-fake"]


@pytest.mark.parametrize(
    "body",
    [
        {"device": "cpu-fake"},
        {"device": "cpu-fake", "latency_ms": "100"},
        {"device": "cpu-fake", "latency_ms": True},
        {"device": "cpu-fake", "latency_ms": None},
        {"device": "cpu-fake", "latency_ms": [100]},
        {"device": "cpu-fake", "latency_ms": 0},
        {"device": "cpu-fake", "latency_ms": -5},
        {"device": "cpu-fake", "latency_ms": 1e12},
        {"latency_ms": 100},
        {"device": "", "latency_ms": 100},
        {"device": "cpu-fake", "latency_ms": 100, "budget": 3},
    ],
)
def test_bad_requests_are_422(client: TestClient, body: dict) -> None:
    r = client.post("/subnet", json=body)
    assert r.status_code == 422, r.text
    assert isinstance(r.json()["detail"], list) and r.json()["detail"][0]["loc"][0] == "body"


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_non_finite_latency_is_422(client: TestClient, literal: str) -> None:
    body = '{"device": "cpu-fake", "latency_ms": ' + literal + "}"
    r = client.post("/subnet", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text


def test_malformed_json_and_wrong_content_are_422(client: TestClient) -> None:
    assert client.post("/subnet", content=b"{not json", headers={"content-type": "application/json"}).status_code == 422
    assert client.post("/subnet", content=b"\xff\xfe", headers={"content-type": "application/json"}).status_code == 422
    assert client.post("/subnet", json=[1, 2]).status_code == 422


def test_the_latency_limit_is_a_setting(tmp_path: Path) -> None:
    app, _ = make_app(tmp_path, max_latency_ms=500)
    with TestClient(app) as client:
        wait_ready(client)
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 501})
        assert r.status_code == 422 and "EASNET_MAX_LATENCY_MS" in r.json()["detail"][0]["msg"]
        assert client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 500}).status_code == 200


def test_a_camera_over_the_pixel_limit_is_422_naming_the_setting(tmp_path: Path) -> None:
    app, fakes = make_app(tmp_path)
    with TestClient(app) as client:
        wait_ready(client)
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100, "resolution": "2160x3840"})
        assert r.status_code == 422, r.text
        detail = r.json()["detail"][0]
        assert detail["loc"][-1] == "resolution" and "EASNET_MAX_PIXELS" in detail["msg"]
        assert len(fakes.build.counter) == 0


def test_a_budget_nothing_meets_is_422_with_the_fastest_latency(served: Served) -> None:
    client, fakes, _ = served
    fastest = FakeTable("cpu-fake").fastest()[1]
    r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": fastest / 2})
    assert r.status_code == 422
    assert r.json()["fastest_ms"] == pytest.approx(fastest) and f"{fastest:.3f}" in r.json()["detail"]
    assert r.json()["device"] == "cpu-fake" and len(fakes.build.counter) == 0


def test_the_search_saying_infeasible_is_422_too(tmp_path: Path) -> None:
    class Refusing(FakeSearch):
        def __call__(self, table, budget_ms):  # type: ignore[no-untyped-def]
            from easnet_search.search.budget import NoFeasibleArch

            raise NoFeasibleArch(budget_ms, 42.5, table.name)

    app, _ = make_app(tmp_path, search=Refusing())
    with TestClient(app) as client:
        wait_ready(client)
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        assert r.status_code == 422 and r.json()["fastest_ms"] == 42.5 and r.json()["device"] == "cpu-fake"


@pytest.mark.parametrize("sid", ["nope", "0" * 24 + "-" + "0" * 12, "A" * 24 + "-" + "b" * 12, "0" * 36])
def test_unknown_subnet_ids_are_404(client: TestClient, sid: str) -> None:
    for suffix in ("", "/weights", "/onnx"):
        r = client.get(f"/subnet/{sid}{suffix}")
        assert r.status_code == 404, (sid, suffix, r.text)
        assert "POST /subnet" in r.json()["detail"]
    post(client, device="cpu-fake", latency_ms=100)
    assert client.get("/subnet/..%2F..%2Fetc%2Fpasswd/weights").status_code == 404


def test_bodies_over_the_limit_are_413(tmp_path: Path) -> None:
    app, fakes = make_app(tmp_path, max_body_bytes=200)
    with TestClient(app) as client:
        wait_ready(client)
        big = {"device": "cpu-fake", "latency_ms": 100, "pad": "x" * 500}
        r = client.post("/subnet", json=big)
        assert r.status_code == 413 and "EASNET_MAX_BODY_BYTES" in r.json()["detail"]

        def chunks():  # no Content-Length: the limit is counted as the body streams in
            for _ in range(10):
                yield b"x" * 50

        r = client.post("/subnet", content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413
        assert client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100}).status_code == 200
        assert len(fakes.search.counter) == 1


def test_a_cached_arch_is_built_once(served: Served) -> None:
    client, fakes, _ = served
    first = post(client, device="cpu-fake", latency_ms=100)
    second = post(client, device="cpu-fake", latency_ms=100)
    assert second == first
    assert len(fakes.search.counter) == 1  # the search result is memoised too
    third = post(client, device="cpu-fake", latency_ms=100.5)  # another budget, same arch
    assert third["arch"] == first["arch"] and third["sha256"] == first["sha256"]
    assert len(fakes.build.counter) == 1 and len(fakes.search.counter) == 2
    other = post(client, device="cpu-fake", latency_ms=60)
    assert other["arch"] != first["arch"] and len(fakes.build.counter) == 2


def test_the_same_arch_on_two_devices_shares_files_but_not_the_answer(served: Served) -> None:
    client, fakes, _ = served
    a = post(client, device="cpu-fake", latency_ms=100)
    b = post(client, device="board-fake", latency_ms=300)  # 3x slower board, 3x budget: same arch
    assert a["arch"] == b["arch"] and a["sha256"] == b["sha256"] and len(fakes.build.counter) == 1
    assert a["subnet_id"] != b["subnet_id"] and a["subnet_id"].split("-")[0] == b["subnet_id"].split("-")[0]
    assert client.get(f"/subnet/{b['subnet_id']}").json()["device"] == "board-fake"


def test_concurrent_requests_for_one_arch_build_it_once(tmp_path: Path) -> None:
    build = FakeBuild(delay=0.4)
    app, fakes = make_app(tmp_path, build=build, search=FakeSearch(delay=0.1))
    with TestClient(app) as client:
        wait_ready(client)
        budgets = [100.0] * 6 + [100.25] * 6  # two memo keys, one arch
        with ThreadPoolExecutor(12) as pool:
            answers = list(
                pool.map(lambda b: client.post("/subnet", json={"device": "cpu-fake", "latency_ms": b}), budgets)
            )
    assert all(r.status_code == 200 for r in answers)
    assert len({r.json()["sha256"]["weights"] for r in answers}) == 1
    assert len(fakes.build.counter) == 1
    assert len(fakes.search.counter) == 2


def test_health_and_cached_answers_are_served_while_builds_fill_the_pool(tmp_path: Path) -> None:
    gate = threading.Event()
    build = FakeBuild(gate=gate)
    gate.set()
    app, _ = make_app(tmp_path, build=build, worker_threads=1)  # one heavy thread: a build occupies all of it
    with TestClient(app) as client:
        wait_ready(client)
        cached = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 60})
        assert cached.status_code == 200
        gate.clear()
        build.started.clear()
        busy = [
            threading.Thread(
                target=client.post, args=("/subnet",), kwargs={"json": {"device": "cpu-fake", "latency_ms": b}}
            )
            for b in (100, 45)
        ]
        for t in busy:
            t.start()
        assert build.started.wait(10), "no build started"
        # answered while a build holds the only heavy thread (it waits on the gate): nothing waited for it
        assert client.get("/healthz").status_code == 200
        assert client.get(f"/subnet/{cached.json()['subnet_id']}").status_code == 200
        assert client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 60}).json() == cached.json()
        assert client.get(cached.json()["weights_url"]).status_code == 200
        assert all(t.is_alive() for t in busy) and not gate.is_set()
        gate.set()
        for t in busy:
            t.join(30)
        assert len(build.counter) == 3


def test_least_recently_used_entries_are_evicted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # each entry is ~2 x 20 kB of files + entry.json + records: two fit in 100 kB, three do not
    monkeypatch.setattr(cache_module, "TOUCH_EVERY_S", 0.0)  # every use marks its entry (1 s apart otherwise)
    app, fakes = make_app(tmp_path, build=FakeBuild(size=20_000), cache_max_bytes=100_000)
    with TestClient(app) as client:
        wait_ready(client)
        a = post(client, device="cpu-fake", latency_ms=100)
        time.sleep(0.02)
        b = post(client, device="cpu-fake", latency_ms=60)
        time.sleep(0.02)
        assert client.get(a["weights_url"]).status_code == 200  # a is now more recent than b
        time.sleep(0.02)
        c = post(client, device="cpu-fake", latency_ms=45)
        assert len({a["subnet_id"], b["subnet_id"], c["subnet_id"]}) == 3 and len(fakes.build.counter) == 3
        assert client.get(f"/subnet/{b['subnet_id']}").status_code == 404
        assert client.get(b["onnx_url"]).status_code == 404
        for kept in (a, c):
            assert client.get(f"/subnet/{kept['subnet_id']}").status_code == 200
            assert client.get(kept["onnx_url"]).status_code == 200
        cache = tmp_path / "data" / "cache"
        assert sum(p.stat().st_size for p in cache.rglob("*") if p.is_file()) <= 100_000
        again = post(client, device="cpu-fake", latency_ms=60)  # an evicted arch is built again on request
        assert again["sha256"] == b["sha256"] and len(fakes.build.counter) == 4
        assert leftovers(cache) == []


def test_an_entry_larger_than_the_bound_is_still_served(tmp_path: Path) -> None:
    app, _ = make_app(tmp_path, build=FakeBuild(size=5000), cache_max_bytes=1000)
    with TestClient(app) as client:
        wait_ready(client)
        out = post(client, device="cpu-fake", latency_ms=100)
        assert client.get(out["weights_url"]).status_code == 200


def test_a_failing_build_leaves_nothing_behind(tmp_path: Path) -> None:
    app, fakes = make_app(tmp_path, build=FakeBuild(fail=True))
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        # the answer stands; its files failed, saying why, and the next POST retries
        assert r.status_code == 200 and r.json()["files"] == "failed" and r.json()["files_error"]
        fakes.build.fail = False
        again = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        assert again.status_code == 200 and again.json()["files"] == "ready"
    cache = tmp_path / "data" / "cache"
    assert leftovers(cache) == []
    assert len([p for p in cache.iterdir() if not p.name.startswith(".")]) == 1


def test_leftovers_of_a_crash_are_cleaned_at_startup(tmp_path: Path) -> None:
    cache = tmp_path / "data" / "cache"
    (cache / ".staging-0123456789abcdef01234567-xyz").mkdir(parents=True)
    (cache / ".staging-0123456789abcdef01234567-xyz" / "weights.safetensors").write_bytes(b"half")
    (cache / "0123456789abcdef01234567").mkdir()  # an entry without entry.json is incomplete
    (cache / "0123456789abcdef01234567" / "model.onnx").write_bytes(b"half")
    (cache / ".early").mkdir()  # the weights the crashed build had published
    (cache / ".early" / "0123456789abcdef01234567.json").write_text("{}")
    app, _ = make_app(tmp_path)
    with TestClient(app) as client:
        wait_ready(client)
    assert sorted(p.name for p in cache.iterdir()) == [".early", ".locks", ".pending"]
    assert not list((cache / ".early").iterdir())


class _RefinementSearch(FakeSearch):
    """Answers every budget with the fake's choice, made to run ``r`` refinement stages."""

    def __init__(self, r: int) -> None:
        super().__init__()
        self.r = r

    def __call__(self, table, budget_ms):  # noqa: ANN001, ANN204
        choice = super().__call__(table, budget_ms)
        return dataclasses.replace(choice, arch=choice.arch.with_refinement(self.r))


@pytest.mark.parametrize("r", [0, 1])
def test_a_sub_network_without_full_refinement_is_answered_and_built(tmp_path: Path, r: int) -> None:
    """``POST /subnet`` may answer an ``r < 2`` sub-network: its arch carries ``r``, its build gets that arch."""
    app, fakes = make_app(tmp_path, search=_RefinementSearch(r))
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        out = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100}).json()
        assert out["arch"]["r"] == r and Arch.from_json(out["arch"]).r == r
        again = client.get(f"/subnet/{out['subnet_id']}").json()
        assert again["arch"] == out["arch"]
    assert fakes.build.counter.calls == [Arch.from_json(out["arch"]).id]  # built once, for the r-arch


def test_a_service_with_its_own_predictor_answers_epe_only(served: Served) -> None:
    client, _, _ = served
    r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100, "objective": "d1"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "objective"], r.text
    assert "epe" in r.json()["detail"][0]["msg"]
