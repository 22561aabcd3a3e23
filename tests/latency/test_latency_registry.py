"""Finding tables: shipped folder, EASNET_TABLES_DIR, extra folders, names, paths and the default."""

import pytest
from table_fakes import write_fake_table

from easnet_search import Arch
from easnet_search.latency import TableError, default_table, list_tables, resolve_table
from easnet_search.latency.registry import TABLES_ENV, shipped_dir


def test_extra_dirs_and_env(tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    write_fake_table(a, "alpha")
    write_fake_table(b, "beta")
    monkeypatch.setenv(TABLES_ENV, str(a))
    names = [t.name for t in list_tables([b])]
    assert "alpha" in names and "beta" in names
    assert resolve_table("beta", [b]).name == "beta"
    assert resolve_table(str(b / "beta.json")).name == "beta"


def test_unknown_name_lists_known(tmp_path):
    write_fake_table(tmp_path, "gamma")
    with pytest.raises(TableError, match="gamma"):
        resolve_table("no-such-table", [tmp_path])


def test_invalid_files_are_skipped(tmp_path, caplog):
    write_fake_table(tmp_path, "good")
    (tmp_path / "broken.json").write_text("{}")
    names = [t.name for t in list_tables([tmp_path])]
    assert "good" in names and "broken" not in names
    assert "broken.json" in caplog.text


def test_default_prefers_this_device_model_then_torch_bf16(tmp_path, monkeypatch):
    monkeypatch.setattr("easnet_search.latency.registry.shipped_dir", lambda: tmp_path / "none")
    monkeypatch.delenv(TABLES_ENV, raising=False)
    write_fake_table(tmp_path, "other-cpu", device_model="Some Other CPU", dtype="bfloat16")
    write_fake_table(tmp_path, "here-ort", backend="onnxruntime")
    write_fake_table(tmp_path, "here-fp32")
    write_fake_table(tmp_path, "here-bf16", dtype="bfloat16")
    monkeypatch.setattr("easnet_search.latency.registry.device_model", lambda device: "Test CPU")
    assert default_table(extra_dirs=[tmp_path]).name == "here-bf16"
    assert default_table(resolution=(96, 192), extra_dirs=[tmp_path]).name == "here-bf16"
    with pytest.raises(TableError, match="easnet profile"):
        default_table(resolution=(480, 640), extra_dirs=[tmp_path])
    with pytest.raises(TableError, match="no latency table for cuda"):
        default_table("cuda", extra_dirs=[tmp_path])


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
