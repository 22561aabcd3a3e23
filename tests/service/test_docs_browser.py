"""/docs renders its operations in a real headless browser with every outside host unreachable (no CDN)."""

from __future__ import annotations

import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
from service_fakes import make_app

BROWSER = next((b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(BROWSER is None, reason="no Chromium on this machine (Debian: apt install chromium)"),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def server_url(tmp_path: Path):  # type: ignore[no-untyped-def]
    import uvicorn

    app, _ = make_app(tmp_path)
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if time.monotonic() > deadline:
            raise AssertionError("the server did not start")
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(10)


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_the_api_docs_render_offline_in_chromium(server_url: str, page: str, tmp_path: Path) -> None:
    command = [
        str(BROWSER),
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--no-first-run",
        f"--user-data-dir={tmp_path / 'profile'}",
        # every host but the server's resolves to nothing: a page that needs a CDN renders blank
        "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
        "--virtual-time-budget=15000",
        "--dump-dom",
        server_url + page,
    ]
    dom = subprocess.run(command, capture_output=True, text=True, timeout=120).stdout
    for operation in ("/subnet", "/devices", "/healthz"):
        assert operation in dom, f"{page} did not render {operation}"
    if page == "/docs":
        assert dom.count('class="opblock ') >= 5  # Swagger UI's rendered operation blocks
