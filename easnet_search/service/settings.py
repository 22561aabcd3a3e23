"""Typed settings of the HTTP service, read from ``EASNET_*`` environment variables (pydantic-settings)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

MIB = 1024 * 1024
#: below this a build process cannot even load torch and the supernet (about 0.8 GiB of address space)
MIN_BUILD_MEMORY_MB = 1024


def default_data_dir() -> Path:
    """Where the service keeps its state by default: ``$XDG_DATA_HOME/easnet`` (``~/.local/share/easnet``)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "easnet"


#: the names a server bound to a loopback address answers by default (no DNS-rebinding page can use another)
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")


def _without_port(host: str) -> str:
    """``"localhost:8000"`` -> ``"localhost"``; ``"[::1]:8000"`` -> ``"::1"``; anything else unchanged."""
    if host.startswith("["):
        return host[1:].split("]", 1)[0]
    name, sep, port = host.rpartition(":")
    return name if sep and port.isdigit() and ":" not in name else host


def derived_trusted_hosts(bind: str) -> list[str]:
    """The default ``trusted_hosts`` of a server bound to ``bind``: loopback names for a loopback address, else any."""
    if bind in LOOPBACK_HOSTS or bind.startswith("127."):
        return list(dict.fromkeys([bind, *LOOPBACK_HOSTS]))
    return ["*"]


