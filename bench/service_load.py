"""Load benchmark of the HTTP service (not a test): POST /subnet against a real ``easnet serve`` on loopback.

    python bench/service_load.py --requests 500 --concurrency 20 --json bench/results/service/mixed.json

Starts ``easnet serve`` with its state in a temporary folder (or uses ``--url``), warms the cache with a few
budgets per table, one at a time, each waited for until its files are ready (``first_weights``: when its weights
and its other files could be downloaded, counted from its answer), then sends ``--requests`` POST /subnet at ``--concurrency`` in flight, shuffled: a
``--new-fraction`` of them with budgets not asked before (spread over each table's latency range, so the search
mostly lands on sub-networks not built yet: search, extraction and ONNX export), the rest repeating the warm-up
budgets (answered from the search memo and the disk cache). Reports throughput, p50 and p99 latency and errors,
overall and per kind, and how many sub-networks the run built.

New sub-networks are expensive (BN recalibration with ``--recalibrate`` batches, then the ONNX export), so on a
small machine the run's length is dominated by them; ``--requests 100`` gives a quick figure.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import harness
import httpx

log = logging.getLogger("service_load")
RESULTS = harness.RESULTS / "service" / "mixed.json"


@dataclass
class Shot:
    """One request's outcome."""

    kind: str  # "cached" or "new"
    device: str
    budget: float
    status: int  # 0: transport error
    seconds: float
    subnet_id: str | None
    predicted_ms: float | None = None
    started_s: float = 0.0  #: when it was sent, from the start of its run


def free_port() -> int:
    """A TCP port free on loopback right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def percentile(values: list[float], q: float) -> float:
    """The ``q``-quantile (0..1) by linear interpolation."""
    if not values:
        return float("nan")
    ordered = sorted(values)
    pos = q * (len(ordered) - 1)
    lo, hi = int(pos), min(int(pos) + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo)


def summarise(shots: list[Shot], seconds: float | None = None) -> dict[str, Any]:
    """Count, errors, throughput and latency percentiles of ``shots``."""
    ok = [s.seconds for s in shots if s.status == 200]
    out: dict[str, Any] = {
        "requests": len(shots),
        "ok": len(ok),
        "errors": len(shots) - len(ok),
        "p50_ms": 1000 * percentile(ok, 0.5),
        "p99_ms": 1000 * percentile(ok, 0.99),
        "mean_ms": 1000 * statistics.fmean(ok) if ok else float("nan"),
        "max_ms": 1000 * max(ok) if ok else float("nan"),
    }
    if seconds is not None:
        out["seconds"] = seconds
        out["throughput_rps"] = len(shots) / seconds if seconds > 0 else float("nan")
    return out


def start_server(args: argparse.Namespace, state: Path) -> tuple[subprocess.Popen[bytes], str, Path]:
    """``easnet serve`` on a free loopback port with its state under ``state``; the process, URL and log file."""
    port = free_port()
    env = {
        **os.environ,
        "EASNET_DATA_DIR": str(state),
        "EASNET_RECALIBRATE": str(args.recalibrate),
        "EASNET_WORKER_THREADS": str(args.threads),
    }
    log_path = state / "server.log"
    state.mkdir(parents=True, exist_ok=True)
    with open(log_path, "wb") as sink:
        cmd = [sys.executable, "-m", "easnet_search", "serve", "--host", "127.0.0.1", "--port", str(port)]
        proc = subprocess.Popen([*cmd, "--workers", str(args.workers)], env=env, stdout=sink, stderr=subprocess.STDOUT)
    return proc, f"http://127.0.0.1:{port}", log_path


def wait_ready(url: str, proc: subprocess.Popen[bytes] | None, log_path: Path | None, timeout: float) -> None:
    """Poll ``/readyz`` until 200; fail with the server's log if it exits or times out."""
    deadline = time.monotonic() + timeout
    while True:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"the server exited ({proc.returncode}):\n{log_path.read_text() if log_path else ''}")
        try:
            r = httpx.get(f"{url}/readyz", timeout=5)
            if r.status_code == 200:
                return
            detail = r.text
        except httpx.TransportError as exc:
            detail = str(exc)
        if time.monotonic() > deadline:
            raise RuntimeError(f"the server is not ready after {timeout:.0f} s: {detail}")
        time.sleep(0.5)


