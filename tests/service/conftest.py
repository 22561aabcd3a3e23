"""Fixtures of the service tests: an app on fakes, a client that has waited for it to load."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest

with warnings.catch_warnings():  # Starlette 1.x asks for httpx2 in its test client; httpx works the same here
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient

from service_fakes import Fakes, make_app, wait_ready  # noqa: E402

TOKEN = "s3cret-token"


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[TestClient, Fakes, Path]]:
    """A ready client on fakes (upload token set), its fakes, and the data folder."""
    app, fakes = make_app(tmp_path, api_token=TOKEN)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        yield client, fakes, tmp_path / "data"


@pytest.fixture
def client(served: tuple[TestClient, Fakes, Path]) -> TestClient:
    """Just the client."""
    return served[0]


@pytest.fixture(scope="session")
def real_fronts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The fronts of the real-server tests' table (and of its 5 % slower profile), built once per session: the
    ``EASNET_FRONTS_DIR`` of their servers."""
    from serve_process import build_fronts, slower_table_json
    from service_fakes import real_table_json

    return build_fronts(tmp_path_factory.mktemp("fronts"), [real_table_json(), slower_table_json(1.05)])
