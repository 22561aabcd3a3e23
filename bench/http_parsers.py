"""What parsing one request costs in each HTTP protocol ``easnet serve`` can run (not a test).

    python bench/http_parsers.py --requests 3000 --rounds 7 --json bench/results/service/http_parsers.json

The protocol objects ``easnet serve`` uses (``service.protocol``: uvicorn's h11 and httptools protocols with the
head deadline and the connection gate) are fed a keep-alive ``POST /subnet`` of the load benchmark's size
through a fake transport, one request at a time, answered by a trivial ASGI app with a 700-byte body. No socket
or event-loop I/O: what remains is the parser, uvicorn's request cycle and the guards. Rounds alternate the
protocols; medians of the rounds' microseconds per request.
"""

from __future__ import annotations

import argparse
import asyncio
import time
from typing import Any

import harness
from uvicorn.config import Config
from uvicorn.server import ServerState

from easnet_search.service.protocol import GuardedH11Protocol, GuardedHttpToolsProtocol

BODY = b'{"device":"cpu-xeon-2c-openvino-bf16-270x480","latency_ms":60.5}'
REQUEST = (
    b"POST /subnet HTTP/1.1\r\nhost: 127.0.0.1:8000\r\naccept: */*\r\nuser-agent: bench\r\n"
    b"content-type: application/json\r\ncontent-length: " + str(len(BODY)).encode() + b"\r\n\r\n" + BODY
)
ANSWER = b"x" * 700


class _Transport(asyncio.Transport):
    """Takes what the protocol writes and drops it."""

    def __init__(self) -> None:
        super().__init__()
        self.closing = False

    def write(self, data: Any) -> None:
        pass

    def is_closing(self) -> bool:
        return self.closing

    def close(self) -> None:
        self.closing = True

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        return {"peername": ("127.0.0.1", 50000), "sockname": ("127.0.0.1", 8000)}.get(name, default)

    def pause_reading(self) -> None:
        pass

    def resume_reading(self) -> None:
        pass


async def _app(scope: Any, receive: Any, send: Any) -> None:
    await receive()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(ANSWER)).encode())]
    await send({"type": "http.response.start", "status": 200, "headers": headers})
    await send({"type": "http.response.body", "body": ANSWER})


async def _us_per_request(protocol: type, requests: int) -> float:
    config = Config(_app, lifespan="off", log_level="warning", access_log=False)
    config.load()
    state = ServerState()
    conn = protocol(config, state, {}, asyncio.get_running_loop())
    conn.connection_made(_Transport())
    t0 = time.perf_counter()
    for _ in range(requests):
        conn.data_received(REQUEST)
        while state.tasks:
            await asyncio.gather(*list(state.tasks))
    seconds = time.perf_counter() - t0
    conn.connection_lost(None)
    return 1e6 * seconds / requests


async def _run(args: argparse.Namespace) -> dict[str, Any]:
    protocols = {"h11": GuardedH11Protocol, "httptools": GuardedHttpToolsProtocol}
    rounds: dict[str, list[float]] = {name: [] for name in protocols}
    for i in range(args.warmup + args.rounds):
        for name, protocol in protocols.items():
            us = await _us_per_request(protocol, args.requests)
            if i >= args.warmup:
                rounds[name].append(us)
    medians = harness.medians(rounds)
    for name, us in medians.items():
        print(f"{name}: {us:.1f} us per request (median of {args.rounds} rounds of {args.requests})")
    return {
        "us_per_request": medians,
        "rounds_us": rounds,
        "ratio_httptools_to_h11": medians["httptools"] / medians["h11"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=3000, help="requests per protocol and round")
    harness.add_rounds(parser, 7, 1)
    harness.add_json(parser)
    args = parser.parse_args()
    figures = asyncio.run(_run(args))
    if args.json:
        harness.write_report(args.json, figures)


if __name__ == "__main__":
    main()
