"""Which machine this is: the one module that owns the machine key.

A ``MachineKey`` tells apart the machines a latency holds on: the CPU vendor and model, the ISA features that
change the kernels a backend picks (``FEATURES``), the cores this process may use, and the backend with its
version. A model string alone does not: ``Intel(R) Xeon(R) Processor`` names CPUs with and without AMX and bf16.
Tables record the key they were measured under in ``meta.machine_key``; a table whose key equals this machine's
was measured here (``latency_source``), and among tables of other machines the closest key is the best guess.
"""

from __future__ import annotations

import math
import os
import platform
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from functools import cache
from pathlib import Path
from typing import Any

#: the CPU flags (as /proc/cpuinfo spells them) that decide which kernels OpenVINO, oneDNN and onnxruntime run
FEATURES: tuple[str, ...] = (
    "avx2",
    "avx512f",
    "avx512_vnni",
    "avx512_bf16",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
)
#: ``latency_source`` values: measured by ``easnet profile`` on a machine with this key, made by ``easnet onboard``
#: on one, or measured on another machine (the key it was measured on rides along)
MEASURED_HERE, ONBOARDED, OTHER_MACHINE = "measured-here", "onboarded", "other-machine"
LATENCY_SOURCES = (MEASURED_HERE, ONBOARDED, OTHER_MACHINE)


@dataclass(frozen=True)
class MachineKey:
    """What a latency depends on besides the network: CPU (or GPU), ISA features, cores, backend and version."""

    vendor: str
    model: str
    features: tuple[str, ...]
    cores: int
    backend: str
    backend_version: str

    def to_json(self) -> dict[str, Any]:
        """The ``meta.machine_key`` object."""
        out = asdict(self)
        out["features"] = list(self.features)
        return out

    @classmethod
    def from_json(cls, data: Any) -> MachineKey | None:
        """The key of a ``meta.machine_key`` object, None when ``data`` is not one."""
        if not isinstance(data, Mapping):
            return None
        try:
            features = data.get("features", [])
            if not isinstance(features, list | tuple):
                return None
            return cls(
                vendor=str(data["vendor"]),
                model=str(data["model"]),
                features=tuple(sorted(str(f) for f in features)),
                cores=int(data["cores"]),
                backend=str(data["backend"]),
                backend_version=str(data["backend_version"]),
            )
        except (KeyError, TypeError, ValueError):
            return None

    def describe(self) -> str:
        """One short phrase: ``AMD EPYC (AuthenticAMD; avx2; 2 cores; openvino 2026.4.1)``."""
        flags = " ".join(self.features) or "no AVX2"
        return f"{self.model} ({self.vendor}; {flags}; {self.cores} cores; {self.backend} {self.backend_version})"

    def distance(self, other: MachineKey) -> float:
        """How far two keys are apart (0: the same machine kind): the backend, then the ISA features (each
        differing feature changes a family of kernels), the vendor, the cores, the model, the version."""
        if self == other:
            return 0.0
        d = 100.0 * (self.backend != other.backend)
        d += 4.0 * len(set(self.features) ^ set(other.features))
        d += 3.0 * (self.vendor != other.vendor)
        d += 2.0 * abs(math.log2(max(self.cores, 1) / max(other.cores, 1)))
        d += 1.0 * (self.model != other.model)
        d += 0.5 * (self.backend_version != other.backend_version)
        return d


def device_kind(device: Any) -> str:
    """``"cpu"`` or ``"cuda"`` of a ``meta.device`` value such as ``cuda:0``."""
    return str(device).split(":")[0]


def _cpuinfo() -> dict[str, str]:
    info: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            name, _, value = line.partition(":")
            name = name.strip()
            if name and name not in info:  # the first processor's fields
                info[name] = value.strip()
            if not line.strip() and info:
                break
    except OSError:
        pass
    return info


def cpu_features() -> tuple[str, ...]:
    """This CPU's ``FEATURES`` (what it reports, never a pinned key)."""
    return parse_features(_cpuinfo().get("flags", ""))


def parse_features(flags: str) -> tuple[str, ...]:
    """The ``FEATURES`` present in a /proc/cpuinfo ``flags`` line, sorted."""
    present = set(flags.split())
    return tuple(sorted(f for f in FEATURES if f in present))


@cache
def machine_model(kind: str) -> str:
    """This machine's CPU model (from /proc/cpuinfo) or CUDA device name, as tables record it in ``device_model``."""
    if kind == "cuda":
        try:
            import torch

            return torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no CUDA device"
        except Exception:  # no usable CUDA: no table is "profiled here"
            return "no CUDA device"
    return _cpuinfo().get("model name") or platform.processor() or platform.machine() or "unknown"


def device_model(device: str) -> str:
    """The model of ``device`` (``cpu``, ``cuda``, ``cuda:N``) on this machine, for a table being profiled."""
    if device.startswith("cuda") and device != "cuda":
        import torch

        return torch.cuda.get_device_name(torch.device(device))
    return machine_model(device_kind(device))


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def backend_version(backend: str) -> str:
    """The release of ``backend`` installed here (``2026.4.1`` for OpenVINO's long build string)."""
    module = {"openvino": "openvino", "onnxruntime": "onnxruntime", "torch": "torch"}.get(backend)
    if module is None:
        return "unknown"
    try:
        version = __import__(module).__version__
    except (ImportError, AttributeError):
        return "not installed"
    return release(str(version))


def release(version: str) -> str:
    """A version string cut to its release (``2026.4.1-22982-...`` -> ``2026.4.1``; ``2.13.0+cpu`` -> ``2.13.0``)."""
    return version.split("-")[0].split("+")[0]