def plan(
    devices: list[dict[str, Any]], args: argparse.Namespace
) -> tuple[list[tuple[str, float]], list[tuple[str, str, float]]]:
    """Warm-up budgets per table, and the shuffled (kind, device, budget) requests of the timed run."""
    rng = random.Random(args.seed)
    n_new = round(args.requests * args.new_fraction)
    n_cached = args.requests - n_new
    warm: list[tuple[str, float]] = []
    fresh: list[tuple[str, float]] = []
    per_device_new = -(-n_new // len(devices))
    for d in devices:
        lo, hi = float(d["latency_ms"]["min"]), float(d["latency_ms"]["max"])
        span = hi - lo
        # warm-up budgets in the cheaper lower part of the range; new ones anywhere, distinct from them
        warm += [(d["name"], round(lo + span * (0.02 + 0.1 * i / max(1, args.warm - 1)), 3)) for i in range(args.warm)]
        fresh += [(d["name"], round(lo + span * rng.uniform(0.01, 1.0), 3)) for _ in range(per_device_new)]
    rng.shuffle(fresh)
    seen = set(warm)
    fresh = [f for f in fresh if f not in seen][:n_new]
    requests = [("new", dev, b) for dev, b in fresh]
    requests += [("cached", *warm[i % len(warm)]) for i in range(n_cached)]
    rng.shuffle(requests)
    return warm, requests


class RawClient:
    """A lean HTTP/1.1 keep-alive client for the timed POSTs: up to ``size`` connections, requests written as
    bytes, answers read by Content-Length. httpx spends about 3 ms of CPU a request, which on a 2-core machine
    saturates the client's core before the server's (measured: client 100 %, server 63 % of a core at 338 req/s),
    so the percentiles measured the client."""

    def __init__(self, url: str, size: int, timeout: float) -> None:
        parts = urlsplit(url)
        if parts.scheme != "http" or not parts.hostname:
            raise SystemExit(f"--client raw speaks plain http to host:port, got {url!r}; use --client httpx")
        self.host, self.port, self.timeout = parts.hostname, parts.port or 80, timeout
        self.prefix = parts.path.rstrip("/")
        self.idle: list[tuple[asyncio.StreamReader, asyncio.StreamWriter]] = []
        self.gate = asyncio.Semaphore(size)

    async def post(self, path: str, doc: dict[str, Any]) -> tuple[int, bytes]:
        """POST ``doc`` as JSON to ``path``: the status and the body."""
        body = json.dumps(doc).encode()
        head = (
            f"POST {self.prefix}{path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
        ).encode()
        async with self.gate:
            conn = self.idle.pop() if self.idle else await asyncio.open_connection(self.host, self.port)
            try:
                status, data, keep = await asyncio.wait_for(self._exchange(conn, head + body), self.timeout)
            except BaseException:
                conn[1].close()
                raise
            if keep:
                self.idle.append(conn)
            else:
                conn[1].close()
            return status, data

    @staticmethod
    async def _exchange(
        conn: tuple[asyncio.StreamReader, asyncio.StreamWriter], request: bytes
    ) -> tuple[int, bytes, bool]:
        reader, writer = conn
        writer.write(request)
        head = await reader.readuntil(b"\r\n\r\n")
        lines = head.decode("latin-1").split("\r\n")
        status = int(lines[0].split(" ", 2)[1])
        headers = {k.strip().lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:] if line)}
        if "content-length" not in headers:
            raise ValueError(f"answer without Content-Length: {lines[0]}")
        data = await reader.readexactly(int(headers["content-length"]))
        return status, data, headers.get("connection", "").lower() != "close"

    async def aclose(self) -> None:
        """Close the idle connections."""
        for _, writer in self.idle:
            writer.close()
        self.idle.clear()


