"""A real ``easnet serve`` process on loopback: search, download, load and run the weights and the ONNX export."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import onnxruntime as ort
import pytest
import torch
from serve_process import TABLE, start_server
from service_fakes import real_table_json

from easnet_search import load_subnet, normalize_image
from easnet_search.latency import LatencyTable

pytestmark = pytest.mark.slow  # a real server process


TOKEN = "serve-test-token"


def _predictor_missing() -> str | None:
    from easnet_search.search.predictor import AccuracyPredictor

    try:
        AccuracyPredictor.default()
    except ValueError as exc:
        return str(exc)
    return None


@pytest.fixture
def server(tmp_path: Path, real_fronts: Path) -> Iterator[tuple[str, Path]]:
    """``easnet serve`` with its state in ``tmp_path`` and one small latency table; its base URL."""
    missing = _predictor_missing()
    if missing:  # the predictor ships in the repository: without it the installation is broken, not the test
        pytest.fail(f"no accuracy predictor to search with: {missing}")
    uploads = tmp_path / "tables"
    LatencyTable.from_json(real_table_json(), name=TABLE).save(uploads / f"{TABLE}.json")
    env = {
        "EASNET_DATA_DIR": str(tmp_path / "data"),
        "EASNET_UPLOAD_DIR": str(uploads),
        "EASNET_TABLES_DIR": str(tmp_path / "no-such-dir"),
        "EASNET_RECALIBRATE": "0",
        "EASNET_WORKER_THREADS": "2",
        "EASNET_API_TOKEN": TOKEN,
        "EASNET_FRONTS_DIR": str(real_fronts),  # the table's front: answered by lookup, nothing built beside
    }
    server = start_server(tmp_path, env)
    try:
        yield server.base, tmp_path
    finally:
        code = server.stop()
    log = server.log()
    assert code == 0, log
    # the service's own lines reach the log under easnet serve: readiness, builds with their time, access lines
    assert "service ready" in log and "built " in log and '"path": "/subnet"' in log, log


def test_easnet_serve_end_to_end(server: tuple[str, Path]) -> None:
    base, tmp_path = server
    with httpx.Client(base_url=base, timeout=300) as http:
        assert http.get("/healthz").json() == {"status": "ok"}
        assert http.get("/docs").status_code == 200
        devices = {d["name"]: d for d in http.get("/devices").json()["devices"]}
        assert devices[TABLE]["resolution"] == "96x192"
        budget = devices[TABLE]["latency_ms"]["min"] * 1.02  # only the smallest sub-networks fit: a quick export
        r = http.post("/subnet", json={"device": TABLE, "latency_ms": budget})
        assert r.status_code == 200, r.text
        out = r.json()
        assert out["predicted_latency_ms"] <= budget and out["resolution"] == "96x192"
        # the documented flow: the answer at once, then GET /subnet/{id} until its files are ready
        assert out["files"] in ("building", "ready"), out
        deadline = time.monotonic() + 240
        while out["files"] == "building" and time.monotonic() < deadline:
            early = http.get(out["weights_url"])
            assert early.status_code in (200, 503) and (early.status_code == 200 or early.headers["retry-after"])
            time.sleep(0.2)
            out = http.get(f"/subnet/{out['subnet_id']}").json()
        assert out["files"] == "ready", out
        assert http.get(f"/subnet/{out['subnet_id']}").json() == out
        weights = http.get(out["weights_url"])
        onnx_file = http.get(out["onnx_url"])
        too_tight = http.post("/subnet", json={"device": TABLE, "latency_ms": budget / 2})
        assert too_tight.status_code == 422 and too_tight.json()["fastest_ms"] > budget / 2
    for resp, kind in ((weights, "weights"), (onnx_file, "onnx")):
        assert resp.status_code == 200 and int(resp.headers["content-length"]) == len(resp.content)
        assert resp.headers["etag"] == f'"{out["sha256"][kind]}"'
        assert hashlib.sha256(resp.content).hexdigest() == out["sha256"][kind]
    (tmp_path / "sub.safetensors").write_bytes(weights.content)
    sub = load_subnet(tmp_path / "sub.safetensors")
    assert sub.arch.to_json() == out["arch"]
    g = torch.Generator().manual_seed(0)
    left = normalize_image(torch.rand(1, 3, 96, 192, generator=g))
    right = normalize_image(torch.rand(1, 3, 96, 192, generator=g))
    with torch.no_grad():
        disp = sub(left, right)
    session = ort.InferenceSession(onnx_file.content, providers=["CPUExecutionProvider"])
    (onnx_disp,) = session.run(None, {"left": left.numpy(), "right": right.numpy()})
    assert onnx_disp.shape == (1, 96, 192) and np.isfinite(onnx_disp).all()
    np.testing.assert_allclose(onnx_disp, disp.numpy(), rtol=1e-3, atol=1e-2)
