"""LatencyTable: prediction, calibration, exact fastest/slowest, JSON round trip and bad files."""

import copy
import json

import numpy as np
import pytest
from table_fakes import fake_ms, fake_table_json, write_fake_table

from easnet_search import Arch
from easnet_search.latency import Calibration, LatencyTable, TableError
from easnet_search.latency.keys import all_keys, arch_keys


@pytest.fixture
def table() -> LatencyTable:
    return LatencyTable.from_json(fake_table_json(), "fake")


def test_keys_cover_every_arch_and_are_distinct():
    keys = all_keys()
    assert len(keys) == len(set(keys)) == 4 * 2 * 3 * 4 + 4 + 4 + 3 + 2
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = Arch.sample(rng)
        assert set(arch_keys(a)) <= set(keys)
        # blocks + S costs + S regressions + one aggregation + the r refinements it runs
        assert len(arch_keys(a)) == sum(a.d[: a.s]) + 2 * a.s + 1 + a.r


@pytest.mark.parametrize("r", [0, 1, 2])
def test_each_refinement_stage_is_its_own_entry(table, r):
    arch = Arch.preset("M").with_refinement(r)
    refine = [k for k in arch_keys(arch) if k.startswith("refine/")]
    assert refine == ["refine/half", "refine/full"][:r]
    full = Arch.preset("M")
    dropped = sum(fake_ms(k) for k in ["refine/half", "refine/full"][r:])
    assert table.predict_raw(arch) == pytest.approx(table.predict_raw(full) - dropped)


@pytest.mark.parametrize("name", ["L", "M", "S"])
def test_predict_is_the_calibrated_sum(table, name):
    arch = Arch.preset(name)
    raw = sum(fake_ms(k) for k in arch_keys(arch))
    assert table.predict_raw(arch) == pytest.approx(raw)
    assert table.predict(arch) == pytest.approx(1.5 * raw + 2.0)
    assert table(arch) == table.predict(arch)


def test_equivalent_archs_predict_the_same(table):
    arch = Arch.sample(np.random.default_rng(3))
    assert table.predict(arch) == table.predict(arch.canonical())


def test_fastest_and_slowest_bound_every_sample(table):
    fast_arch, fast = table.fastest()
    slow_arch, slow = table.slowest()
    assert table.predict(fast_arch) == pytest.approx(fast)
    assert table.predict(slow_arch) == pytest.approx(slow)
    rng = np.random.default_rng(1)
    preds = [table.predict(Arch.sample(rng)) for _ in range(2000)]
    assert fast <= min(preds) and max(preds) <= slow
    # with these fake costs the extremes are known: smallest/largest choices everywhere, no / both refinements
    assert fast_arch == Arch.uniform(3, 2, 2, 2, r=0)
    assert slow_arch == Arch.uniform(7, 8, 4, 4)


def test_json_round_trip(tmp_path, table):
    path = tmp_path / "t.json"
    table.save(path)
    loaded = LatencyTable.load(path)
    assert loaded.name == "t" and loaded.path == path
    assert loaded.entries == table.entries and loaded.calibration.slope == 1.5
    assert loaded.resolution == (96, 192)
    arch = Arch.sample(np.random.default_rng(5))
    assert loaded.predict(arch) == table.predict(arch)
    assert not list(tmp_path.glob(".*tmp"))  # atomic write leaves no temporary file


def test_describe_lists_range_and_validation(table):
    d = table.describe()
    assert d["resolution"] == "96x192" and d["backend"] == "torch"
    assert d["latency_range_ms"][0] < d["latency_range_ms"][1]
    assert d["validation"]["within_10pct"] == 1.0


def _broken(mutate):
    data = fake_table_json()
    mutate(data)
    return data


BAD = {
    "wrong schema": (lambda d: d.update(schema="something-else"), "not a latency table"),
    "wrong version": (lambda d: d.update(version=99), "version 99"),
    "missing entry": (lambda d: d["entries"].pop("aggregation/S3"), "missing"),
    "unknown entry": (lambda d: d["entries"].update({"block/u9/first/k3/e2": d["entries"]["refine/half"]}), "unknown"),
    "non-numeric": (lambda d: d["entries"]["refine/full"].update(median_ms="fast"), "finite number"),
    "nan": (lambda d: d["entries"]["refine/full"].update(median_ms=float("nan")), "finite number"),
    "negative": (lambda d: d["entries"]["cost/s0"].update(mean_ms=-1.0), ">= 0"),
    "never measured": (lambda d: d["entries"]["cost/s0"].update(count=0), "never measured"),
    "missing field": (lambda d: d["entries"]["cost/s1"].pop("std_ms"), "lacks"),
    "missing meta": (lambda d: d["meta"].pop("device_model"), "meta.device_model"),
    "bad resolution": (lambda d: d["meta"].update(resolution=[10, "x"]), "meta.resolution"),
    "bad slope": (lambda d: d["calibration"].update(slope=-1.0), "slope"),
    "bad validation": (lambda d: d["validation"].update(mape="low"), "validation.mape"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_tables_name_file_and_problem(tmp_path, case):
    mutate, expected = BAD[case]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_broken(mutate)))
    with pytest.raises(TableError) as err:
        LatencyTable.load(path)
    assert str(path) in str(err.value) and expected in str(err.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(TableError, match="no such latency table"):
        LatencyTable.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(TableError, match="not readable as JSON"):
        LatencyTable.load(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(TableError, match="JSON object"):
        LatencyTable.load(bad)


def test_null_calibration_means_plain_sum(tmp_path):
    data = fake_table_json()
    data["calibration"] = None
    data["validation"] = None
    t = LatencyTable.from_json(data, "x")
    assert t.calibration == Calibration() and t.validation is None
    arch = Arch.preset("S")
    assert t.predict(arch) == pytest.approx(t.predict_raw(arch))


def test_from_json_does_not_alias_input():
    data = fake_table_json()
    before = copy.deepcopy(data)
    LatencyTable.from_json(data, "x")
    assert data == before


def test_write_fake_table_helper(tmp_path):
    path = write_fake_table(tmp_path, "dev")
    assert LatencyTable.load(path).name == "dev"
