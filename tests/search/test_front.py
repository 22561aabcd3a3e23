"""The stored Pareto front: built once, answered by bisection, invalidated by new entries or a new predictor."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from search_fakes import linear_predictor, write_table

from easnet_search.cli import main, search_main
from easnet_search.latency import Calibration, LatencyTable
from easnet_search.search.budget import NoFeasibleArch
from easnet_search.search.evolution import EvolutionConfig
from easnet_search.search.front import Front, build_front, sweep_budgets
from easnet_search.search.front_store import FrontIndex, save_front, stored_front

QUICK = EvolutionConfig(population=24, generations=4)


@pytest.fixture(scope="module")
def predictor():  # type: ignore[no-untyped-def]
    return linear_predictor()


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> LatencyTable:
    return LatencyTable.load(write_table(tmp_path_factory.mktemp("t"), "fake-cpu-96x192", (96, 192)))


@pytest.fixture(scope="module")
def front(table, predictor) -> Front:  # type: ignore[no-untyped-def]
    return build_front(table, predictor, budgets=6, config=QUICK)


def _brute_force(front: Front, table: LatencyTable, budget: float):  # type: ignore[no-untyped-def]
    fits = [p for p in front.points if table.predict(p.arch) <= budget * (1 + 1e-9)]
    return min(fits, key=lambda p: p.predicted_epe) if fits else None


def test_the_front_is_non_dominated_and_starts_at_the_fastest(front: Front, table: LatencyTable) -> None:
    raws = [p.raw_ms for p in front.points]
    epes = [p.predicted_epe for p in front.points]
    assert raws == sorted(raws) and all(b < a for a, b in zip(epes, epes[1:]))
    assert front.points[0].arch == table.fastest()[0]
    assert len(front.points) > 5


def test_lookup_equals_a_brute_force_scan_of_the_stored_front(front: Front, table: LatencyTable) -> None:
    lo, hi = table.fastest()[1], table.slowest()[1]
    for budget in np.linspace(lo, hi * 1.1, 60):
        expected = _brute_force(front, table, float(budget))
        got = front.lookup(table, float(budget))
        assert expected is not None and got.arch == expected.arch and got.predicted_latency_ms <= budget * (1 + 1e-9)
    with pytest.raises(NoFeasibleArch):
        front.lookup(table, lo * 0.99)


def test_a_recalibrated_table_keeps_its_front_and_its_budgets_hold(
    front: Front, table: LatencyTable, predictor
) -> None:  # type: ignore[no-untyped-def]
    slower = table.with_calibration(Calibration(1.7, 3.0, 3))
    assert front.matches(slower, predictor)
    for budget in sweep_budgets(slower, 10):
        got = front.lookup(slower, budget)
        assert got.predicted_latency_ms <= budget and got.arch == _brute_force(front, slower, budget).arch


def test_a_stored_front_is_found_only_for_its_entries_and_predictor(
    front: Front,
    table: LatencyTable,
    predictor,
    tmp_path: Path,  # type: ignore[no-untyped-def]
) -> None:
    save_front(front, tmp_path)
    assert stored_front(table, predictor, [tmp_path]) == front
    entries = {k: dict(v) for k, v in table.entries.items()}
    key = next(iter(entries))
    entries[key]["median_ms"] *= 2
    changed = LatencyTable(table.meta, entries, table.calibration, table.validation, table.name)
    assert stored_front(changed, predictor, [tmp_path]) is None
    assert stored_front(table, linear_predictor(seed=1), [tmp_path]) is None


def test_a_damaged_front_file_is_ignored(front: Front, table: LatencyTable, predictor, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = save_front(front, tmp_path)
    path.write_text(path.read_text()[:100])
    assert FrontIndex(predictor, [tmp_path]).get(table) is None


def test_the_index_says_which_fronts_are_in_memory(
    front: Front, table: LatencyTable, predictor, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    save_front(front, tmp_path)
    index = FrontIndex(predictor, [tmp_path])
    assert not index.loaded(table)  # stored, not read yet: a get would read the file
    assert index.get(table) == front and index.loaded(table)
    entries = {k: dict(v) for k, v in table.entries.items()}
    entries[next(iter(entries))]["median_ms"] *= 2
    changed = LatencyTable(table.meta, entries, table.calibration, table.validation, table.name)
    assert not index.loaded(changed)  # another content is another front


def test_a_front_file_round_trips(front: Front, tmp_path: Path) -> None:
    path = save_front(front, tmp_path)
    assert Front.from_json(json.loads(path.read_text())) == front
    with pytest.raises(ValueError, match="not a Pareto front"):
        Front.from_json({"format": "other"})


def test_easnet_front_then_easnet_search_answers_by_lookup(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    predictor,
    capsys,  # type: ignore[no-untyped-def]
) -> None:
    table_path = write_table(tmp_path, "fake-cpu-96x192", (96, 192))
    monkeypatch.setenv("EASNET_FRONTS_DIR", str(tmp_path / "fronts"))
    monkeypatch.setattr("easnet_search.search.predictor.AccuracyPredictor.default", classmethod(lambda cls: predictor))
    # the command, not the method (the union's NSGA-II half is tested below): the quickest front
    argv = ["front", "--device", str(table_path), "--method", "evolution-sweep", "--budgets", "2", "--json"]
    assert main(argv) == 0
    built = json.loads(capsys.readouterr().out)
    assert Path(built["path"]).is_file() and built["points"] > 1
    table = LatencyTable.load(table_path)
    budget = table.slowest()[1] * 0.6
    assert search_main(["--budget", f"{budget}ms", "--device", str(table_path)]) == 0
    assert "looked up on the stored Pareto front" in capsys.readouterr().out
    assert search_main(["--budget", f"{budget}ms", "--device", str(table_path), "--refine"]) == 0
    assert "sub-networks scored" in capsys.readouterr().out


def test_nsga2_builds_a_valid_front_from_the_fastest(table: LatencyTable, predictor, front: Front) -> None:  # type: ignore[no-untyped-def]
    from easnet_search.search.front import build_front_nsga2

    other = build_front_nsga2(table, predictor, population=40, generations=15)
    assert other.method == "nsga2" and other.points[0].arch == table.fastest()[0] and len(other.points) > 5
    budget = (table.fastest()[1] + table.slowest()[1]) / 2
    assert other.lookup(table, budget).predicted_latency_ms <= budget * (1 + 1e-9)


def test_a_table_scaled_by_a_level_is_answered_by_its_stored_front(
    front: Front, table: LatencyTable, predictor, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    """``easnet-search --adjust-to-machine`` scales the calibration, not the entries: the stored front is found and
    answers each budget with the brute-force best of its points under the scaled predictions."""
    from easnet_search.search.find import lookup_subnet

    monkeypatch.setenv("EASNET_FRONTS_DIR", str(tmp_path / "fronts"))
    save_front(front)
    adjusted = table.scaled(1.7)
    for budget in np.linspace(adjusted.fastest()[1], adjusted.slowest()[1], 9):
        got = lookup_subnet(adjusted, float(budget), predictor)
        expected = _brute_force(front, adjusted, float(budget))
        assert got is not None and expected is not None and got.arch == expected.arch
        assert got.predicted_latency_ms == pytest.approx(1.7 * table.predict(got.arch))
        assert got.predicted_latency_ms <= budget * (1 + 1e-9)


def test_the_union_front_is_never_worse_than_the_sweeps_it_pools(table: LatencyTable, predictor) -> None:  # type: ignore[no-untyped-def]
    from easnet_search.search.front import build_front_union

    union = build_front_union(table, predictor, budgets=3, seeds=2, config=QUICK, nsga2=False)
    parts = [build_front(table, predictor, budgets=3, seed=s, config=QUICK) for s in (0, 1)]
    assert union.method == "union" and union.points[0].arch == table.fastest()[0]
    for budget in np.linspace(table.fastest()[1], table.slowest()[1], 25):
        best = union.lookup(table, float(budget)).predicted_epe
        assert all(best <= part.lookup(table, float(budget)).predicted_epe + 1e-12 for part in parts)
    with pytest.raises(ValueError, match="budgets >= 1"):
        build_front_union(table, predictor, budgets=0)


def test_best_subnet_is_the_one_front_else_search_rule(front: Front, table: LatencyTable, predictor, tmp_path):  # type: ignore[no-untyped-def]
    """The CLI's and the service's answer: the stored front's when there is one and nothing rules it out; the
    per-budget search (with its result) for a seed, a refinement floor, ``refine`` or no stored front."""
    from easnet_search.search.find import best_subnet

    save_front(front, tmp_path)
    index = FrontIndex(predictor, [tmp_path])
    budget = float(np.mean([front.points[0].raw_ms, front.points[-1].raw_ms]))
    looked, none = best_subnet(table, budget, predictor, fronts=index)
    assert none is None and looked.arch == front.lookup(table, budget).arch
    for options in ({"seed": 1}, {"min_refinement": 2}, {"refine": True}):
        choice, result = best_subnet(table, budget, predictor, fronts=index, **options)
        assert result is not None and choice.predicted_latency_ms <= budget, options
    assert best_subnet(table, budget, predictor, min_refinement=2, fronts=index)[0].arch.r == 2
    searched = best_subnet(table, budget, predictor, fronts=FrontIndex(predictor, [tmp_path / "empty"]))
    assert searched[1] is not None
