"""Request and response bodies of the HTTP service (they make its OpenAPI schema)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

RESOLUTION_PATTERN = r"^[0-9]{1,5}x[0-9]{1,5}$"


class SubnetRequest(BaseModel):
    """Find the most accurate sub-network of the supernet that meets a latency budget on a device."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"device": "cpu-onnxruntime-540x960", "latency_ms": 100}]},
    )

    device: str = Field(
        min_length=1, max_length=256, description="latency table name (GET /devices), or a device name of one"
    )
    latency_ms: float = Field(
        gt=0, strict=True, allow_inf_nan=False, description="latency budget in milliseconds (a JSON number > 0)"
    )
    resolution: str | None = Field(
        None,
        pattern=RESOLUTION_PATTERN,
        description="the camera's resolution HxW: of the pair sent to the network and of the disparity it returns; "
        "the run resolution is chosen among the device's tables at or below it (default: 540x960, or a named "
        "table's own resolution)",
    )
    objective: Literal["epe", "bad3", "d1"] = Field(
        "epe",
        description="the error on real scenes the answer minimises: epe (end-point error, px), bad3 (% of pixels off "
        "by more than 3 px) or d1 (KITTI's D1: more than 3 px and 5 %); each has its shipped predictor",
    )


class ArchModel(BaseModel):
    """A sub-network in the once-for-all encoding: kernel sizes, expand ratios, depths, scale count, refinements."""

    ks: list[int] = Field(description="16 per-block kernel sizes from {3, 5, 7}")
    e: list[int] = Field(description="16 per-block expand ratios from {2, 4, 6, 8}")
    d: list[int] = Field(description="4 per-unit depths from {2, 3, 4}")
    s: int = Field(description="scale count from {2, 3, 4}")
    r: int = Field(
        2,
        description="refinement stages run, from {0, 1, 2}: 0 answers with the 1/3-scale regression upsampled, "
        "1 with the 1/2-resolution refinement upsampled, 2 is the paper's network",
    )


class Sha256(BaseModel):
    """SHA-256 (hex) of the downloadable files."""

    weights: str
    onnx: str
    openvino_xml: str | None = Field(None, description="of the OpenVINO IR's .xml (answers for OpenVINO tables)")
    openvino_bin: str | None = Field(None, description="of the OpenVINO IR's .bin (answers for OpenVINO tables)")


class ArtifactState(BaseModel):
    """One downloadable file of an answer: whether it can be downloaded now, and its SHA-256 once it can."""

    state: Literal["ready", "building", "failed", "not_built"]
    sha256: str | None = None


class SubnetRecord(BaseModel):
    """A chosen sub-network and its files, as stored in the cache."""

    subnet_id: str = Field(description="id for GET /subnet/{id}, /weights and /onnx")
    arch: ArchModel
    predicted_epe: float = Field(description="end-point error the accuracy predictor expects (pixels)")
    predicted_epe_unit: str = Field(
        "px", description="what predicted_epe measures: the accuracy predictor's target (which pair, which runs)"
    )
    predicted_latency_ms: float = Field(description="latency the device's table predicts (milliseconds)")
    params: int = Field(description="parameter count")
    flops: int = Field(description="FLOPs (2 x multiply-adds) at the run resolution")
    device: str = Field(description="the latency table used (the one of the run resolution)")
    resolution: str = Field(description="camera resolution HxW: the ONNX export's input and output size")
    run_resolution: str | None = Field(
        None, description="resolution HxW the network runs at inside (resizing in and out); absent: the camera's"
    )
    resize_ms: float = Field(0.0, description="of predicted_latency_ms, what the in-graph resizes cost")
    latency_source: Literal["measured-here", "onboarded", "other-machine"] = Field(
        "other-machine",
        description="whose latency predicted_latency_ms is: measured-here (the table was profiled on a machine "
        "with this server's machine key), onboarded (made by `easnet onboard` on one) or other-machine",
    )
    profiled_on: dict[str, Any] | None = Field(
        None, description="the machine key the table was measured under (vendor, model, features, cores, backend)"
    )
    objective: str = Field("epe", description="the error the sub-network was chosen for (epe, bad3 or d1)")
    max_disparity_px: float | None = Field(
        None, description="the widest disparity of the camera's pair it resolves (192 px at the run resolution)"
    )
    sha256: Sha256 | None = Field(None, description="of the files, once they are built (files: ready)")
    files: Literal["ready", "building", "failed", "not_built"] = Field(
        "ready",
        description="ready: the downloads answer 200; building: they answer 503 with Retry-After until done "
        "(poll GET /subnet/{id}, or POST with ?wait=true); failed: files_error says why, the next POST retries; "
        "not_built: POST again to build them",
    )
    files_error: str | None = Field(None, description="why the last build of the files failed (files: failed)")
    artifacts: dict[str, ArtifactState] | None = Field(
        None,
        description="per file (weights, onnx, and openvino_xml / openvino_bin for OpenVINO tables): its state and "
        "SHA-256; the weights are ready while the ONNX export and IR still build (their downloads answer 200 as "
        "soon as they are ready, before files says ready)",
    )


