"""POST /subnet answers at once; the files are built behind the answer and the downloads say when they are ready."""

from __future__ import annotations

import hashlib
import threading
import time
from pathlib import Path

from fastapi.testclient import TestClient
from service_fakes import FakeBuild, make_app, wait_ready

BODY = {"device": "cpu-fake", "latency_ms": 100}


def _until_ready(client: TestClient, sid: str, timeout: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        out = client.get(f"/subnet/{sid}").json()
        if out["files"] != "building" or time.monotonic() > deadline:
            return out
        time.sleep(0.02)


def test_the_answer_comes_before_the_files_and_the_downloads_wait_for_them(tmp_path: Path) -> None:
    gate = threading.Event()
    app, fakes = make_app(tmp_path, build=FakeBuild(gate=gate), answer_wait_s=0)
    with TestClient(app) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY)
        assert out.status_code == 200, out.text
        out = out.json()
        assert out["files"] == "building" and out["sha256"] is None and out["arch"] and out["subnet_id"]
        assert out["artifacts"] == {k: {"state": "building", "sha256": None} for k in ("weights", "onnx")}
        assert fakes.build.started.wait(10)
        # the answer is there for GET at once, and the downloads say "not yet" with Retry-After
        assert client.get(f"/subnet/{out['subnet_id']}").json()["files"] == "building"
        for kind in ("weights", "onnx"):
            r = client.get(out[f"{kind}_url"])
            assert r.status_code == 503 and int(r.headers["retry-after"]) > 0 and "being built" in r.text
        # a second request for the same answer joins the build in flight
        assert client.post("/subnet", json=BODY).json()["files"] == "building"
        gate.set()
        done = _until_ready(client, out["subnet_id"])
        assert done["files"] == "ready" and done["files_error"] is None
        assert {k: v for k, v in done.items() if k not in ("files", "sha256", "artifacts")} == {
            k: v for k, v in out.items() if k not in ("files", "sha256", "artifacts")
        }
        assert done["artifacts"] == {k: {"state": "ready", "sha256": done["sha256"][k]} for k in ("weights", "onnx")}
        for kind in ("weights", "onnx"):
            body = client.get(out[f"{kind}_url"]).content
            assert hashlib.sha256(body).hexdigest() == done["sha256"][kind]
        assert client.post("/subnet", json=BODY).json()["files"] == "ready"
    assert len(fakes.build.counter) == 1


def test_the_weights_download_while_the_onnx_export_still_builds(tmp_path: Path) -> None:
    """The weights are published once written: GET /subnet/{id} says so (artifacts) and they download (200, their
    sha256 and ETag) while the ONNX file answers 503 with Retry-After until the build ends; files stays building."""
    exports = threading.Event()
    app, fakes = make_app(tmp_path, build=FakeBuild(exports_gate=exports), answer_wait_s=0)
    try:
        with TestClient(app) as client:
            wait_ready(client)
            out = client.post("/subnet", json=BODY).json()
            assert fakes.build.published.wait(10)
            now = client.get(f"/subnet/{out['subnet_id']}").json()
            assert now["files"] == "building" and now["sha256"] is None
            weights_sha = now["artifacts"]["weights"]["sha256"]
            assert now["artifacts"] == {
                "weights": {"state": "ready", "sha256": weights_sha},
                "onnx": {"state": "building", "sha256": None},
            }
            r = client.get(out["weights_url"])
            assert r.status_code == 200 and hashlib.sha256(r.content).hexdigest() == weights_sha
            assert r.headers["etag"] == f'"{weights_sha}"' and "immutable" in r.headers["cache-control"]
            assert client.get(out["weights_url"], headers={"Range": "bytes=0-9"}).status_code == 206
            onnx = client.get(out["onnx_url"])
            assert onnx.status_code == 503 and int(onnx.headers["retry-after"]) > 0
            # a POST for the same answer says the same
            again = client.post("/subnet", json=BODY).json()
            assert again["files"] == "building" and again["artifacts"]["weights"]["state"] == "ready"
            exports.set()
            done = _until_ready(client, out["subnet_id"])
            assert done["files"] == "ready" and done["sha256"]["weights"] == weights_sha
            assert hashlib.sha256(client.get(out["onnx_url"]).content).hexdigest() == done["sha256"]["onnx"]
            assert not list((tmp_path / "data" / "cache" / ".early").iterdir())  # the marker went with the build
    finally:
        exports.set()


def test_a_build_that_fails_after_its_weights_withdraws_them(tmp_path: Path) -> None:
    app, _ = make_app(tmp_path, build=FakeBuild(fail=True), answer_wait_s=30)
    with TestClient(app) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        assert out["files"] == "failed"
        assert out["artifacts"]["weights"] == {"state": "failed", "sha256": None}
        assert client.get(out["weights_url"]).status_code == 503
        assert not list((tmp_path / "data" / "cache" / ".early").iterdir())


def test_searches_are_answered_while_builds_hold_every_build_thread(tmp_path: Path) -> None:
    gate = threading.Event()
    app, fakes = make_app(tmp_path, build=FakeBuild(gate=gate), answer_wait_s=0, worker_threads=1)
    try:
        with TestClient(app) as client:
            wait_ready(client)
            first = client.post("/subnet", json=BODY).json()
            assert fakes.build.started.wait(10) and first["files"] == "building"
            # another budget (another search), and one nothing meets: neither waits for the build
            other = client.post("/subnet", json={**BODY, "latency_ms": 45})
            assert other.status_code == 200 and other.json()["files"] in ("building", "ready")
            impossible = client.post("/subnet", json={**BODY, "latency_ms": 0.001})
            assert impossible.status_code == 422
            assert not gate.is_set()
            gate.set()
            assert _until_ready(client, first["subnet_id"])["files"] == "ready"
    finally:
        gate.set()


