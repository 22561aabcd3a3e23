"""``easnet onboard --upload``: the tables reach a service through its authenticated table upload, and a refusal
(no token, a wrong one, a damaged table) stops the command with the service's reason."""

from __future__ import annotations

import argparse
import io
import urllib.error
from pathlib import Path

import pytest
from conftest import TOKEN
from fastapi.testclient import TestClient
from service_fakes import FakeTable

from easnet_search.cli import main
from easnet_search.cli.onboard import _upload


class _Response(io.BytesIO):
    def __enter__(self):  # noqa: ANN204
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _route_to(client: TestClient):  # noqa: ANN202
    """A ``urlopen`` that hands each request to ``client`` (the service in this process)."""

    def urlopen(request, timeout=None):  # noqa: ANN001, ANN202
        path = request.full_url.split("://", 1)[1].split("/", 1)[1]
        r = client.post("/" + path, content=request.data, headers=dict(request.header_items()))
        if r.status_code >= 400:
            raise urllib.error.HTTPError(request.full_url, r.status_code, r.reason_phrase, {}, io.BytesIO(r.content))
        return _Response(r.content)

    return urlopen


def _args(token: str) -> argparse.Namespace:
    return argparse.Namespace(upload="http://service.test", token=token)


def test_uploaded_tables_are_served_and_refusals_say_why(served, tmp_path: Path, monkeypatch) -> None:
    client, _, _ = served
    monkeypatch.setattr("urllib.request.urlopen", _route_to(client))
    folder = tmp_path / "tables"
    folder.mkdir()
    key = {"vendor": "AuthenticAMD", "model": "Fleet CPU", "features": ["avx2"], "cores": 4, "backend": "openvino",
           "backend_version": "2026.4.1"}  # fmt: skip
    FakeTable("fleet-box-96x192", meta={"device": "cpu", "backend": "openvino", "machine_key": key}).save(
        folder / "fleet-box-96x192.json"
    )
    assert _upload(_args(TOKEN), folder, ["fleet-box-96x192"]) == ["fleet-box-96x192"]
    devices = {d["name"]: d for d in client.get("/devices").json()["devices"]}
    assert devices["fleet-box-96x192"]["machine_key"] == key and not devices["fleet-box-96x192"]["matches_this_machine"]
    answer = client.post("/subnet", json={"device": "fleet-box-96x192", "latency_ms": 100}).json()
    assert answer["profiled_on"] == key and answer["latency_source"] == "other-machine"
    assert _upload(_args(TOKEN), folder, ["fleet-box-96x192"]) == ["fleet-box-96x192"]  # replaced, not refused
    with pytest.raises(ValueError, match="refused fleet-box-96x192: HTTP 401"):
        _upload(_args("wrong-token"), folder, ["fleet-box-96x192"])
    (folder / "broken.json").write_text('{"schema": "easnet-latency-table", "meta": {')
    with pytest.raises(ValueError, match="refused broken: HTTP 422"):
        _upload(_args(TOKEN), folder, ["broken"])


def test_an_upload_needs_a_token(tmp_path: Path, capsys) -> None:
    assert main(["onboard", "-o", str(tmp_path), "--upload", "http://service.test"]) == 2
    assert "--upload needs --token" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # refused before measuring anything