#: a JSON object of ``vendor``, ``model``, ``features`` and ``cores`` that replaces what this machine reports: to
#: answer as a machine of another kind would (the test suite pins its machine so; the backend stays this one's)
KEY_ENV = "EASNET_MACHINE_KEY"


def this_machine(backend: str, kind: str = "cpu") -> MachineKey:
    """This machine's key for tables of ``backend`` on a ``kind`` device (``cpu``; ``cuda``: the GPU's name), or
    the one ``EASNET_MACHINE_KEY`` names."""
    pinned = os.environ.get(KEY_ENV)
    if pinned and kind == "cpu":
        return _pinned(pinned, backend)
    return _probed(backend, kind)


@cache
def _pinned(text: str, backend: str) -> MachineKey:
    import json

    try:
        data = json.loads(text)
        key = MachineKey.from_json({"backend": backend, "backend_version": backend_version(backend), **data})
    except ValueError:
        key = None
    if key is None:
        raise ValueError(
            f"{KEY_ENV} must be a JSON object with vendor, model, features (a list) and cores, got {text!r}"
        )
    return key


@cache
def _probed(backend: str, kind: str) -> MachineKey:
    info = _cpuinfo()
    if kind == "cuda":
        return MachineKey("NVIDIA", machine_model("cuda"), (), 1, backend, backend_version(backend))
    return MachineKey(
        vendor=info.get("vendor_id", platform.machine() or "unknown"),
        model=machine_model("cpu"),
        features=parse_features(info.get("flags", "")),
        cores=usable_cores(),
        backend=backend,
        backend_version=backend_version(backend),
    )


def key_of(meta: Mapping[str, Any]) -> MachineKey | None:
    """The machine key a table with ``meta`` records, None for a table made before keys were recorded."""
    return MachineKey.from_json(meta.get("machine_key"))


def here_for(meta: Mapping[str, Any]) -> MachineKey:
    """This machine's key for the backend and device of a table with ``meta``."""
    return this_machine(str(meta.get("backend", "")), device_kind(meta.get("device", "cpu")))


def key_distance(meta: Mapping[str, Any]) -> float:
    """How far the machine a table was measured on is from this one (``inf`` when the table records no key)."""
    key = key_of(meta)
    return math.inf if key is None else key.distance(here_for(meta))


def profiled_here(meta: Mapping[str, Any]) -> bool:
    """Whether a table with ``meta`` was measured on a machine with this machine's key."""
    return key_distance(meta) == 0.0


def measurable_here(meta: Mapping[str, Any]) -> bool:
    """Whether this process can re-time a table with ``meta`` as it was measured (a CPU table with this key)."""
    return meta.get("device") == "cpu" and profiled_here(meta)


def latency_source(meta: Mapping[str, Any]) -> str:
    """``measured-here``, ``onboarded`` (made by ``easnet onboard`` on a machine with this key) or
    ``other-machine``."""
    if not profiled_here(meta):
        return OTHER_MACHINE
    return ONBOARDED if isinstance(meta.get("onboarding"), Mapping) else MEASURED_HERE


def source_json(meta: Mapping[str, Any]) -> dict[str, Any]:
    """``{"latency_source", "profiled_on"}`` for an answer from a table with ``meta`` (``profiled_on``: the key
    it was measured under, None for a table that records none)."""
    key = key_of(meta)
    return {"latency_source": latency_source(meta), "profiled_on": None if key is None else key.to_json()}


def cross_machine_path() -> Path:
    """The shipped record of tables timed on other machines (``bench/onboarding.py`` measures it)."""
    return Path(__file__).resolve().parents[1] / "latency_tables" / "validation" / "cross_machine.json"


def expected_error(profiled_on: MachineKey | None, here: MachineKey) -> str:
    """What the shipped cross-machine measurements say a table of ``profiled_on`` does on ``here``: the range of
    measured / predicted over the closest pair of machine kinds recorded."""
    import json

    try:
        observations = json.loads(cross_machine_path().read_text()).get("observations", [])
    except (OSError, ValueError, AttributeError):
        observations = []
    best: tuple[float, dict[str, Any]] | None = None
    for o in observations:
        src = MachineKey.from_json({**o.get("profiled_on", {}), "backend": here.backend, "backend_version": ""})
        dst = MachineKey.from_json({**o.get("timed_on", {}), "backend": here.backend, "backend_version": ""})
        if src is None or dst is None or not o.get("ratios"):
            continue
        d = 0.0 if profiled_on is None else len(set(src.features) ^ set(profiled_on.features))
        d += len(set(dst.features) ^ set(here.features)) + 0.5 * (dst.vendor != here.vendor)
        if best is None or d < best[0]:
            best = (d, o)
    if best is None:
        return "an error nobody has measured"
    ratios = best[1]["ratios"]
    on = " ".join(best[1]["timed_on"].get("features", [])) or "no AVX2"
    return (
        f"the exported network to take {min(ratios):.2f}-{max(ratios):.2f}x its predicted time (measured on a "
        f"{best[1]['timed_on'].get('model', '?')} with {on})"
    )


def mismatch_warning(table_name: str, meta: Mapping[str, Any]) -> str | None:
    """One line for stderr when a table with ``meta`` was measured on another machine kind (None otherwise):
    whose it is, the error to expect, and the command that makes this machine's."""
    if latency_source(meta) != OTHER_MACHINE:
        return None
    key, here = key_of(meta), here_for(meta)
    whose = "a machine it does not record" if key is None else key.describe()
    return (
        f"warning: {table_name}'s latencies were measured on {whose}, not on this {here.describe()}; expect "
        f"{expected_error(key, here)}. `easnet onboard -o DIR` builds this machine's tables in about 5 minutes "
        "(then export EASNET_TABLES_DIR=DIR)"
    )
