"""Evolutionary and random search on a fake latency / accuracy problem."""

from __future__ import annotations

import numpy as np
import pytest
from search_fakes import FakeAccuracy, FakeTable, PlainLatency, fake_latency_ms, synthetic_epe

from easnet_search import Arch
from easnet_search.search.budget import NoFeasibleArch
from easnet_search.search.evolution import EvolutionConfig, evolutionary_search, random_search
from easnet_search.search.scoring import Candidate, pareto_front

SMALL = EvolutionConfig(population=30, generations=8)


def _run(budget: float, seed: int = 0, config: EvolutionConfig = SMALL):
    return evolutionary_search(FakeTable(), FakeAccuracy(), budget, config, np.random.default_rng(seed))


def test_same_seed_same_result() -> None:
    """The search is a function of its seed."""
    a, b = _run(6.0, seed=3), _run(6.0, seed=3)
    assert a == b
    c = _run(6.0, seed=4)
    assert c.pareto != a.pareto


@pytest.mark.parametrize("budget", [2.0, 4.0, 8.0, 30.0])
def test_budget_is_respected(budget: float) -> None:
    """Everything returned fits the budget, and the latencies are the model's."""
    result = _run(budget)
    assert result.best.predicted_latency_ms <= budget
    assert result.best.predicted_latency_ms == pytest.approx(fake_latency_ms(result.best.arch))
    assert result.best.predicted_epe == pytest.approx(synthetic_epe(result.best.arch))
    assert all(c.predicted_latency_ms <= budget for c in result.pareto)
    assert result.best in result.pareto
    assert result.budget_ms == budget and result.method == "evolution"
    assert result.history == tuple(sorted(result.history, reverse=True))  # the best never gets worse
    assert result.best.predicted_epe == result.history[-1]


def test_pareto_front_is_non_dominated_and_sorted() -> None:
    """No Pareto point is dominated by another, and the front is ordered by latency with falling EPE."""
    front = _run(10.0).pareto
    lat = [c.predicted_latency_ms for c in front]
    epe = [c.predicted_epe for c in front]
    assert lat == sorted(lat) and epe == sorted(epe, reverse=True) and len(set(epe)) == len(epe)
    a, s = Arch.preset("L"), Arch.preset("S")
    pts = [Candidate(s, 3.0, 1.0), Candidate(a, 2.0, 2.0), Candidate(a, 2.5, 3.0), Candidate(s, 3.0, 1.5)]
    assert pareto_front(pts) == (pts[0], pts[1])


def test_accuracy_is_scored_in_batches_and_counted() -> None:
    """Each generation is one predictor call; ``evaluations`` counts distinct archs scored."""
    acc = FakeAccuracy()
    result = evolutionary_search(FakeTable(), acc, 8.0, SMALL, np.random.default_rng(0))
    assert acc.batches <= SMALL.generations + 1
    assert acc.scored == result.evaluations
    assert SMALL.population < result.evaluations <= SMALL.population * (SMALL.generations + 1)


def test_evolution_beats_random_with_equal_evaluations() -> None:
    """Over several budgets and seeds, evolution finds a lower EPE than random search scoring as many archs."""
    wins = ties = 0
    for budget in (3.0, 5.0, 8.0):
        for seed in (0, 1):
            evo = _run(budget, seed, EvolutionConfig(population=40, generations=12))
            rnd = random_search(FakeTable(), FakeAccuracy(), budget, evo.evaluations, np.random.default_rng(seed))
            assert rnd.evaluations == evo.evaluations and rnd.method == "random"
            assert rnd.best.predicted_latency_ms <= budget
            wins += evo.best.predicted_epe < rnd.best.predicted_epe
            ties += evo.best.predicted_epe == rnd.best.predicted_epe
    assert wins + ties == 6 and wins >= 5


def test_infeasible_budget_is_decided_up_front() -> None:
    """Below the table's fastest latency: NoFeasibleArch carrying it, without searching."""
    table = FakeTable()
    fastest_ms = table.fastest()[1]
    table.calls = 0
    acc = FakeAccuracy()
    with pytest.raises(NoFeasibleArch, match="fastest predicted latency") as info:
        evolutionary_search(table, acc, fastest_ms * 0.9, SMALL, np.random.default_rng(0))
    assert info.value.fastest_ms == pytest.approx(fastest_ms)
    assert isinstance(info.value, ValueError)
    assert table.calls == 1 and acc.scored == 0
    with pytest.raises(NoFeasibleArch):
        random_search(table, acc, fastest_ms * 0.9, 10, np.random.default_rng(0))