class SubnetResponse(SubnetRecord):
    """A chosen sub-network with the URLs of its weights (safetensors) and ONNX export."""

    weights_url: str = Field(description="safetensors file, loadable with easnet_search.load_subnet")
    onnx_url: str = Field(description="ONNX graph (inputs left, right [1, 3, H, W]; output disparity [1, H, W])")
    openvino_xml_url: str | None = Field(
        None,
        description="for an OpenVINO table: the OpenVINO IR the table's latencies are of (.xml; its weights are "
        "openvino_bin_url, to save beside it as model.bin); absent for other tables",
    )
    openvino_bin_url: str | None = Field(None, description="the OpenVINO IR's weights (.bin), with openvino_xml_url")


class LatencyRange(BaseModel):
    """The fastest and slowest sub-network latency of a table."""

    min: float
    max: float


class DeviceInfo(BaseModel):
    """One latency table: where and how it was profiled, its latency range, how well it predicts."""

    name: str = Field(description="table name: the value of device in POST /subnet")
    device: str | None = None
    device_model: str | None = None
    backend: str | None = None
    dtype: str | None = None
    resolution: str
    latency_ms: LatencyRange
    validation: dict[str, Any] | None = Field(
        None, description="held-out check of the table: n, within_10pct, mape, kendall_tau"
    )
    source: str = Field(description="shipped (with the package) or local (uploaded / extra folder)")
    machine: dict[str, Any] | None = Field(
        None,
        description="for tables of this server's CPU: ratio (this machine now / when the table was measured, from "
        "the fingerprint micro-benchmark; > 1 slower), off (more than 20 % either way: recalibrate), checked_at",
    )
    latency_source: Literal["measured-here", "onboarded", "other-machine"] = Field(
        "other-machine",
        description="measured-here or onboarded: the table was made on a machine with this server's machine key "
        "(its latencies hold here); other-machine: measured elsewhere (`easnet onboard` makes this machine's)",
    )
    matches_this_machine: bool = Field(False, description="whether the table's machine key is this server's")
    machine_key: dict[str, Any] | None = Field(
        None, description="the machine key the table was measured under; None for a table that records none"
    )
    meta: dict[str, Any] = Field(default_factory=dict, description="all of the table's metadata")


class RunOffer(BaseModel):
    """One run resolution a camera can be served at."""

    table: str = Field(description="the latency table of that run resolution")
    run_resolution: str
    resize_ms: float = Field(description="what the in-graph resizes add for this camera")
    fastest_ms: float = Field(description="the fastest sub-network there, resizes included")


class CameraOffer(BaseModel):
    """What a family (device, backend, precision) answers for one camera resolution."""

    family: str = Field(description="the value of device in POST /subnet (with resolution = camera)")
    camera: str = Field(description="camera resolution HxW: the value of resolution in POST /subnet")
    fastest_ms: float = Field(description="the lowest latency_ms answered: the fastest over every run resolution")
    runs: list[RunOffer]


class DeviceList(BaseModel):
    """Every latency table the service knows, and per family and camera resolution the budgets it answers."""

    devices: list[DeviceInfo]
    families: list[CameraOffer] = Field(default_factory=list)


class TableUploaded(BaseModel):
    """A latency table accepted by an upload."""

    name: str
    replaced: bool
    device: DeviceInfo


class Health(BaseModel):
    """Liveness."""

    status: str


class Readiness(BaseModel):
    """Readiness: the supernet, the predictor and the tables are loaded."""

    status: str = Field(description="ready, loading, failed or no-tables")
    detail: str | None = None
    tables: int | None = None
    supernet_sha256: str | None = None
    rejected_connections: int = Field(
        0, description="requests this server process refused with 503 over EASNET_MAX_CONNECTIONS (easnet serve)"
    )


class ErrorBody(BaseModel):
    """An error: what was wrong and, where it helps, what is accepted."""

    detail: Any = Field(description="message, or FastAPI's list of validation errors")


class BudgetError(BaseModel):
    """No sub-network meets the budget (or another invalid request)."""

    detail: Any
    fastest_ms: float | None = Field(None, description="the fastest latency achievable on the device, when relevant")
    device: str | None = None
