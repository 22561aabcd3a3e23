"""The level check: two sub-networks timed end to end, and a table's predictions scaled by what they measured."""

from __future__ import annotations

import numpy as np
import pytest
from table_fakes import fake_table_json, write_fake_table
from test_latency_calibrate import FakeClock, LinearBackend

from easnet_search import Arch, EASNet
from easnet_search.latency import LatencyTable, TableError
from easnet_search.latency.level import level_archs, measure_level


@pytest.fixture(scope="module")
def net() -> EASNet:
    return EASNet().eval()


@pytest.fixture()
def table(tmp_path) -> LatencyTable:
    return LatencyTable.load(write_fake_table(tmp_path, "dev"))


def _machine(table: LatencyTable, factor: float) -> tuple[LinearBackend, FakeClock]:
    """A backend that runs every sub-network ``factor`` times as long as ``table`` predicts."""
    clock = FakeClock()
    cal = table.calibration
    return LinearBackend(table, clock, factor * cal.slope, factor * cal.intercept), clock


def _sampled(n: int = 12) -> list[Arch]:
    rng = np.random.default_rng(3)
    return [Arch.sample(rng).canonical() for _ in range(n)]


@pytest.mark.parametrize("factor", [0.6, 1.0, 2.5])
def test_the_level_is_the_factor_the_machine_runs_at(table, net, factor) -> None:
    backend, clock = _machine(table, factor)
    level = measure_level(table, net, backend, repetitions=2, clock=clock)
    assert level.ratio == pytest.approx(factor)
    assert [a.id for a in level.archs] == [a.id for a in level_archs()]
    assert [a.id for a in backend.prepared] == [a.id for a in level_archs()]  # through the given backend
    for arch, measured, predicted in zip(level.archs, level.measured_ms, level.predicted_ms):
        assert predicted == pytest.approx(table.predict(arch)) and measured == pytest.approx(factor * predicted)
    assert level.seconds > 0 and level.measured_at
    assert ("slower" if factor > 1 else "faster") in level.message() and "EASNet-M" in level.message()


def test_an_adjusted_table_predicts_what_the_machine_measures(table, net) -> None:
    backend, clock = _machine(table, 1.8)
    adjusted = measure_level(table, net, backend, repetitions=1, clock=clock).apply(table)
    for arch in _sampled():
        assert adjusted.predict(arch) == pytest.approx(1.8 * table.predict(arch))
    assert adjusted.entries == table.entries and adjusted.name == table.name
    assert adjusted.meta["level"]["ratio"] == pytest.approx(1.8) and "level" not in table.meta
    assert adjusted.fastest()[0] == table.fastest()[0]  # one factor: the order of sub-networks holds


def test_levels_do_not_compound_and_unscaled_gives_the_table_back(table, net) -> None:
    twice = table.scaled(2.0).scaled(3.0)
    arch = Arch.preset("M")
    assert twice.predict(arch) == pytest.approx(3.0 * table.predict(arch))
    assert twice.unscaled().calibration.slope == pytest.approx(table.calibration.slope)
    assert twice.unscaled().meta == table.meta and table.unscaled() is table
    # the check measures against the base predictions, whatever level the table carries
    backend, clock = _machine(table, 1.5)
    assert measure_level(twice, net, backend, repetitions=1, clock=clock).ratio == pytest.approx(1.5)


def test_an_adjusted_table_round_trips_and_a_bad_level_is_refused(table, tmp_path) -> None:
    adjusted = table.scaled(1.25, level={"measured_at": "2026-12-16T00:00:00+00:00"})
    path = tmp_path / "adjusted.json"
    adjusted.save(path)
    again = LatencyTable.load(path)
    assert again.meta["level"] == adjusted.meta["level"] and again.calibration == adjusted.calibration
    assert again.unscaled().calibration.slope == pytest.approx(table.calibration.slope)
    doc = fake_table_json()
    doc["meta"]["level"] = {"ratio": -1}
    with pytest.raises(TableError, match="meta.level"):
        LatencyTable.from_json(doc, "bad.json")
    with pytest.raises(ValueError, match="finite factor > 0"):
        table.scaled(float("nan"))


def test_a_level_far_outside_any_machine_is_an_error_naming_the_table(table, net) -> None:
    backend, clock = _machine(table, 100.0)
    with pytest.raises(ValueError, match="dev: this machine measured 100x"):
        measure_level(table, net, backend, repetitions=1, clock=clock)
    with pytest.raises(ValueError, match="repetitions"):
        measure_level(table, net, backend, repetitions=0, clock=clock)


def test_calibrating_an_adjusted_table_refits_the_base_and_drops_the_level(table, net) -> None:
    from easnet_search.latency.calibrate import calibrate_table

    backend, clock = _machine(table, 2.0)
    report = calibrate_table(table.scaled(3.0), net, backend, 1, clock=clock, fingerprint_machine=False)
    assert "level" not in report.table.meta
    assert report.table.calibration.history[0]["slope"] == pytest.approx(table.calibration.slope)
    assert report.table.predict(Arch.preset("M")) == pytest.approx(2.0 * table.predict(Arch.preset("M")))
