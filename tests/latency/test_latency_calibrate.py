"""Quick calibration: a refit on this machine's measurements, with history, written atomically."""

from __future__ import annotations

import functools
import json
import os
from dataclasses import replace
from types import SimpleNamespace

import pytest
from table_fakes import write_fake_table

from easnet_search import Arch, EASNet
from easnet_search.cli import main
from easnet_search.latency import LatencyTable
from easnet_search.latency.calibrate import HISTORY_LIMIT, calibrate_table, calibration_archs

TWO = [Arch.preset("S"), Arch.preset("M")]


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class LinearBackend:
    """Runs 'take' ``slope * raw + intercept`` ms of a fake clock, raw being the table's sum for the arch."""

    def __init__(self, table: LatencyTable, clock: FakeClock, slope: float, intercept: float) -> None:
        self.table, self.clock, self.slope, self.intercept = table, clock, slope, intercept
        self.prepared: list[Arch] = []

    def prepare(self, module, inputs):  # type: ignore[no-untyped-def]
        ms = self.slope * self.table.predict_raw(module.arch) + self.intercept
        self.prepared.append(module.arch)

        def run() -> None:
            self.clock.t += ms / 1e3

        return run

    def threads(self) -> int:
        return 1


@pytest.fixture(scope="module")
def net() -> EASNet:
    return EASNet().eval()


def test_calibration_archs_span_the_table_and_every_refinement_depth(tmp_path) -> None:
    table = LatencyTable.load(write_fake_table(tmp_path, "dev"))
    archs = calibration_archs(table)
    ids = {a.id for a in archs}
    assert {Arch.preset(n).id for n in ("L", "M", "S")} <= ids
    assert table.fastest()[0].id in ids and table.slowest()[0].id in ids
    assert {a.r for a in archs} == {0, 1, 2} and len(ids) == len(archs)


def test_the_refit_recovers_a_known_slope_and_keeps_the_old_calibration(tmp_path, net) -> None:
    table = LatencyTable.load(write_fake_table(tmp_path, "dev"))
    clock = FakeClock()
    backend = LinearBackend(table, clock, slope=2.5, intercept=4.0)
    report = calibrate_table(table, net, backend, repetitions=2, clock=clock, fingerprint_machine=False)
    cal = report.table.calibration
    assert cal.slope == pytest.approx(2.5) and cal.intercept == pytest.approx(4.0, abs=1e-6)
    assert cal.n == len(report.archs) and cal.calibrated_at and len(cal.samples) == cal.n
    assert cal.history[0]["slope"] == table.calibration.slope == 1.5 and cal.history[0]["intercept"] == 2.0
    figures = report.figures()
    assert figures["after"]["within_10pct"] == 1.0 and figures["before"]["mape"] > 10
    assert report.table.entries == table.entries and report.table.meta == table.meta
    for arch, measured in zip(report.archs, report.measured_ms):
        assert report.table.predict(arch) == pytest.approx(measured)


def test_history_is_newest_first_bounded_and_survives_a_round_trip(tmp_path, net) -> None:
    path = write_fake_table(tmp_path, "dev")
    table = LatencyTable.load(path)
    # a history already full (oldest last), then two refits: the bound holds and the newest come first
    full = tuple({"slope": 100.0 + k, "intercept": 0.0, "n": 2, "calibrated_at": None} for k in range(HISTORY_LIMIT))
    table = table.with_calibration(replace(table.calibration, history=full))
    clock = FakeClock()
    for k in range(2):
        backend = LinearBackend(table, clock, 1.0 + k, 0.0)
        table = calibrate_table(table, net, backend, 1, archs=TWO, clock=clock, fingerprint_machine=False).table
    history = table.calibration.history
    assert len(history) == HISTORY_LIMIT and history[0]["slope"] == pytest.approx(1.0)
    assert history[1]["slope"] == 1.5 and history[2]["slope"] == 100.0  # the refits, then the oldest kept
    assert history[-1]["slope"] == 100.0 + HISTORY_LIMIT - 3  # the two oldest of the full history dropped
    table.save(path)
    again = LatencyTable.load(path)
    assert again.calibration == table.calibration


def test_a_failed_write_leaves_the_old_table(tmp_path, net, monkeypatch) -> None:
    path = write_fake_table(tmp_path, "dev")
    before = path.read_bytes()
    table = LatencyTable.load(path)
    clock = FakeClock()
    new = calibrate_table(
        table, net, LinearBackend(table, clock, 3.0, 0.0), 1, archs=TWO, clock=clock, fingerprint_machine=False
    ).table

    def fail(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        new.save(path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["dev.json"]


def test_onboard_quick_writes_the_refit(tmp_path, net, monkeypatch, capsys) -> None:
    path = write_fake_table(tmp_path, "dev")
    table = LatencyTable.load(path)
    clock = FakeClock()
    monkeypatch.setattr("easnet_search.cli.onboard.load_supernet", lambda p: net)
    monkeypatch.setattr(
        "easnet_search.latency.calibrate.table_backend", lambda *a: LinearBackend(table, clock, 2.0, 1.0)
    )
    monkeypatch.setattr(
        "easnet_search.latency.calibrate.calibrate_table", functools.partial(calibrate_table, clock=clock)
    )
    out = tmp_path / "out" / "dev.json"
    assert main(["onboard", "--quick", "--device", str(path), "-o", str(out), "--repetitions", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["slope"] == pytest.approx(2.0) and report["after"]["within_10pct"] == 1.0
    written = LatencyTable.load(out)
    assert written.calibration.slope == pytest.approx(2.0)
    assert set(written.meta["fingerprint"]["ops_ms"]) >= {"gemm", "conv3x3"}  # the machine these measurements saw
    assert LatencyTable.load(path).calibration.slope == 1.5  # -o: the original is untouched


def test_onboard_quick_will_not_overwrite_a_shipped_table(monkeypatch, capsys) -> None:
    from easnet_search.latency import list_tables

    monkeypatch.delenv("EASNET_TABLES_DIR", raising=False)
    name = list_tables()[0].name
    assert main(["onboard", "--quick", "--device", name]) == 2
    err = capsys.readouterr().err
    assert "is shipped with easnet" in err and "export EASNET_TABLES_DIR=" in err and f"--device {name}" in err


def test_onboard_quick_writes_a_shipped_tables_copy_into_the_users_folder(tmp_path, monkeypatch, capsys) -> None:
    from easnet_search.latency import TableCatalog, list_tables

    shipped = list_tables()[0]
    own = tmp_path / "tables"
    monkeypatch.setenv("EASNET_TABLES_DIR", str(own))
    monkeypatch.setattr("easnet_search.cli.onboard.load_supernet", lambda p: None)
    refit = shipped.with_calibration(replace(shipped.calibration, slope=shipped.calibration.slope * 1.25))
    report = SimpleNamespace(table=refit, archs=[], figures=lambda: {"seconds": 1.0, "slope": 1.25})
    monkeypatch.setattr("easnet_search.latency.calibrate.calibrate_table", lambda *a, **k: report)
    assert main(["onboard", "--quick", "--device", shipped.name, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["output"] == str(own / f"{shipped.name}.json")
    found = TableCatalog().resolve(shipped.name)  # the copy shadows the shipped table
    assert found.path == own / f"{shipped.name}.json"
    assert found.table.calibration.slope == pytest.approx(shipped.calibration.slope * 1.25)
