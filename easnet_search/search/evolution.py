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
from typing import Protocol, runtime_checkable

import numpy as np

from easnet_search.arch import BLOCKS_PER_UNIT, DEPTH_CHOICES, SCALE_CHOICES, Arch
from easnet_search.search.encoding import (
    _D0,
    _E0,
    _K0,
    _S0,
    GENE_SIZES,
    NUM_GENES,
    _canonical,
    arch_from_genes,
    genes,
    random_genes,
)

log = logging.getLogger(__name__)


@runtime_checkable
class LatencyModel(Protocol):
    """Predicted latency (ms) of a sub-network; may also offer ``fastest() -> (Arch, ms)``."""

    def __call__(self, arch: Arch) -> float:
        """Predicted latency of ``arch`` in milliseconds."""
        ...


@runtime_checkable
class AccuracyModel(Protocol):
    """Predicted error of sub-networks: EPE in px, lower is better."""

    def predict(self, archs: Sequence[Arch]) -> np.ndarray:
        """``[N]`` predicted EPE of ``archs``."""
        ...


class NoFeasibleArch(ValueError):
    """No sub-network meets the latency budget; ``fastest_ms`` is the lowest predicted latency known."""

    def __init__(self, budget_ms: float, fastest_ms: float, device: str | None = None) -> None:
        self.budget_ms = float(budget_ms)
        self.fastest_ms = float(fastest_ms)
        self.device = device
        where = f" on {device}" if device else ""
        super().__init__(
            f"no sub-network fits a latency budget of {budget_ms:g} ms{where}: the fastest predicted latency"
            f"{where} is {fastest_ms:.3f} ms"
        )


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
    #: probability that mutation resamples each of the 37 genes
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


@dataclass(frozen=True)
class Candidate:
    """One evaluated sub-network (canonical) with its predicted EPE (px) and latency (ms)."""

    arch: Arch
    predicted_epe: float
    predicted_latency_ms: float


@dataclass(frozen=True)
class SearchResult:
    """Outcome of a search: the best candidate within the budget, the Pareto front of everything evaluated."""

    best: Candidate
    #: non-dominated in (latency, EPE) among all evaluated architectures, sorted by latency
    pareto: tuple[Candidate, ...]
    #: architectures scored by the accuracy model
    evaluations: int
    budget_ms: float
    #: best predicted EPE after the initial population and after each generation (evolution), or after each batch
    history: tuple[float, ...] = ()
    method: str = "evolution"


def check_budget(budget_ms: float) -> float:
    """``budget_ms`` as a float, or ``ValueError`` unless it is a finite number > 0."""
    if isinstance(budget_ms, bool) or not isinstance(budget_ms, (int, float, np.floating, np.integer)):
        raise ValueError(f"budget_ms must be a number of milliseconds, got {budget_ms!r}")
    if not math.isfinite(budget_ms) or budget_ms <= 0:
        raise ValueError(f"budget_ms must be a finite number > 0, got {budget_ms!r}")
    return float(budget_ms)


def _fastest(latency: LatencyModel) -> tuple[Arch, float] | None:
    """``latency.fastest()`` if the model has it."""
    fastest = getattr(latency, "fastest", None)
    if not callable(fastest):
        return None
    arch, ms = fastest()
    return arch, float(ms)


class _Evaluator:
    """Latency and predicted EPE per canonical architecture (keyed by its canonical gene bytes), computed once."""

    def __init__(self, latency: LatencyModel, accuracy: AccuracyModel) -> None:
        self.latency_model = latency
        self.accuracy = accuracy
        self.predict_genes = getattr(accuracy, "predict_genes", None)
        self.latency_ms: dict[bytes, float] = {}
        self.rows: dict[bytes, np.ndarray] = {}
        self.archs: dict[bytes, Arch] = {}
        self.epe: dict[bytes, float] = {}
        self.min_latency = math.inf

    @staticmethod
    def keys(rows: np.ndarray) -> tuple[list[bytes], np.ndarray]:
        """Canonical keys and canonical rows of gene rows ``[N, 37]`` (valid by construction)."""
        canon = _canonical(rows)
        return [r.tobytes() for r in canon], canon

    def latency(self, key: bytes, canon: np.ndarray) -> float:
        """Predicted latency of the canonical row ``canon`` (cached under ``key``)."""
        ms = self.latency_ms.get(key)
        if ms is None:
            arch = arch_from_genes(canon, validate=False)
            ms = float(self.latency_model(arch))
            if not math.isfinite(ms):
                raise ValueError(f"the latency model returned {ms} for {arch.summary()}")
            self.latency_ms[key] = ms
            self.rows[key] = canon
            self.archs[key] = arch
            self.min_latency = min(self.min_latency, ms)
        return ms

    def latency_of_row(self, row: np.ndarray) -> tuple[bytes, float]:
        """(key, latency) of one gene row."""
        keys, canon = self.keys(row[None, :])
        return keys[0], self.latency(keys[0], canon[0])

    def score(self, keys: Sequence[bytes]) -> np.ndarray:
        """Predicted EPE of ``keys`` (latencies known), scoring the new ones in one batch."""
        new = list(dict.fromkeys(k for k in keys if k not in self.epe))
        if new:
            if callable(self.predict_genes):
                pred = self.predict_genes(np.stack([self.rows[k] for k in new]))
            else:
                pred = self.accuracy.predict([self.archs[k] for k in new])
            pred = np.asarray(pred, dtype=float).reshape(-1)
            if pred.shape != (len(new),) or not np.all(np.isfinite(pred)):
                raise ValueError(f"the accuracy model must return {len(new)} finite EPEs, got shape {list(pred.shape)}")
            self.epe.update(zip(new, pred.tolist()))
        return np.array([self.epe[k] for k in keys])

    def first_new_feasible(
        self,
        rows: np.ndarray,
        budget_ms: float,
        taken: Sequence[dict[bytes, np.ndarray]],
        keep: np.ndarray | None = None,
        repair_steps: int = 0,
        rng: np.random.Generator | None = None,
    ) -> tuple[bytes, np.ndarray] | None:
        """The first of ``rows`` (tried in order) that fits the budget, after repair if needed, and is neither
        scored nor in ``taken``; ``keep[i]`` marks the genes repair must not touch in row ``i``."""
        keys, canon = self.keys(rows)
        for i, key in enumerate(keys):
            if key in self.epe or any(key in t for t in taken):
                continue
            if self.latency(key, canon[i]) <= budget_ms:
                return key, rows[i]
            if repair_steps > 0 and rng is not None:
                got = self.repair(rows[i], keep[i] if keep is not None else None, budget_ms, repair_steps, rng)
                if got is not None and got[0] not in self.epe and not any(got[0] in t for t in taken):
                    return got
        return None

    def repair(
        self, row: np.ndarray, keep: np.ndarray | None, budget_ms: float, steps: int, rng: np.random.Generator
    ) -> tuple[bytes, np.ndarray] | None:
        """Shrink random active genes not in ``keep`` one choice index at a time until ``row`` fits the budget."""
        genes_now = row.tolist()
        frozen = keep.tolist() if keep is not None else [False] * NUM_GENES
        for _ in range(steps):
            options = _shrinkable(genes_now, frozen)
            if not options:
                return None
            genes_now[options[int(rng.integers(len(options)))]] -= 1
            fixed = np.array(genes_now, dtype=row.dtype)
            key, ms = self.latency_of_row(fixed)
            if ms <= budget_ms:
                return key, fixed
        return None

    def candidate(self, key: bytes) -> Candidate:
        return Candidate(self.archs[key], self.epe[key], self.latency_ms[key])

    def result(self, budget_ms: float, history: list[float], method: str) -> SearchResult:
        keys = list(self.epe)
        best = min(keys, key=lambda k: (self.epe[k], self.latency_ms[k]))
        return SearchResult(
            best=self.candidate(best),
            pareto=pareto_front([self.candidate(k) for k in keys]),
            evaluations=len(keys),
            budget_ms=budget_ms,
            history=tuple(history),
            method=method,
        )