def test_infeasible_without_fastest_reports_the_minimum_seen() -> None:
    """A latency model without ``fastest``: the error carries the lowest latency met in the bounded tries."""
    cfg = EvolutionConfig(population=10, generations=2, max_init_tries=200)
    with pytest.raises(NoFeasibleArch) as info:
        evolutionary_search(PlainLatency(), FakeAccuracy(), 0.5, cfg, np.random.default_rng(0))
    assert info.value.fastest_ms >= fake_latency_ms(Arch.uniform(3, 2, 2, 2)) > 0.5


def test_tight_budget_finds_the_fastest_arch() -> None:
    """A budget just above the fastest latency: random draws rarely fit, the fastest arch seeds the search."""
    table = FakeTable()
    arch, ms = table.fastest()
    result = evolutionary_search(table, FakeAccuracy(), ms * 1.01, SMALL, np.random.default_rng(0))
    assert result.best.arch == arch and result.evaluations == 1
    rnd = random_search(table, FakeAccuracy(), ms * 1.01, 20, np.random.default_rng(0), max_tries=100)
    assert rnd.best.arch == arch


def test_budget_and_rng_are_checked() -> None:
    """Non-positive or non-finite budgets and a non-Generator rng are ValueErrors."""
    for bad in (0, -1.0, float("nan"), float("inf"), "10"):
        with pytest.raises(ValueError, match="budget_ms"):
            evolutionary_search(FakeTable(), FakeAccuracy(), bad, SMALL, np.random.default_rng(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="Generator"):
        evolutionary_search(FakeTable(), FakeAccuracy(), 5.0, SMALL, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_evaluations"):
        random_search(FakeTable(), FakeAccuracy(), 5.0, 0, np.random.default_rng(0))


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("population", 1),
        ("population", 10.0),
        ("generations", -1),
        ("parent_ratio", 0.0),
        ("parent_ratio", 1.0),
        ("mutation_ratio", 1.5),
        ("mutate_prob", 0.0),
        ("mutate_prob", float("nan")),
        ("max_init_tries", 0),
        ("max_child_tries", True),
    ],
)
def test_config_is_validated(field: str, value: object) -> None:
    """Out-of-range settings name the field."""
    with pytest.raises(ValueError, match=field):
        EvolutionConfig(**{field: value})  # type: ignore[arg-type]


def test_repair_shrinks_until_feasible() -> None:
    """Repair lowers unfrozen kernel / expand / depth choices of run blocks and the refinement depth, never S or
    frozen genes, until it fits."""
    from easnet_search.search.encoding import genes
    from easnet_search.search.scoring import Evaluator as _Evaluator
    from easnet_search.search.scoring import _shrinkable

    big = genes(Arch.uniform(7, 8, 4, 3))
    frozen = np.zeros_like(big, dtype=bool)
    frozen[:4] = True  # the kernels of unit 0
    options = _shrinkable(big.tolist(), frozen.tolist())
    assert 36 not in options and 37 in options and not set(range(4)) & set(options)
    assert all(g < 12 or 16 <= g < 28 or 32 <= g < 35 or g == 37 for g in options)  # units 0-2 of S=3, and r
    ev = _Evaluator(FakeTable(), FakeAccuracy())
    budget = 0.8 * fake_latency_ms(Arch.uniform(7, 8, 4, 3))
    key, row = ev.repair(big, frozen, budget, 40, np.random.default_rng(0))
    assert ev.latency_ms[key] <= budget
    assert (row <= big).all() and row[36] == big[36] and (row[:4] == big[:4]).all()
    assert ev.repair(big, frozen, 0.01, 5, np.random.default_rng(0)) is None


def test_config_defaults() -> None:
    """The once-for-all defaults, and the derived counts."""
    cfg = EvolutionConfig()
    assert (cfg.population, cfg.generations, cfg.parent_ratio, cfg.mutation_ratio, cfg.mutate_prob) == (
        100,
        30,
        0.25,
        0.5,
        0.1,
    )
    assert (cfg.num_parents, cfg.num_mutations) == (25, 50)


def test_bad_model_outputs_are_reported() -> None:
    """An accuracy model returning the wrong shape, or a latency model returning nan, is a ValueError."""

    class Short:
        def predict(self, archs):  # noqa: ANN001, ANN202
            return np.zeros(max(0, len(archs) - 1))

    with pytest.raises(ValueError, match="finite EPEs"):
        evolutionary_search(FakeTable(), Short(), 5.0, SMALL, np.random.default_rng(0))
    with pytest.raises(ValueError, match="latency model returned nan"):
        evolutionary_search(lambda a: float("nan"), FakeAccuracy(), 5.0, SMALL, np.random.default_rng(0))
