"""The table catalog: folders and shadowing, names, families, devices, paths, the default, and its errors."""

import os

import pytest
from table_fakes import pin_machine, write_fake_table

from easnet_search import Arch
from easnet_search.latency import (
    ResolutionNotProfiled,
    TableCatalog,
    TableError,
    UnknownDevice,
    list_tables,
    resolve_table,
)
from easnet_search.latency.entry import table_family
from easnet_search.latency.folders import TABLES_ENV, shipped_dir


@pytest.fixture
def here(monkeypatch):
    """This machine's CPU model is "Test CPU" (the fake tables' default)."""
    pin_machine(monkeypatch)


def catalog_of(*folders, **kwargs):
    return TableCatalog(shipped_dirs=list(folders), **kwargs)


def test_family_strips_the_resolution_only():
    assert table_family("cpu-x-torch-bf16-540x960") == "cpu-x-torch-bf16"
    assert table_family("board") == "board" and table_family("a-96x192-b") == "a-96x192-b"


def test_env_and_local_folders_shadow_shipped_ones(tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    write_fake_table(a, "alpha")
    write_fake_table(a, "same", device_model="From A")
    write_fake_table(b, "same", device_model="From B")
    monkeypatch.setenv(TABLES_ENV, str(a))
    catalog = TableCatalog(local_dirs=[b])
    assert catalog.dirs[0] == shipped_dir() and a in catalog.dirs and catalog.dirs[-1] == b
    assert {"alpha", "same"} <= set(catalog.names())
    assert catalog.get("same").table.meta["device_model"] == "From B" and catalog.get("same").source == "local"
    assert catalog.get("alpha").source == "shipped"
    assert [t.name for t in list_tables()] == sorted(t.name for t in list_tables())


def test_invalid_files_are_skipped_with_a_reason(tmp_path, caplog):
    write_fake_table(tmp_path, "good")
    (tmp_path / "broken.json").write_text("{}")
    (tmp_path / "garbage.json").write_bytes(b"\xff{")
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    catalog = catalog_of(tmp_path)
    assert catalog.names() == ["good"]
    assert "broken.json" in caplog.text and "garbage.json" in caplog.text and "deep.json" in caplog.text


def test_names_families_devices_and_paths(tmp_path, here):
    write_fake_table(tmp_path, "x-bf16-96x192", dtype="bfloat16", speed=2.0)
    write_fake_table(tmp_path, "x-bf16-192x384", (192, 384), dtype="bfloat16", speed=2.0)
    write_fake_table(tmp_path, "x-fp32-96x192")
    catalog = catalog_of(tmp_path)
    assert catalog.resolve("x-fp32-96x192").name == "x-fp32-96x192"  # a name pins its table
    with pytest.raises(ResolutionNotProfiled, match="several equally suitable"):
        catalog.resolve("x-bf16")  # a family at two resolutions, neither preferred
    assert catalog.resolve("x-bf16", (192, 384)).name == "x-bf16-192x384"
    assert catalog.resolve("x-bf16-96x192", (192, 384)).name == "x-bf16-192x384"  # a name's sibling
    assert catalog.resolve("cpu", (96, 192)).name == "x-bf16-96x192"  # the faster table
    assert catalog.resolve("cpu:0", (192, 384)).name == "x-bf16-192x384"
    path = str(tmp_path / "x-fp32-96x192.json")
    assert catalog.resolve(path).source == "file" and catalog.resolve(path).name == "x-fp32-96x192"
    with pytest.raises(UnknownDevice):
        catalog.resolve(path, allow_paths=False)


def test_the_default_prefers_this_model_then_540x960_then_validated_then_fastest(tmp_path, here):
    write_fake_table(tmp_path, "other-cpu", device_model="Some Other CPU", speed=10.0)
    write_fake_table(tmp_path, "here-unvalidated", speed=5.0, validated=False)
    write_fake_table(tmp_path, "here-ort", backend="onnxruntime", speed=1.5)
    write_fake_table(tmp_path, "here-fp32")
    write_fake_table(tmp_path, "here-ov-bf16", backend="openvino", dtype="bfloat16", speed=3.0)
    write_fake_table(tmp_path, "here-bf16-540x960", (540, 960), dtype="bfloat16", speed=0.1)
    catalog = catalog_of(tmp_path)
    assert catalog.resolve().name == "here-bf16-540x960" == catalog.resolve("cpu").name
    assert catalog.resolve(None, (96, 192)).name == "here-ov-bf16"
    with pytest.raises(ResolutionNotProfiled, match="easnet profile") as info:
        catalog.resolve(None, (480, 640))
    assert "here-ov-bf16 (96x192)" in str(info.value)
    with pytest.raises(UnknownDevice, match="cuda"):
        catalog.resolve("cuda")


def test_an_int8_table_is_never_chosen_unless_named(tmp_path, here):
    # INT8 changes the EPE, which the accuracy model does not predict: a faster INT8 table of this very machine
    # loses to a float table of another, at the default resolution and at its own
    write_fake_table(tmp_path, "other-ov-f32", device_model="Some Other CPU", backend="openvino", speed=3.0)
    write_fake_table(tmp_path, "here-ov-int8", backend="openvino", dtype="int8", speed=0.1)
    write_fake_table(tmp_path, "here-ov-int8-540x960", (540, 960), backend="openvino", dtype="int8", speed=0.1)
    catalog = catalog_of(tmp_path)
    assert catalog.resolve().name == "other-ov-f32" == catalog.resolve("cpu", (96, 192)).name
    assert catalog.resolve("here-ov-int8").name == "here-ov-int8"
    assert catalog.resolve("cpu", (540, 960)).name == "here-ov-int8-540x960"  # the only one there: still answers
    assert catalog.resolve_family().top.name == "other-ov-f32"  # the CLI's and the service's default camera
    assert catalog.resolve_family("cpu", (96, 192)).top.name == "other-ov-f32"


def test_equally_good_tables_are_an_error_naming_them(tmp_path):
    write_fake_table(tmp_path, "board-a", device="board")
    write_fake_table(tmp_path, "board-b", (192, 384), device="board")
    catalog = catalog_of(tmp_path)
    with pytest.raises(ResolutionNotProfiled, match="board-a .96x192., board-b .192x384."):
        catalog.resolve("board")
    assert catalog.resolve("board", (192, 384)).name == "board-b"


def test_unknown_devices_name_what_exists(tmp_path):
    write_fake_table(tmp_path, "gamma-96x192")
    catalog = catalog_of(tmp_path)
    with pytest.raises(UnknownDevice) as info:
        catalog.resolve("no-such-table")
    message = str(info.value)
    assert "gamma-96x192" in message and "families: gamma" in message and "devices: cpu" in message
    assert info.value.known == ["gamma-96x192"] and isinstance(info.value, TableError)
    with pytest.raises(TableError, match="no such latency table file"):
        catalog.resolve(str(tmp_path / "missing.json"))


def test_a_changed_folder_is_reloaded_on_refresh(tmp_path):
    write_fake_table(tmp_path, "one")
    catalog = catalog_of(tmp_path)
    assert catalog.names() == ["one"] and not catalog.changed()
    write_fake_table(tmp_path, "two")
    os.utime(tmp_path, ns=(0, 1))  # a new mtime even on a coarse-clock file system
    assert catalog.changed() and catalog.names() == ["one"]  # reloads are explicit
    catalog.refresh()
    assert catalog.names() == ["one", "two"]


def test_resolve_table_is_the_catalogs_answer():
    assert resolve_table().name == TableCatalog().resolve().name
    assert resolve_table("cpu", (270, 480)).resolution == (270, 480)


SHIPPED = list_tables()


def test_tables_are_shipped():
    assert shipped_dir().is_dir()
    assert len(SHIPPED) >= 4, f"expected the shipped tables in {shipped_dir()}"


@pytest.mark.parametrize("table", SHIPPED, ids=[t.name for t in SHIPPED])
def test_shipped_tables_order_presets_and_carry_validation(table):
    lat = {p: table.predict(Arch.preset(p)) for p in "LMS"}
    assert lat["L"] > lat["M"] > lat["S"] > 0
    assert table.validation is not None and table.validation["n"] >= 10
    fastest, slowest = table.fastest()[1], table.slowest()[1]
    assert fastest <= lat["S"] and lat["L"] <= slowest