def _shrinkable(row: list[int], frozen: list[bool]) -> list[int]:
    """Gene positions of a row whose choice can go one index down: kernels and expand ratios of active blocks,
    depths of the units that run; never the scale count, never a ``frozen`` gene."""
    s = SCALE_CHOICES[row[_S0]]
    out = []
    for u in range(s):
        g = _D0 + u
        if row[g] > 0 and not frozen[g]:
            out.append(g)
        for p in range(DEPTH_CHOICES[row[g]]):
            i = u * BLOCKS_PER_UNIT + p
            for g in (_K0 + i, _E0 + i):
                if row[g] > 0 and not frozen[g]:
                    out.append(g)
    return out


def pareto_front(candidates: Sequence[Candidate]) -> tuple[Candidate, ...]:
    """The candidates no other is at least as good as in both latency and EPE (and better in one), by latency."""
    ordered = sorted(candidates, key=lambda c: (c.predicted_latency_ms, c.predicted_epe))
    front: list[Candidate] = []
    best = math.inf
    for c in ordered:
        if c.predicted_epe < best:
            front.append(c)
            best = c.predicted_epe
    return tuple(front)


def _check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _initial_population(
    ev: _Evaluator,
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
        raise NoFeasibleArch(budget_ms, fastest[1] if fastest is not None else ev.min_latency)
    if len(population) < config.population:
        log.debug("%d random feasible archs in %d tries; topping up by mutation", len(population), tries)
        seeds = list(population.values())
        mutants = _mutants(ev, seeds, config.population - len(population), budget_ms, config, rng, population)
        population.update(mutants)
    return list(population.items())


def _first_feasible_children(
    ev: _Evaluator,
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
    ev: _Evaluator,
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
    base = np.stack(parents)[which][:, None, :]  # [n, 1, 37]
    mask = rng.random((n, t, NUM_GENES)) < config.mutate_prob
    fresh = rng.integers(0, GENE_SIZES, size=(n, t, NUM_GENES))
    tries = np.where(mask, fresh, base)  # [n, t, 37]
    return _first_feasible_children(ev, tries, mask, budget_ms, config, rng, taken)


def _crossovers(
    ev: _Evaluator,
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
    tries = np.where(pick, stack[first], stack[second])  # [n, t, 37]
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
    budget_ms = check_budget(budget_ms)
    config = config if config is not None else EvolutionConfig()
    if not isinstance(config, EvolutionConfig):
        raise ValueError(f"config must be an EvolutionConfig, got {type(config).__name__}")
    rng = _check_rng(rng if rng is not None else np.random.default_rng(0))
    fastest = _fastest(latency)
    if fastest is not None and fastest[1] > budget_ms:
        raise NoFeasibleArch(budget_ms, fastest[1])
    ev = _Evaluator(latency, accuracy)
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
    budget_ms = check_budget(budget_ms)
    _positive_int("n_evaluations", n_evaluations, 1)
    rng = _check_rng(rng if rng is not None else np.random.default_rng(0))
    max_tries = 50 * int(n_evaluations) if max_tries is None else max_tries
    _positive_int("max_tries", max_tries, 1)
    fastest = _fastest(latency)
    if fastest is not None and fastest[1] > budget_ms:
        raise NoFeasibleArch(budget_ms, fastest[1])
    ev = _Evaluator(latency, accuracy)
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
        raise NoFeasibleArch(budget_ms, ev.min_latency)
    return ev.result(budget_ms, history, "random")