class Settings(BaseSettings):
    """Service settings, each set as ``EASNET_<FIELD>``; the tables of ``EASNET_TABLES_DIR`` are served too."""

    model_config = SettingsConfigDict(env_prefix="EASNET_", extra="ignore", frozen=True)

    data_dir: Path = Field(default_factory=default_data_dir, description="state folder: cache and uploaded tables")
    cache_dir: Path | None = Field(None, description="sub-network cache (default: <data_dir>/cache)")
    upload_dir: Path | None = Field(
        None, description="where uploaded latency tables are written and read (default: <data_dir>/latency_tables)"
    )
    extra_tables_dirs: Annotated[list[Path], NoDecode] = Field(
        default_factory=list, description=f"more read-only latency-table folders, separated by {os.pathsep!r}"
    )
    api_token: SecretStr | None = Field(None, description="bearer token for table uploads; unset: uploads disabled")
    max_body_bytes: int = Field(2 * MIB, gt=0, description="largest accepted request body (413 above)")
    cache_max_bytes: int = Field(2048 * MIB, gt=0, description="size bound of the sub-network cache (LRU eviction)")
    max_latency_ms: float = Field(60_000.0, gt=0, allow_inf_nan=False, description="largest accepted latency_ms")
    max_pixels: int = Field(
        1080 * 1920,
        ge=48 * 48,  # stereo.MIN_SIZE squared, the smallest pair (not imported: settings load without torch)
        description="largest camera resolution of a request and run resolution of an uploaded table, in pixels "
        "(H x W; what a build may cost grows with it; 422 above)",
    )
    supernet_weights: Path | None = Field(None, description="supernet file (EASNet.save); default: the shipped one")
    accuracy_predictor: Path | None = Field(
        None,
        description="accuracy predictor JSON fitted on the supernet's own sub-networks (easnet accuracy-predictor "
        "fit); default: the shipped one, which describes the shipped supernet only",
    )
    worker_threads: int = Field(2, gt=0, le=256, description="threads for search, extraction and export")
    build_processes: int = Field(
        1, ge=0, le=64, description="processes that extract and export sub-networks (0: threads of the server)"
    )
    build_threads: int = Field(2, ge=1, le=256, description="torch threads of each build process")
    build_memory_mb: int = Field(
        16384,
        ge=0,
        le=1 << 30,
        description="address-space ceiling of each build process in MiB (RLIMIT_AS; EASNet-L at 270x480 with its "
        "IR peaks near 1.6 GiB); a build over it fails (files: failed) and its process is replaced; 0: none",
    )
    answer_wait_s: float = Field(
        0.0,
        ge=0,
        le=3600,
        allow_inf_nan=False,
        description="how long POST /subnet waits for a new sub-network's files before answering without them "
        "(files: building; 0: answer at once); ?wait=true waits until they are built",
    )
    recalibrate: int = Field(8, ge=0, le=1000, description="BN recalibration batches per extracted sub-network")
    search_seed: int = Field(0, ge=0, description="seed of the sub-network search")
    calibrate_on_start: bool = Field(
        False,
        description="refit this machine's tables at start, in the background (easnet onboard --quick; about a minute each)",
    )
    build_fronts: bool = Field(
        True, description="build the Pareto front of tables shipped without one, in the background, for lookups"
    )
    search_cache_size: int = Field(1024, ge=0, description="search results kept in memory (LRU)")
    public_url: str | None = Field(
        None,
        pattern=r"^https?://[^\s/?#]+(/[^\s?#]*)?$",
        description="base URL for the download links (behind a proxy: its public address); unset: the request's Host",
    )
    trusted_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=lambda: ["*"],
        description="Host header values accepted (others get 400), comma-separated; '*': any",
    )
    body_timeout_s: float = Field(10.0, gt=0, le=3600, description="a request body must arrive within this (408)")
    keep_alive_s: int = Field(5, ge=1, le=3600, description="idle keep-alive connections close after this")
    max_connections: int = Field(256, ge=1, description="concurrent connections and tasks per process (503 above)")
    max_header_bytes: int = Field(16 * 1024, ge=1024, description="largest request line plus headers (431 above)")
    http_parser: Literal["h11", "httptools"] = Field(
        "h11",
        description="HTTP/1.1 parser of easnet serve: h11 (default: bounds an unfinished head's size) or httptools "
        "(C, faster; bounds it only behind a proxy)",
    )
    forwarded_allow_ips: str | None = Field(
        None,
        description="proxies whose X-Forwarded-For/-Proto headers are believed (comma-separated IPs, uvicorn's "
        "forwarded_allow_ips); unset: none, the headers are ignored",
    )
    background_load: bool = Field(
        True, description="load the supernet and tables after the server starts listening (/readyz 503 meanwhile)"
    )

    @field_validator("build_memory_mb")
    @classmethod
    def _enough_to_load(cls, value: int) -> int:
        """0 (no ceiling) or enough for a worker to load torch and the supernet at all."""
        if 0 < value < MIN_BUILD_MEMORY_MB:
            raise ValueError(
                f"must be 0 (no ceiling) or at least {MIN_BUILD_MEMORY_MB} MiB: a build process needs about that "
                "to load torch and the supernet before it builds anything"
            )
        return value

    @field_validator("extra_tables_dirs", mode="before")
    @classmethod
    def _split_dirs(cls, value: object) -> object:
        """Accept ``os.pathsep``-separated text (the environment form) as well as a list."""
        if isinstance(value, str):
            return [Path(p) for p in value.split(os.pathsep) if p.strip()]
        return value

    @field_validator("trusted_hosts", mode="before")
    @classmethod
    def _split_hosts(cls, value: object) -> object:
        """Accept comma-separated text (the environment form) as well as a list; ``host:port`` means ``host``
        (the Host header is matched without its port, so a value with one would refuse every request)."""
        if isinstance(value, str):
            value = [h.strip() for h in value.split(",") if h.strip()]
        if isinstance(value, list):
            return [_without_port(h) if isinstance(h, str) else h for h in value]
        return value

    @property
    def resolved_cache_dir(self) -> Path:
        """The cache folder actually used."""
        return self.cache_dir if self.cache_dir is not None else self.data_dir / "cache"

    @property
    def resolved_upload_dir(self) -> Path:
        """The folder uploaded tables are written to."""
        return self.upload_dir if self.upload_dir is not None else self.data_dir / "latency_tables"

    def token(self) -> str | None:
        """The upload token as plain text (None or empty: uploads disabled)."""
        return self.api_token.get_secret_value() if self.api_token is not None else None


def pixel_limit_problem(resolution: tuple[int, int], settings: Settings, what: str) -> str | None:
    """Why ``resolution`` is over the server's ``EASNET_MAX_PIXELS`` (None when it is within)."""
    h, w = resolution
    if h * w <= settings.max_pixels:
        return None
    return (
        f"{what} {h}x{w} has {h * w} pixels, over this server's limit of {settings.max_pixels} "
        "(EASNET_MAX_PIXELS; 1080x1920 by default)"
    )
