"""The test suite's root: its folder holds helpers every test folder imports (``shared_data``, ``net_helpers``,
``machine_keys``).

Under pytest-xdist (the README's command runs ``-n auto``) every worker gets its share of the cores: torch's
default of one thread per core in each of N workers would put N times the threads on the cores, and an
oversubscribed torch spins instead of computing. Set before torch is imported, so the processes tests start
(servers, CLIs, build workers) inherit it too."""

from __future__ import annotations

import os

import pytest
from machine_keys import AMX_XEON, as_env

# the suite answers as the machine the shipped Xeon tables were profiled on, whatever machine runs it (tests of
# another machine set their own key); servers and CLIs the tests start inherit it
os.environ.setdefault("EASNET_MACHINE_KEY", as_env(AMX_XEON))

_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _WORKERS > 1 and "OMP_NUM_THREADS" not in os.environ:
    os.environ["OMP_NUM_THREADS"] = str(max(1, (os.cpu_count() or 1) // _WORKERS))


def pytest_collection_modifyitems(items: list) -> None:
    """Refuse a collection with repeated test ids: pytest-xdist schedules by id and would run such tests once
    (schemathesis under pytest 9.2 names all its cases alike; constraints.txt pins the pytest it names apart)."""
    seen: dict[str, int] = {}
    for item in items:
        seen[item.nodeid] = seen.get(item.nodeid, 0) + 1
    repeated = {nodeid: n for nodeid, n in seen.items() if n > 1}
    if repeated:
        raise pytest.UsageError(f"test ids collected more than once (pytest-xdist would run them once): {repeated}")