#: ``post(path, doc) -> (status, body bytes)``: the transport of a timed request
Post = Callable[[str, dict[str, Any]], Awaitable[tuple[int, bytes]]]


def httpx_post(client: httpx.AsyncClient) -> Post:
    """``client`` as a ``Post``."""

    async def post(path: str, doc: dict[str, Any]) -> tuple[int, bytes]:
        r = await client.post(path, json=doc)
        return r.status_code, r.content

    return post


async def fire(post: Post, requests: list[tuple[str, str, float]], concurrency: int) -> tuple[list[Shot], float]:
    """Send ``requests`` with at most ``concurrency`` in flight; the outcomes and the wall time."""
    gate = asyncio.Semaphore(concurrency)
    done = 0

    async def one(kind: str, device: str, budget: float) -> Shot:
        nonlocal done
        async with gate:
            t0 = time.perf_counter()
            try:
                status, data = await post("/subnet", {"device": device, "latency_ms": budget})
                seconds = time.perf_counter() - t0
                body = json.loads(data) if status == 200 else {}
                sid, predicted = body.get("subnet_id"), body.get("predicted_latency_ms")
                if status != 200:
                    log.warning("%s %s ms on %s: %d %s", kind, budget, device, status, data[:200])
            except (httpx.HTTPError, OSError, ValueError, asyncio.IncompleteReadError, TimeoutError) as exc:
                status, sid, predicted, seconds = 0, None, None, time.perf_counter() - t0
                log.warning("%s %s ms on %s failed: %s", kind, budget, device, exc)
            shot = Shot(kind, device, budget, status, seconds, sid, predicted, t0 - start)
            done += 1
            if done % 50 == 0:
                log.info("%d / %d requests", done, len(requests))
            return shot

    start = time.perf_counter()
    shots = await asyncio.gather(*(one(*r) for r in requests))
    return list(shots), time.perf_counter() - start


async def files_ready(client: httpx.AsyncClient, shot: Shot, poll_s: float = 0.1) -> dict[str, Any]:
    """Poll ``GET /subnet/{id}`` of ``shot``'s answer until all its files are ready: seconds from the POST's answer
    to its weights being downloadable and to every file, and the build's outcome."""
    t0 = time.perf_counter()
    weights_s = None
    while True:
        body = (await client.get(f"/subnet/{shot.subnet_id}")).json()
        now = time.perf_counter() - t0
        if weights_s is None and (body.get("artifacts") or {}).get("weights", {}).get("state") == "ready":
            weights_s = now
        if body.get("files") in ("ready", "failed"):
            break
        await asyncio.sleep(poll_s)
    return {
        "answer_ms": 1000 * shot.seconds,
        "weights_s": now if weights_s is None else weights_s,
        "files_s": now,
        "files": body.get("files"),
        "arch_id": body.get("arch_id"),
    }


