"""Onboarding: the transfer recovers a machine's balance of operations, validates on held-out sub-networks,
resumes an interrupted run, and writes nothing that does not hold."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from machine_keys import AMX_XEON, AVX512_XEON, EPYC, as_env

from easnet_search.arch import Arch
from easnet_search.latency import TableCatalog, machine
from easnet_search.latency import onboard as ob
from easnet_search.latency.folders import shipped_dir
from easnet_search.latency.transfer import GROUPS, Sample, fit_transfer, group_sums
from easnet_search.stereo import format_resolution

RES = ((270, 480), (540, 960))
#: this fake machine's cost of each group of operations relative to the AMX Xeon's
TRUE_FACTORS = np.array([2.6, 2.2, 2.0, 1.9, 1.3, 1.6, 1.2, 1.1])
PLAN = ob.OnboardPlan(
    dtypes=("float32",), resolutions=RES, fit={"270x480": 7, "540x960": 3}, validate={"270x480": 3, "540x960": 2}
)


def sources() -> dict[str, object]:
    entries = TableCatalog(shipped_dirs=[shipped_dir()]).entries()  # the shipped ones, whatever EASNET_TABLES_DIR says
    return ob.source_tables(entries, "openvino", "float32", RES)


def truth(arch: Arch, resolution: tuple[int, int]) -> float:
    """What the fake machine measures: each group at its own factor, 1.3x more at 540x960, plus 4 ms."""
    level = 1.3 if resolution == (540, 960) else 1.0
    return float(level * group_sums(sources()[format_resolution(resolution)], arch) @ TRUE_FACTORS + 4.0)


@pytest.fixture
def fake_machine(monkeypatch):
    """Act as the EPYC; measurements are ``truth``; resizes are not measured (they run OpenVINO)."""
    monkeypatch.setenv(machine.KEY_ENV, as_env(EPYC))
    calls = []

    def compile_exported(net, arch, resolution, variant, warmup, xml=None):
        calls.append((arch.id, resolution, variant))
        return lambda: truth(arch, resolution)

    monkeypatch.setattr(ob, "compile_exported", compile_exported)
    monkeypatch.setattr(ob, "_with_resize", lambda table, net, repetitions: table)
    return calls


def test_the_precisions_follow_the_hardware() -> None:
    def key(d: dict) -> machine.MachineKey:
        return machine.MachineKey.from_json({**d, "backend": "openvino", "backend_version": "x"})

    assert ob.precisions_for(key(EPYC)) == ("float32",)
    assert ob.precisions_for(key(AVX512_XEON)) == ("float32", "int8")  # VNNI: INT8 pays, bf16 is emulated
    assert ob.precisions_for(key(AMX_XEON)) == ("bfloat16", "int8")


def test_the_source_is_the_family_covering_the_resolutions_of_the_same_quantization() -> None:
    found = sources()
    assert set(found) == {"270x480", "540x960"}
    assert {t.name for t in found.values()} == {
        "cpu-xeon-2c-openvino-bf16-270x480",
        "cpu-xeon-2c-openvino-bf16-540x960",
    }
    int8 = ob.source_tables(TableCatalog().entries(), "openvino", "int8", RES)
    assert {t.meta["dtype"] for t in int8.values()} == {"int8"}
    with pytest.raises(ValueError, match="no torch table to transfer from"):
        ob.source_tables(TableCatalog().entries(), "torch", "float32", ((360, 640),))


def test_a_resolution_the_family_lacks_is_interpolated_between_its_neighbours() -> None:
    """The EPYC INT8 family has 270x480 and 540x960 only: its 360x640 source lies between them, op by op."""
    entries = TableCatalog(shipped_dirs=[shipped_dir()]).entries()
    int8 = ob.source_tables(entries, "openvino", "int8", ((270, 480), (360, 640), (540, 960)))
    mid = int8["360x640"]
    assert mid.resolution == (360, 640) and mid.meta["dtype"] == "int8" and len(mid.meta["interpolated_from"]) == 2
    for arch in ob.design_archs(6, 3):
        lo, here, hi = (int8[r].predict_raw(arch) for r in ("270x480", "360x640", "540x960"))
        assert min(lo, hi) < here < max(lo, hi)


def test_the_transfer_recovers_the_group_factors_from_a_few_measurements() -> None:
    samples = [Sample(a, r, truth(a, r)) for r in RES for a in ob.design_archs(8 if r == RES[0] else 3, 5)]
    model = fit_transfer(sources(), samples)
    held = [Sample(a, r, truth(a, r)) for r in RES for a in ob.design_archs(5, 99, presets=("M",))]
    errors = [abs(model.predict(sources()[format_resolution(s.resolution)], s.arch, s.resolution) / s.measured_ms - 1)
              for s in held]  # fmt: skip
    assert max(errors) < 0.03
    adapted = model.adapt(sources()["540x960"], samples)
    arch = Arch.preset("M")
    assert adapted.predict(arch) == pytest.approx(model.predict(sources()["540x960"], arch, (540, 960)))
    assert len(model.factors) == len(GROUPS) and model.loo_mape < 5
    with pytest.raises(ValueError, match="at least 3"):
        fit_transfer(sources(), samples[:2])


def test_onboarding_writes_validated_tables_of_this_machine(tmp_path, fake_machine, monkeypatch) -> None:
    result = ob.onboard(tmp_path, net=object(), plan=PLAN, fronts=False)
    assert result.written and result.validation["within_10pct"] >= ob.BAR
    assert len(fake_machine) == sum(PLAN.fit.values()) + sum(PLAN.validate.values())
    assert all(v == "float32:deformconv" for *_, v in fake_machine)  # the exported float IR
    names = sorted(p.stem for p in tmp_path.glob("*.json"))
    assert names == result.tables == [
        "cpu-amd-epyc-avx2-2c-openvino-fp32-270x480", "cpu-amd-epyc-avx2-2c-openvino-fp32-540x960",
    ]  # fmt: skip
    monkeypatch.setenv("EASNET_TABLES_DIR", str(tmp_path))
    catalog = TableCatalog()
    family = catalog.resolve_family()
    assert family.name == "cpu-amd-epyc-avx2-2c-openvino-fp32"  # this machine's default now
    table = family.top.table
    assert machine.latency_source(table.meta) == "onboarded" and table.meta["dtype"] == "float32"
    assert table.validation["n"] == 2 and table.meta["onboarding"]["source"] == "cpu-xeon-2c-openvino-bf16-540x960"
    arch = Arch.preset("S")
    assert table.predict(arch) == pytest.approx(truth(arch, (540, 960)), rel=0.05)
    assert "keep" not in table.meta["backend_options"]


def test_an_interrupted_onboarding_resumes_where_it_stopped(tmp_path, fake_machine, monkeypatch) -> None:
    """Killed in its third round: the two rounds on disk are kept, the rest is timed on the next run."""
    real = ob.compile_exported
    timed = {"n": 0}
    jobs = sum(PLAN.fit.values()) + sum(PLAN.validate.values())

    class Interrupted(Exception):
        pass

    def dies_in_round_three(*args, **kwargs):
        run = real(*args, **kwargs)

        def timed_run() -> float:
            timed["n"] += 1
            if timed["n"] > 2 * jobs + 3:
                raise Interrupted
            return run()

        return timed_run

    monkeypatch.setattr(ob, "compile_exported", dies_in_round_three)
    with pytest.raises(Interrupted):
        ob.onboard(tmp_path, net=object(), plan=PLAN, fronts=False)
    state = json.loads((tmp_path / ob.STATE_FILE).read_text())
    assert len(state["measured"]) == jobs and not list(tmp_path.glob("*.json"))
    assert {len(m["times"]) for m in state["measured"].values()} == {2}  # whole rounds only
    monkeypatch.setattr(ob, "compile_exported", real)
    timed["n"] = 0
    result = ob.onboard(tmp_path, net=object(), plan=PLAN, fronts=False)
    assert result.written and result.resumed == jobs
    state = json.loads((tmp_path / ob.STATE_FILE).read_text())
    assert {len(m["times"]) for m in state["measured"].values()} == {PLAN.repetitions}  # none timed twice
    other = ob.OnboardPlan(dtypes=("float32",), resolutions=RES, fit={"270x480": 7, "540x960": 3}, seed=1)
    assert ob.OnboardState(tmp_path, machine.this_machine("openvino"), other).measured == {}  # another plan


def test_a_machine_too_noisy_to_validate_writes_no_table(tmp_path, fake_machine, monkeypatch) -> None:
    """One run each (nothing to take the median of) on a machine that moves 0.5-1.6x from run to run."""
    rng = np.random.default_rng(0)
    monkeypatch.setattr(
        ob, "compile_exported", lambda net, arch, res, variant, warmup, xml=None: lambda: truth(arch, res) * rng.uniform(0.5, 1.6)
    )  # fmt: skip
    with pytest.raises(ob.OnboardingFailed, match="within") as info:
        ob.onboard(tmp_path, net=object(), plan=replace(PLAN, repetitions=1), fronts=False)
    assert not info.value.result.written
    assert not list(tmp_path.glob("*.json")) and len(list((tmp_path / "rejected").glob("*.json"))) == 2


def test_a_slow_spell_is_spread_over_every_sub_network_by_the_rounds(tmp_path, fake_machine, monkeypatch) -> None:
    """The machine runs 1.6x slower for a whole round (a spell of tens of seconds, as on the EPYC VM): timed
    one after another, the sub-networks met in that spell would be 1.6x off; timed in rounds, each has one slow
    run of five, the medians hold, the tables are written, and the drift between rounds is reported."""
    jobs = sum(PLAN.fit.values()) + sum(PLAN.validate.values())
    clock = {"n": 0}

    def compile_exported(net, arch, res, variant, warmup, xml=None):
        def run() -> float:
            clock["n"] += 1
            spell = 2 * jobs < clock["n"] <= 3 * jobs  # the third round
            return truth(arch, res) * (1.6 if spell else 1.0)

        return run

    monkeypatch.setattr(ob, "compile_exported", compile_exported)
    result = ob.onboard(tmp_path, net=object(), plan=PLAN, fronts=False)
    assert result.written and result.validation["within_10pct"] == 1.0
    assert result.drift_pct == pytest.approx(60.0)
    table = ob.LatencyTable.load(next(tmp_path.glob("*540x960.json")))
    assert "interleaved rounds" in table.validation["method"]


def test_the_level_of_each_round_is_common_to_every_sub_network(tmp_path) -> None:
    """A round 1.5x slow for all (a spell of the VM) reads as that round's level; each sample is divided by it."""
    key = machine.MachineKey.from_json({**EPYC, "backend": "openvino", "backend_version": "x"})
    state = ob.OnboardState(tmp_path, key, PLAN)
    state.measured = {"a": {"times": [1.0, 1.5, 1.0]}, "b": {"times": [2.0, 3.0, 2.0]}, "c": {"times": [4.0, 6.1, 4.0]}}
    assert ob.round_levels(state) == pytest.approx([1.0, 1.5, 1.0])
