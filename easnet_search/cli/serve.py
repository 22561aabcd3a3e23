"""``easnet serve``: the HTTP service (settings from ``EASNET_*`` variables, see service/README.md)."""

from __future__ import annotations

import argparse
import copy
import os
from typing import Any

from easnet_search.cli.core import EXIT_OK, register


def _serve_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default: 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="TCP port (default: 8000)")
    parser.add_argument("--workers", type=int, default=1, help="server processes (default: 1)")


@register("serve", "run the HTTP service (POST /subnet, GET /devices, ...)", _serve_arguments)
def _serve(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from easnet_search.service import Settings
    from easnet_search.service.server_limits import uvicorn_options
    from easnet_search.service.settings import derived_trusted_hosts

    if not 1 <= args.port <= 65535:
        raise ValueError(f"--port must be in 1..65535, got {args.port}")
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if "EASNET_TRUSTED_HOSTS" not in os.environ:
        # bound to loopback, answer loopback names only (a web page's DNS rebinding cannot reach it); the workers
        # read their settings from the environment
        os.environ["EASNET_TRUSTED_HOSTS"] = ",".join(derived_trusted_hosts(args.host))
    try:
        settings = Settings()  # fail here, with the variable named, rather than in every worker
    except ValidationError as exc:
        problems = "; ".join(f"EASNET_{'_'.join(map(str, e['loc'])).upper()}: {e['msg']}" for e in exc.errors())
        raise ValueError(f"invalid service settings: {problems}") from None
    uvicorn.run(
        "easnet_search.service.app:create_app",
        factory=True,
        host=args.host,
        port=args.port,
        workers=args.workers,
        log_level="debug" if args.verbose > 1 else "info",
        log_config=log_config("DEBUG" if args.verbose > 1 else "INFO"),
        access_log=False,  # the service writes its own structured access lines (easnet_search.access)
        # the service's limits, all public uvicorn settings (its parser, keep-alive, connection and head-size
        # limits; slow bodies are the app's to bound: EASNET_BODY_TIMEOUT_S)
        **uvicorn_options(settings),
    )
    return EXIT_OK


def log_config(level: str) -> dict[str, Any]:
    """uvicorn's logging setup plus the service's own loggers (``easnet_search``, access lines included)."""
    from uvicorn.config import LOGGING_CONFIG

    config = copy.deepcopy(LOGGING_CONFIG)
    config["formatters"]["easnet"] = {
        "()": "logging.Formatter",
        "fmt": "%(asctime)s %(levelname)s %(name)s [%(request_id)s]: %(message)s",
    }
    config.setdefault("filters", {})["request_id"] = {"()": "easnet_search.service.middleware.RequestIdFilter"}
    config["handlers"]["easnet"] = {
        "formatter": "easnet",
        "filters": ["request_id"],
        "class": "logging.StreamHandler",
        "stream": "ext://sys.stderr",
    }
    config["loggers"]["easnet_search"] = {"handlers": ["easnet"], "level": level, "propagate": False}
    return config
