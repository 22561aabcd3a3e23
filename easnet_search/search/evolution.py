"""Evolutionary search (as in once-for-all) and random search for the most accurate sub-network within a budget.

Latency is a hard constraint (predicted latency <= budget) and the accuracy predictor's EPE the objective.
Architectures are handled as gene rows (``easnet_search.search.encoding``); latency and predicted EPE are cached
per canonical architecture, and a whole generation is scored by the accuracy model in one batch.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from easnet_search.arch import Arch
from easnet_search.search.budget import NoFeasibleArch, check_budget
from easnet_search.search.encoding import GENE_SIZES, NUM_GENES, genes, random_genes
from easnet_search.search.scoring import (
    AccuracyModel,
    Evaluator,
    LatencyModel,
    SearchResult,
    latency_name,
    table_fastest,
)

log = logging.getLogger(__name__)


def _positive_int(name: str, value: object, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"EvolutionConfig.{name} must be an int >= {minimum}, got {value!r}")


def _fraction(name: str, value: object, low_open: bool) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or not ((0 < value <= 1) if low_open else (0 <= value <= 1)):  # type: ignore[operator]
        interval = "(0, 1]" if low_open else "[0, 1]"
        raise ValueError(f"EvolutionConfig.{name} must be a number in {interval}, got {value!r}")


@dataclass(frozen=True)
class EvolutionConfig:
    """Settings of the evolutionary search (the defaults follow once-for-all, with fewer generations)."""

    #: architectures per generation
    population: int = 100
    #: rounds of selection and reproduction after the initial population
    generations: int = 30
    #: fraction of the population kept as parents each generation (at least one)
    parent_ratio: float = 0.25
    #: fraction of the population made by mutation; the rest of the children come from crossover
    mutation_ratio: float = 0.5
    #: probability that mutation resamples each of the 38 genes
    mutate_prob: float = 0.1
    #: random architectures drawn at most to find a feasible initial population
    max_init_tries: int = 2000
    #: attempts at most per child to get a feasible architecture not evaluated before
    max_child_tries: int = 30
    #: an attempt over the budget is repaired by shrinking (one choice index down: kernel, expand or depth) up to
    #: this many randomly picked genes the mutation left alone, so that a mutation which adds cost in one place
    #: can pay for it elsewhere (e.g. one more scale); 0 gives plain once-for-all resampling
    repair_steps: int = 12

    def __post_init__(self) -> None:
        _positive_int("population", self.population, 2)
        _positive_int("generations", self.generations, 0)
        _fraction("parent_ratio", self.parent_ratio, low_open=True)
        _fraction("mutation_ratio", self.mutation_ratio, low_open=False)
        _fraction("mutate_prob", self.mutate_prob, low_open=True)
        _positive_int("max_init_tries", self.max_init_tries, 1)
        _positive_int("max_child_tries", self.max_child_tries, 1)
        _positive_int("repair_steps", self.repair_steps, 0)
        if self.parent_ratio >= 1:
            raise ValueError(
                f"EvolutionConfig.parent_ratio must leave room for children (< 1), got {self.parent_ratio}"
            )

    @property
    def num_parents(self) -> int:
        """Parents kept per generation."""
        return max(1, int(round(self.parent_ratio * self.population)))

    @property
    def num_mutations(self) -> int:
        """Children made by mutation per generation."""
        return min(self.population - self.num_parents, int(round(self.mutation_ratio * self.population)))


#: the settings a search uses when none are given
DEFAULT_CONFIG = EvolutionConfig()


def _check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _initial_population(
    ev: Evaluator,
    budget_ms: float,
    config: EvolutionConfig,
    rng: np.random.Generator,
    fastest: tuple[Arch, float] | None,
) -> list[tuple[bytes, np.ndarray]]:
    """Distinct feasible architectures: random ones (at most ``max_init_tries``), topped up by mutation."""
    population: dict[bytes, np.ndarray] = {}
    tries = 0
    while len(population) < config.population and tries < config.max_init_tries:
        rows = random_genes(min(max(config.population, 256), config.max_init_tries - tries), rng)
        keys, canon = ev.keys(rows)
        for i, key in enumerate(keys):
            tries += 1
            if key not in population and ev.latency(key, canon[i]) <= budget_ms:
                population[key] = rows[i]
                if len(population) == config.population:
                    break
    if fastest is not None and len(population) < config.population:
        row = genes(fastest[0])
        key, ms = ev.latency_of_row(row)
        if ms <= budget_ms:
            population.setdefault(key, row)
    if not population:
        raise NoFeasibleArch(
            budget_ms, fastest[1] if fastest is not None else ev.min_latency, latency_name(ev.latency_model)
        )
    if len(population) < config.population:
        log.debug("%d random feasible archs in %d tries; topping up by mutation", len(population), tries)
        seeds = list(population.values())
        mutants = _mutants(ev, seeds, config.population - len(population), budget_ms, config, rng, population)
        population.update(mutants)
    return list(population.items())


def _first_feasible_children(
    ev: Evaluator,
    tries: np.ndarray,
    mask: np.ndarray | None,
    budget_ms: float,
    config: EvolutionConfig,
    rng: np.random.Generator,
    taken: dict[bytes, np.ndarray],
) -> dict[bytes, np.ndarray]:
    """For each child's ``tries`` ``[t, genes]``, the first new feasible one (``mask``: the genes it changed)."""
    children: dict[bytes, np.ndarray] = {}
    for c in range(len(tries)):
        changed = None if mask is None else mask[c]
        got = ev.first_new_feasible(tries[c], budget_ms, (taken, children), changed, config.repair_steps, rng)
        if got is not None:
            children[got[0]] = got[1]
    return children


