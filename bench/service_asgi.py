"""The service app's own cost per request, without HTTP or sockets (not a test): the ASGI app called in-process.

    python bench/service_asgi.py --requests 2000 --rounds 5 --json bench/results/service/asgi.json

Starts the app's lifespan with its state in a temporary folder (no fronts built in the background), asks one
budget of ``--device`` (default: the first table listed) and waits until its files are built, then times rounds
of ``--requests`` calls, one at a time, of each case: ``POST /subnet`` answered from the memo and cache (the load
benchmark's "cached" request), ``GET /subnet/{id}`` and ``GET /healthz``. Rounds alternate the cases; medians of
the rounds' mean microseconds per request, wall and CPU (``process_time``: the event loop and the file threads).
``--profile`` adds a cProfile of one round of the POST, by own time. What this leaves out (HTTP parsing in
uvicorn's protocol, the event loop's socket work) is the rest of the server CPU per request that
``bench/service_load.py`` implies.
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import io
import json
import os
import pstats
import tempfile
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import harness

RESULTS = harness.RESULTS / "service" / "asgi.json"

Call = Callable[[], Awaitable[tuple[int, bytes]]]


def asgi_call(app: Any, method: str, path: str, body: bytes = b"") -> Call:
    """A coroutine function sending one request to ``app`` as uvicorn would, returning status and body."""
    headers = [
        (b"host", b"127.0.0.1:8000"),
        (b"user-agent", b"service-asgi-bench"),
        (b"accept", b"*/*"),
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
    ]
    scope = {
        "type": "http",
        "asgi": {"version": "3.0", "spec_version": "2.4"},
        "http_version": "1.1",
        "method": method,
        "scheme": "http",
        "path": path,
        "raw_path": path.encode(),
        "query_string": b"",
        "root_path": "",
        "headers": headers,
        "client": ("127.0.0.1", 50000),
        "server": ("127.0.0.1", 8000),
        "state": {},
    }

    async def call() -> tuple[int, bytes]:
        sent: list[dict[str, Any]] = []
        pending = [{"type": "http.request", "body": body, "more_body": False}]

        async def receive() -> dict[str, Any]:
            if pending:
                return pending.pop()
            await asyncio.Event().wait()  # as a connection that stays open: never a disconnect
            raise AssertionError("unreachable")

        async def send(message: dict[str, Any]) -> None:
            sent.append(message)

        await app(dict(scope), receive, send)
        return sent[0]["status"], b"".join(m.get("body", b"") for m in sent[1:])

    return call


async def _ready(app: Any, device: str | None, budget: float | None, timeout: float) -> dict[str, Any]:
    """POST one budget and wait until its files are built; the answer."""
    deadline = time.monotonic() + timeout
    while True:  # the services load in the background: 503 until then
        status, body = await asgi_call(app, "GET", "/devices")()
        if status == 200:
            break
        if time.monotonic() > deadline:
            raise RuntimeError(f"the service is not ready: {status} {body[:200]!r}")
        await asyncio.sleep(0.5)
    entries = json.loads(body)["devices"]
    device = device or entries[0]["name"]
    table = next((d for d in entries if d["name"] == device), None)
    if table is None:
        raise SystemExit(f"no table {device!r}; the service has: {', '.join(d['name'] for d in entries)}")
    if budget is None:  # the cheap end of the range, as the load benchmark's warm-up budgets (quick to build)
        low, high = table["latency_ms"]["min"], table["latency_ms"]["max"]
        budget = round(low + 0.05 * (high - low), 1)
    request = json.dumps({"device": device, "latency_ms": budget}).encode()
    while True:
        status, body = await asgi_call(app, "POST", "/subnet", request)()
        if status != 200:
            raise RuntimeError(f"POST /subnet {device} {budget}: {status} {body[:300]!r}")
        answer = json.loads(body)
        if answer.get("files") == "ready":
            return {"request": request, "answer": answer}
        if time.monotonic() > deadline:
            raise RuntimeError(f"the files of {answer['subnet_id']} are not built after {timeout:.0f} s")
        await asyncio.sleep(1.0)


async def _run(args: argparse.Namespace, state: Path) -> dict[str, Any]:
    os.environ.setdefault("EASNET_DATA_DIR", str(state))
    os.environ.setdefault("EASNET_BUILD_FRONTS", "false")  # a front built in a thread would be counted as CPU
    from easnet_search.service.app import create_app

    app = create_app()
    async with app.router.lifespan_context(app):
        ready = await _ready(app, args.device, args.budget, args.timeout)
        sid = ready["answer"]["subnet_id"]
        cases = {
            "post_subnet_cached": asgi_call(app, "POST", "/subnet", ready["request"]),
            "get_subnet": asgi_call(app, "GET", f"/subnet/{sid}"),
            "healthz": asgi_call(app, "GET", "/healthz"),
        }
        for name, call in cases.items():  # each answers 200 before it is timed
            status, body = await call()
            if status != 200:
                raise RuntimeError(f"{name}: {status} {body[:300]!r}")
        means: dict[str, list[float]] = {name: [] for name in cases}
        cpu: dict[str, list[float]] = {name: [] for name in cases}
        for _ in range(args.warmup + args.rounds):
            for name, call in cases.items():
                t0, c0 = time.perf_counter(), time.process_time()
                for _ in range(args.requests):
                    await call()
                means[name].append(1e6 * (time.perf_counter() - t0) / args.requests)
                cpu[name].append(1e6 * (time.process_time() - c0) / args.requests)
        means = {k: v[args.warmup :] for k, v in means.items()}
        cpu = {k: v[args.warmup :] for k, v in cpu.items()}
        profile = None
        if args.profile:
            prof = cProfile.Profile()
            call = cases["post_subnet_cached"]
            prof.enable()
            for _ in range(args.requests):
                await call()
            prof.disable()
            out = io.StringIO()
            pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(40)
            profile = out.getvalue()
            print(profile)
    medians, cpu_medians = harness.medians(means), harness.medians(cpu)
    for name, us in medians.items():
        print(
            f"{name}: {us:.0f} us per request, {cpu_medians[name]:.0f} us of CPU (every thread; medians of "
            f"{args.rounds} rounds of {args.requests})"
        )
    return {
        "request": ready["request"].decode(),
        "us_per_request": medians,
        "cpu_us_per_request": cpu_medians,
        "rounds_us": means,
        "rounds_cpu_us": cpu,
        "profile": profile,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None, help="table name (default: the first GET /devices lists)")
    parser.add_argument("--budget", type=float, default=None, help="latency_ms (default: near the table's fastest)")
    parser.add_argument("--requests", type=int, default=2000, help="calls per case and round")
    harness.add_rounds(parser, 5, 1)
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds to wait for the service and build")
    parser.add_argument("--profile", action="store_true", help="print a cProfile of one POST round")
    harness.add_json(parser)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="easnet-asgi-") as tmp:
        figures = asyncio.run(_run(args, Path(tmp)))
    if args.json:
        harness.write_report(args.json, figures)


if __name__ == "__main__":
    main()
