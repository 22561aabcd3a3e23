"""The machine fingerprint: measured, stored in a table, compared, and warned about."""

from __future__ import annotations

import json

import pytest
from table_fakes import write_fake_table

from easnet_search.latency import LatencyTable
from easnet_search.latency.fingerprint import WARN_RATIO, MachineCheck, check_machine, compare, measure_fingerprint


@pytest.fixture(scope="module")
def fingerprint() -> dict:
    return measure_fingerprint((96, 192), "float32", repeats=2)


def test_a_fingerprint_times_the_dominant_operations(fingerprint: dict) -> None:
    assert set(fingerprint["ops_ms"]) == {"gemm", "conv3x3", "grid_sample", "memcopy"}
    assert all(ms > 0 for ms in fingerprint["ops_ms"].values())
    assert fingerprint["resolution"] == [96, 192] and fingerprint["measured_at"]


@pytest.mark.parametrize("factor, off", [(1.0, False), (1.5, True), (0.7, True), (1.1, False)])
def test_the_ratio_is_the_geometric_mean_of_now_over_then(fingerprint: dict, factor: float, off: bool) -> None:
    now = {**fingerprint, "ops_ms": {k: v * factor for k, v in fingerprint["ops_ms"].items()}}
    check = compare("dev", fingerprint, now)
    assert check.ratio == pytest.approx(factor) and check.off == off
    assert ("slower" if factor > 1 else "faster") in check.message() or factor == 1.0
    assert ("easnet onboard --quick --device dev" in check.message()) == off


def test_one_slow_operation_moves_the_ratio_by_its_share(fingerprint: dict) -> None:
    now = {**fingerprint, "ops_ms": {**fingerprint["ops_ms"], "gemm": fingerprint["ops_ms"]["gemm"] * 16}}
    assert compare("dev", fingerprint, now).ratio == pytest.approx(2.0)  # (16 * 1 * 1 * 1) ** (1/4)


def test_a_table_without_a_fingerprint_says_how_to_get_one(fingerprint: dict) -> None:
    check = compare("dev", None, fingerprint)
    assert check.ratio is None and not check.off and "stores no machine fingerprint" in check.message()


def test_a_table_without_a_fingerprint_is_not_benchmarked(tmp_path, monkeypatch) -> None:
    def never(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise AssertionError("nothing stored to compare with: no micro-benchmark")

    monkeypatch.setattr("easnet_search.latency.fingerprint.measure_fingerprint", never)
    check = check_machine(LatencyTable.load(write_fake_table(tmp_path, "dev")))
    assert check.ratio is None and check.ops_ratio == {}


def test_the_hint_names_a_command_that_works_with_and_without_a_tables_folder(monkeypatch, fingerprint) -> None:
    monkeypatch.delenv("EASNET_TABLES_DIR", raising=False)
    unset = compare("dev", None, fingerprint).message()
    assert "export EASNET_TABLES_DIR=" in unset and "easnet onboard --quick --device dev" in unset
    monkeypatch.setenv("EASNET_TABLES_DIR", "/somewhere")
    assert "export" not in compare("dev", None, fingerprint).message()


def test_a_stored_fingerprint_round_trips_and_is_checked(tmp_path, fingerprint: dict) -> None:
    path = write_fake_table(tmp_path, "dev")
    LatencyTable.load(path).with_meta(fingerprint=fingerprint).save(path)
    table = LatencyTable.load(path)
    assert table.meta["fingerprint"] == fingerprint
    check = check_machine(table)
    assert isinstance(check, MachineCheck) and check.ratio is not None and check.ratio > 0
    assert set(check.ops_ratio) == set(fingerprint["ops_ms"])


def test_easnet_search_warns_when_the_machine_is_off(tmp_path, monkeypatch, capsys) -> None:
    import easnet_search.latency.fingerprint as fingerprint
    import easnet_search.latency.machine as machine
    from easnet_search.cli import search_main
    from easnet_search.latency import list_tables

    table = list_tables()[0]
    # the check runs for tables measured under this machine's key: make this one so, whatever CPU runs the test
    key = {k: v for k, v in table.meta["machine_key"].items() if k not in ("backend", "backend_version")}
    monkeypatch.setenv(machine.KEY_ENV, json.dumps(key))
    slow = MachineCheck(table.name, 1.0 + 2 * WARN_RATIO, {}, "2026-12-16T09:00:00+00:00")
    monkeypatch.setattr(fingerprint, "check_machine", lambda table: slow)
    budget = table.slowest()[1]
    assert search_main(["--budget", f"{budget}ms", "--device", table.name]) == 0
    captured = capsys.readouterr()
    assert "warning: this machine runs 40 % slower" in captured.err and "easnet onboard --quick" in captured.err
    assert search_main(["--budget", f"{budget}ms", "--device", table.name, "--no-machine-check"]) == 0
    assert "warning" not in capsys.readouterr().err