def _mutants(
    ev: Evaluator,
    parents: Sequence[np.ndarray],
    n: int,
    budget_ms: float,
    config: EvolutionConfig,
    rng: np.random.Generator,
    taken: dict[bytes, np.ndarray],
) -> dict[bytes, np.ndarray]:
    """Up to ``n`` feasible new mutants of random parents: each gene resampled with ``mutate_prob``, retried at
    most ``max_child_tries`` times per child."""
    t = config.max_child_tries
    which = rng.integers(len(parents), size=n)
    base = np.stack(parents)[which][:, None, :]  # [n, 1, 38]
    mask = rng.random((n, t, NUM_GENES)) < config.mutate_prob
    fresh = rng.integers(0, GENE_SIZES, size=(n, t, NUM_GENES))
    tries = np.where(mask, fresh, base)  # [n, t, 38]
    return _first_feasible_children(ev, tries, mask, budget_ms, config, rng, taken)


def _crossovers(
    ev: Evaluator,
    parents: Sequence[np.ndarray],
    n: int,
    budget_ms: float,
    config: EvolutionConfig,
    rng: np.random.Generator,
    taken: dict[bytes, np.ndarray],
) -> dict[bytes, np.ndarray]:
    """Up to ``n`` feasible new gene-wise mixes of two random distinct parents (``max_child_tries`` per child)."""
    t = config.max_child_tries
    stack = np.stack(parents)
    if len(parents) >= 2:
        first = rng.integers(len(parents), size=(n, t))
        # a second parent different from the first: shift by 1 .. P-1
        second = (first + rng.integers(1, len(parents), size=(n, t))) % len(parents)
    else:
        first = second = np.zeros((n, t), dtype=np.int64)
    pick = rng.random((n, t, NUM_GENES)) < 0.5
    tries = np.where(pick, stack[first], stack[second])  # [n, t, 38]
    return _first_feasible_children(ev, tries, None, budget_ms, config, rng, taken)


def evolutionary_search(
    latency: LatencyModel,
    accuracy: AccuracyModel,
    budget_ms: float,
    config: EvolutionConfig | None = None,
    rng: np.random.Generator | None = None,
) -> SearchResult:
    """The lowest predicted EPE with predicted latency <= ``budget_ms``, by evolution; deterministic per ``rng``.

    Raises ``NoFeasibleArch`` (with the fastest latency) when nothing fits; with ``latency.fastest()`` available
    that is decided before any search.
    """
    config = config if config is not None else DEFAULT_CONFIG
    if not isinstance(config, EvolutionConfig):
        raise ValueError(f"config must be an EvolutionConfig, got {type(config).__name__}")
    rng = _check_rng(rng if rng is not None else np.random.default_rng(0))
    fastest = table_fastest(latency)
    budget_ms = check_budget(budget_ms, None if fastest is None else fastest[1], latency_name(latency))
    ev = Evaluator(latency, accuracy)
    population = _initial_population(ev, budget_ms, config, rng, fastest)
    history: list[float] = []
    for generation in range(config.generations + 1):
        keys = [k for k, _ in population]
        scores = ev.score(keys)
        order = np.argsort(scores, kind="stable")
        history.append(float(scores[order[0]]))
        if generation == config.generations:
            break
        parents = [population[i] for i in order[: config.num_parents]]
        parent_rows = [row for _, row in parents]
        children = _mutants(ev, parent_rows, config.num_mutations, budget_ms, config, rng, {})
        n_cross = config.population - config.num_parents - config.num_mutations
        children.update(_crossovers(ev, parent_rows, n_cross, budget_ms, config, rng, children))
        log.debug("generation %d: best EPE %.4f, %d new children", generation, history[-1], len(children))
        if not children:  # nothing new and feasible is reachable from the parents: converged
            break
        population = parents + list(children.items())
    return ev.result(budget_ms, history, "evolution")


def random_search(
    latency: LatencyModel,
    accuracy: AccuracyModel,
    budget_ms: float,
    n_evaluations: int,
    rng: np.random.Generator | None = None,
    max_tries: int | None = None,
) -> SearchResult:
    """Score ``n_evaluations`` distinct random feasible architectures, keep the best (the evolution baseline).

    At most ``max_tries`` random draws (default ``50 * n_evaluations``); if none fits, the result is
    ``latency.fastest()`` when the model has it and it fits, else ``NoFeasibleArch``.
    """
    _positive_int("n_evaluations", n_evaluations, 1)
    rng = _check_rng(rng if rng is not None else np.random.default_rng(0))
    max_tries = 50 * int(n_evaluations) if max_tries is None else max_tries
    _positive_int("max_tries", max_tries, 1)
    fastest = table_fastest(latency)
    budget_ms = check_budget(budget_ms, None if fastest is None else fastest[1], latency_name(latency))
    ev = Evaluator(latency, accuracy)
    history: list[float] = []
    tries = 0
    while len(ev.epe) < n_evaluations and tries < max_tries:
        rows = random_genes(min(256, max_tries - tries), rng)
        keys, canon = ev.keys(rows)
        pending: dict[bytes, None] = {}
        for i, key in enumerate(keys):
            if len(ev.epe) + len(pending) >= n_evaluations:
                break
            tries += 1
            if key not in ev.epe and key not in pending and ev.latency(key, canon[i]) <= budget_ms:
                pending[key] = None
        if pending:
            ev.score(list(pending))
            history.append(min(ev.epe.values()))
    if not ev.epe and fastest is not None:
        # no random draw fits (a budget close to the fastest latency): the fastest arch is the one answer known
        key, _ms = ev.latency_of_row(genes(fastest[0]))
        history.append(float(ev.score([key])[0]))
    if not ev.epe:
        raise NoFeasibleArch(budget_ms, ev.min_latency, latency_name(latency))
    return ev.result(budget_ms, history, "random")
