"""Machine keys the tests act as (``EASNET_MACHINE_KEY``): the shipped tables' machines and one that is neither."""

from __future__ import annotations

import json

#: the AMX Xeon the shipped Xeon tables were profiled on: the suite's machine unless a test says otherwise
AMX_XEON = {
    "vendor": "GenuineIntel",
    "model": "Intel(R) Xeon(R) Processor",
    "features": ["amx_bf16", "amx_int8", "amx_tile", "avx2", "avx512_bf16", "avx512_vnni", "avx512f"],
    "cores": 2,
}
#: the AVX2 EPYC of the shipped INT8 tables
EPYC = {"vendor": "AuthenticAMD", "model": "AMD EPYC", "features": ["avx2"], "cores": 2}
#: an AVX-512 Xeon without AMX or bf16 (same model string as the AMX one): no shipped table is of it
AVX512_XEON = {
    "vendor": "GenuineIntel",
    "model": "Intel(R) Xeon(R) Processor",
    "features": ["avx2", "avx512_vnni", "avx512f"],
    "cores": 2,
}


def as_env(key: dict) -> str:
    """The ``EASNET_MACHINE_KEY`` value of ``key``."""
    return json.dumps(key)