def test_wait_true_blocks_until_the_files_are_built(tmp_path: Path) -> None:
    gate = threading.Event()
    app, fakes = make_app(tmp_path, build=FakeBuild(gate=gate), answer_wait_s=0)
    with TestClient(app) as client:
        wait_ready(client)
        opener = threading.Timer(0.3, gate.set)
        opener.start()
        out = client.post("/subnet?wait=true", json=BODY).json()
        assert out["files"] == "ready" and out["sha256"]["weights"]
        assert client.get(out["weights_url"]).status_code == 200


def test_a_failed_build_is_reported_with_its_reason_and_the_next_post_retries(tmp_path: Path) -> None:
    app, fakes = make_app(tmp_path, build=FakeBuild(fail=True), answer_wait_s=0)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        failed = _until_ready(client, out["subnet_id"])
        assert failed["files"] == "failed" and failed["files_error"]
        r = client.get(out["weights_url"])
        assert r.status_code == 503 and "failed" in r.json()["detail"] and "POST /subnet again" in r.json()["detail"]
        fakes.build.fail = False
        client.post("/subnet", json=BODY)
        assert _until_ready(client, out["subnet_id"])["files"] == "ready"
        assert client.get(out["weights_url"]).status_code == 200
    assert len(fakes.build.counter) == 2


def test_another_server_process_gives_a_pending_answer_too(tmp_path: Path) -> None:
    """Answers are kept on disk while their files are not built: a second worker process can give them."""
    gate = threading.Event()
    app, fakes = make_app(tmp_path, build=FakeBuild(gate=gate), answer_wait_s=0)
    other, _ = make_app(tmp_path, answer_wait_s=0)
    try:
        with TestClient(app) as client, TestClient(other) as second:
            wait_ready(client)
            wait_ready(second)
            out = client.post("/subnet", json=BODY).json()
            assert fakes.build.started.wait(10)
            seen = second.get(f"/subnet/{out['subnet_id']}")
            assert seen.status_code == 200 and seen.json()["files"] in ("building", "not_built")
            assert second.get(out["weights_url"]).status_code == 503
            gate.set()
            assert _until_ready(client, out["subnet_id"])["files"] == "ready"
            assert second.get(f"/subnet/{out['subnet_id']}").json()["files"] == "ready"
            assert second.get(out["weights_url"]).status_code == 200
    finally:
        gate.set()


def test_an_openvino_table_answers_with_its_ir_and_other_tables_do_not_pay_for_it(tmp_path: Path) -> None:
    from service_fakes import FakeTable, default_tables

    ov = FakeTable("cpu-ov-fake", meta={"device": "cpu", "backend": "openvino", "dtype": "bf16"})
    app, fakes = make_app(tmp_path, tables=[*default_tables(), ov])
    with TestClient(app) as client:
        wait_ready(client)
        out = client.post("/subnet", json={**BODY, "device": "cpu-ov-fake"}).json()
        assert out["files"] == "ready" and out["openvino_xml_url"].endswith("/openvino.xml")
        for kind in ("openvino_xml", "openvino_bin", "weights", "onnx"):
            r = client.get(out[f"{kind}_url"])
            assert r.status_code == 200 and hashlib.sha256(r.content).hexdigest() == out["sha256"][kind]
        assert client.get(out["openvino_xml_url"]).headers["content-type"].startswith("application/xml")
        assert client.get(f"/subnet/{out['subnet_id']}").json() == out
        plain = client.post("/subnet", json=BODY).json()  # the same arch on an onnxruntime table
        assert plain["arch"] == out["arch"] and plain["openvino_xml_url"] is None
        assert plain["sha256"]["openvino_xml"] is None and plain["sha256"]["weights"] == out["sha256"]["weights"]
        assert client.get(f"/subnet/{plain['subnet_id']}/openvino.xml").status_code == 404
    assert len(fakes.build.openvino) == 1 and len(fakes.build.counter) == 2  # only the OpenVINO answer had the IR


def test_a_build_ending_between_the_reads_of_a_get_is_ready_not_unknown(tmp_path: Path, monkeypatch) -> None:
    """The end of a build stores the answer's record, then drops its pending copy: a GET or download that missed
    the record and then the pending copy looks once more (it was a 404, or "not_built", under load)."""
    from easnet_search.service.cache import ArtifactCache

    gate = threading.Event()
    app, _ = make_app(tmp_path, build=FakeBuild(gate=gate), answer_wait_s=0)
    with TestClient(app) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        assert out["files"] == "building"
        real = ArtifactCache.get_pending

        def pending_after_the_build(cache: ArtifactCache, record_id: str) -> dict | None:
            gate.set()  # the build ends between this request's read of the record and of the pending copy
            deadline = time.monotonic() + 10
            while real(cache, record_id) is not None and time.monotonic() < deadline:
                time.sleep(0.01)
            return real(cache, record_id)

        monkeypatch.setattr(ArtifactCache, "get_pending", pending_after_the_build)
        assert client.get(f"/subnet/{out['subnet_id']}").json()["files"] == "ready"
    gate.clear()
    app, _ = make_app(tmp_path / "again", build=FakeBuild(gate=gate), answer_wait_s=0)
    monkeypatch.setattr(ArtifactCache, "get_pending", real)
    with TestClient(app) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        monkeypatch.setattr(ArtifactCache, "get_pending", pending_after_the_build)
        assert client.get(out["weights_url"]).status_code == 200