async def list_devices(client: httpx.AsyncClient, timeout: float) -> list[dict[str, Any]]:
    """``GET /devices``, retried while the server answers 503 or drops the connection: with ``--workers`` above 1,
    ``/readyz`` answers from whichever process accepts it, and another may still be loading."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            r = await client.get("/devices")
            if r.status_code == 200:
                return list(r.json()["devices"])
            detail = f"{r.status_code} {r.text[:200]}"
        except httpx.TransportError as exc:
            detail = str(exc)
        if time.monotonic() > deadline:
            raise RuntimeError(f"GET /devices did not answer 200 within {timeout:.0f} s: {detail}")
        await asyncio.sleep(0.5)


async def run(url: str, args: argparse.Namespace) -> dict[str, Any]:
    """Warm up, run the timed load, and report."""
    limits = httpx.Limits(max_connections=args.concurrency, max_keepalive_connections=args.concurrency)
    raw = RawClient(url, args.concurrency, args.timeout) if args.client == "raw" else None
    async with httpx.AsyncClient(base_url=url, timeout=args.timeout, limits=limits) as client:
        timed = raw.post if raw is not None else httpx_post(client)
        devices = await list_devices(client, args.startup_timeout)
        if args.device:
            unknown = set(args.device) - {d["name"] for d in devices}
            if unknown:
                raise SystemExit(f"unknown --device {sorted(unknown)}; the server has {[d['name'] for d in devices]}")
            devices = [d for d in devices if d["name"] in args.device]
        if not devices:
            raise SystemExit("the server has no latency tables to benchmark")
        warm, requests = plan(devices, args)
        log.info("warming %d budgets on %s", len(warm), ", ".join(d["name"] for d in devices))
        # one at a time, each waited for until its files are ready: the time to first weights of a build with
        # nothing else running, and a warm cache for the timed run (answers come at once, builds behind them)
        t0 = time.perf_counter()
        warm_shots, first_weights = [], []
        for d, b in warm:
            shot = (await fire(httpx_post(client), [("warm", d, b)], 1))[0][0]
            warm_shots.append(shot)
            if shot.subnet_id:
                first_weights.append({"device": d, "budget_ms": b, **await files_ready(client, shot)})
        warm_s = time.perf_counter() - t0
        warm_ids = {s.subnet_id for s in warm_shots if s.subnet_id}
        if args.prime:  # untimed: every server process meets the warm budgets (its search memo) before the clock
            log.info("priming: %d untimed requests of the warm budgets", args.prime)
            await fire(timed, [("cached", *warm[i % len(warm)]) for i in range(args.prime)], args.concurrency)
        log.info("timed run: %d requests, concurrency %d", len(requests), args.concurrency)
        shots, seconds = await fire(timed, requests, args.concurrency)
        rebudget: list[Shot] = []
        if args.rebudget:  # new budgets whose answer is a sub-network built already: lookup and cache, no build
            rng = random.Random(args.seed + 1)
            again = []
            for w in warm_shots:
                if w.predicted_ms is not None and w.budget > w.predicted_ms:
                    again += [("rebudget", w.device, round(rng.uniform(w.predicted_ms, w.budget), 6))
                              for _ in range(args.rebudget)]  # fmt: skip
            rebudget, _ = await fire(timed, again, args.concurrency)
            bad = {s.subnet_id for s in rebudget} - warm_ids
            if bad:
                log.warning("%d rebudget answers were not warm sub-networks", len(bad))
        health = []
        for _ in range(20):  # what a cached-path request costs on the loaded server afterwards
            t0 = time.perf_counter()
            await client.get("/healthz")
            health.append(time.perf_counter() - t0)
        if raw is not None:
            await raw.aclose()
    new_ids = {s.subnet_id for s in shots if s.kind == "new" and s.subnet_id} - warm_ids
    codes: dict[str, int] = {}
    for s in shots:
        codes[str(s.status)] = codes.get(str(s.status), 0) + 1
    return {
        "overall": summarise(shots, seconds),
        # where the tail is: the slowest answers, with when they were sent (seconds into the run)
        "slowest": [
            {"kind": s.kind, "started_s": round(s.started_s, 3), "ms": round(1000 * s.seconds, 1)}
            for s in sorted(shots, key=lambda s: -s.seconds)[:10]
        ],
        "cached": summarise([s for s in shots if s.kind == "cached"]),
        "new": summarise([s for s in shots if s.kind == "new"]),
        "rebudget": summarise(rebudget) if rebudget else None,
        "warmup": {**summarise(warm_shots, warm_s), "distinct_subnets": len(warm_ids)},
        "first_weights": first_weights,
        "new_subnets_built": len(new_ids),
        "status_codes": codes,
        "healthz_after_p50_ms": 1000 * percentile(health, 0.5),
        "devices": [d["name"] for d in devices],
    }


def main() -> int:
    """Parse options, start the server (unless --url), run, write the JSON report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=500)
    parser.add_argument("--concurrency", type=int, default=20)
    parser.add_argument("--new-fraction", type=float, default=0.5, help="share of requests with unseen budgets")
    parser.add_argument("--warm", type=int, default=4, help="warm-up budgets per table (the cached requests' pool)")
    parser.add_argument("--device", action="append", help="table name to use (repeatable; default: all)")
    parser.add_argument("--url", default=None, help="benchmark this running server instead of starting one")
    parser.add_argument("--workers", type=int, default=1, help="server processes (easnet serve --workers)")
    parser.add_argument("--threads", type=int, default=2, help="EASNET_WORKER_THREADS of the started server")
    parser.add_argument("--recalibrate", type=int, default=8, help="EASNET_RECALIBRATE of the started server")
    parser.add_argument("--data-dir", default=None, help="state folder of the started server (default: temporary)")
    parser.add_argument("--timeout", type=float, default=3600.0, help="per-request timeout (s)")
    parser.add_argument("--startup-timeout", type=float, default=300.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--rebudget",
        type=int,
        default=0,
        help="after the run, this many new budgets per warm-up budget that the same, cached sub-network answers",
    )
    parser.add_argument(
        "--prime",
        type=int,
        default=0,
        help="untimed requests of the warm budgets before the timed run (with --workers > 1 the warm-up reaches "
        "one process; the others meet the budgets in the timed run otherwise)",
    )
    parser.add_argument(
        "--client",
        choices=["raw", "httpx"],
        default="raw",
        help="transport of the timed requests: raw (a lean keep-alive HTTP/1.1 client, default) or httpx",
    )
    parser.add_argument("--json", default=str(RESULTS), help=f"report file (default: {RESULTS})")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # not a line per request
    if not 0 <= args.new_fraction <= 1 or args.requests < 1 or args.concurrency < 1 or args.warm < 1:
        parser.error("--requests, --concurrency and --warm must be >= 1 and --new-fraction in [0, 1]")

    proc = None
    with tempfile.TemporaryDirectory(prefix="easnet-bench-") as tmp:
        state = Path(args.data_dir) if args.data_dir else Path(tmp)
        if args.url:
            url, log_path = args.url.rstrip("/"), None
        else:
            proc, url, log_path = start_server(args, state)
        try:
            t0 = time.perf_counter()
            wait_ready(url, proc, log_path, args.startup_timeout)
            startup = time.perf_counter() - t0
            results = asyncio.run(run(url, args))
        finally:
            if proc is not None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    proc.kill()
    report = {
        "config": {
            k: getattr(args, k)
            for k in (
                "requests",
                "concurrency",
                "new_fraction",
                "warm",
                "workers",
                "threads",
                "recalibrate",
                "seed",
                "client",
                "prime",
            )
        },
        "server_started_by_bench": proc is not None,
        "startup_to_ready_s": startup if proc is not None else None,
        **results,
    }
    harness.write_report(args.json, report)
    o, c, n = report["overall"], report["cached"], report["new"]
    for w in report["first_weights"]:
        log.info("warm-up %s ms on %s: answered in %.0f ms, weights after %.1f s, every file after %.1f s (%s)",
                 w["budget_ms"], w["device"], w["answer_ms"], w["weights_s"], w["files_s"], w["files"])  # fmt: skip
    log.info(
        "%d requests in %.1f s: %.2f req/s, p50 %.0f ms, p99 %.0f ms, %d errors; cached p50 %.1f ms, new p50 %.0f ms; "
        "%d new sub-networks built; report in %s",
        o["requests"], o["seconds"], o["throughput_rps"], o["p50_ms"], o["p99_ms"], o["errors"],
        c["p50_ms"], n["p50_ms"], report["new_subnets_built"], args.json,
    )  # fmt: skip
    return 0 if o["errors"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
