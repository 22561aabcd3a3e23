"""The machine key: CPU flags parsed, keys matched and ranked, the source of a latency, the closest table."""

from __future__ import annotations

import json

import pytest
from machine_keys import AMX_XEON, AVX512_XEON, EPYC, as_env
from table_fakes import fake_key, pin_machine, write_fake_table

from easnet_search.latency import TableCatalog, machine
from easnet_search.latency.machine import MachineKey, parse_features


def key(data: dict, backend: str = "openvino", version: str = "2026.4.1") -> MachineKey:
    made = MachineKey.from_json({**data, "backend": backend, "backend_version": version})
    assert made is not None
    return made


def test_features_are_the_kernel_deciding_flags_of_a_cpuinfo_line() -> None:
    flags = "fpu sse2 avx avx2 fma avx512f avx512dq avx512_vnni avx512_bf16 amx_bf16 amx_tile amx_int8 avx_vnni"
    assert parse_features(flags) == (
        "amx_bf16", "amx_int8", "amx_tile", "avx2", "avx512_bf16", "avx512_vnni", "avx512f",
    )  # fmt: skip
    assert parse_features("fpu sse2 avx avx2 fma sha_ni") == ("avx2",)
    assert parse_features("") == ()


def test_one_model_string_names_two_keys_and_the_distance_orders_them() -> None:
    amx, avx512, epyc = key(AMX_XEON), key(AVX512_XEON), key(EPYC)
    assert amx.model == avx512.model and amx != avx512  # "Intel(R) Xeon(R) Processor" both
    assert amx.distance(amx) == 0.0
    assert 0 < avx512.distance(amx) < epyc.distance(amx)  # fewer differing features, same vendor
    assert key(EPYC, version="2025.1.0").distance(epyc) == pytest.approx(0.5)  # only the release differs
    assert key(EPYC, backend="torch").distance(epyc) >= 100  # another backend is another table entirely
    assert MachineKey.from_json({"vendor": "x"}) is None and MachineKey.from_json("nope") is None
    assert MachineKey.from_json(epyc.to_json()) == epyc


def test_the_pinned_key_replaces_what_the_machine_reports(monkeypatch) -> None:
    monkeypatch.setenv(machine.KEY_ENV, as_env(EPYC))
    here = machine.this_machine("openvino")
    assert (here.vendor, here.features, here.cores) == ("AuthenticAMD", ("avx2",), 2)
    assert here.backend == "openvino" and here.backend_version == machine.backend_version("openvino")
    monkeypatch.setenv(machine.KEY_ENV, '{"vendor": "x"}')
    with pytest.raises(ValueError, match="EASNET_MACHINE_KEY must be a JSON object"):
        machine.this_machine("openvino")


def test_without_a_pin_the_key_is_read_from_this_machine(monkeypatch) -> None:
    monkeypatch.delenv(machine.KEY_ENV)
    here = machine.this_machine("torch")
    assert here.cores >= 1 and here.model and set(here.features) <= set(machine.FEATURES)
    assert here.backend_version == machine.release(__import__("torch").__version__)


@pytest.mark.parametrize(
    "pin, source",
    [(AMX_XEON, "measured-here"), (AVX512_XEON, "other-machine"), (EPYC, "other-machine")],
)
def test_the_shipped_xeon_tables_are_measured_here_only_on_the_amx_xeon(monkeypatch, pin, source) -> None:
    monkeypatch.setenv(machine.KEY_ENV, as_env(pin))
    table = TableCatalog().get("cpu-xeon-2c-openvino-bf16-540x960").table
    assert machine.latency_source(table.meta) == source
    assert machine.source_json(table.meta)["profiled_on"]["features"] == AMX_XEON["features"]
    warning = machine.mismatch_warning(table.name, table.meta)
    assert (warning is None) == (source == "measured-here")
    if warning is not None:
        assert "easnet onboard -o DIR" in warning and "AMD EPYC" not in warning.split("not on this")[0]


def test_an_onboarded_table_says_so_and_a_keyless_one_is_of_another_machine(tmp_path, monkeypatch) -> None:
    pin_machine(monkeypatch)
    write_fake_table(tmp_path, "made-here", onboarding={"source": "x"})
    write_fake_table(tmp_path, "profiled-here")
    keyless = write_fake_table(tmp_path, "old")
    doc = json.loads(keyless.read_text())
    del doc["meta"]["machine_key"]  # a table made before keys were recorded
    keyless.write_text(json.dumps(doc))
    catalog = TableCatalog(shipped_dirs=[tmp_path])
    sources = {e.name: machine.latency_source(e.table.meta) for e in catalog.entries()}
    assert sources == {"made-here": "onboarded", "profiled-here": "measured-here", "old": "other-machine"}


def test_with_no_table_of_this_key_the_closest_key_is_the_default(tmp_path, monkeypatch) -> None:
    pin_machine(monkeypatch, "Board CPU")
    far = {**fake_key("Far CPU"), "vendor": "Other", "features": ["avx2", "avx512f", "amx_tile"]}
    near = {**fake_key("Near CPU"), "features": ["avx2"]}
    write_fake_table(tmp_path, "far-fp32", device_model="Far CPU", machine_key=far, speed=9.0)
    write_fake_table(tmp_path, "near-fp32", device_model="Near CPU", machine_key=near)
    catalog = TableCatalog(shipped_dirs=[tmp_path])
    assert catalog.resolve().name == "near-fp32"  # slower, but measured on a machine like this one
    assert catalog.resolve_family().top.name == "near-fp32"
    write_fake_table(tmp_path, "here-fp32", device_model="Board CPU", speed=0.5)
    catalog.load()
    assert catalog.resolve().name == "here-fp32"  # a table of this very key beats the closest
