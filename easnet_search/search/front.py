"""The Pareto front of (predicted latency, predicted EPE) of one latency table and accuracy predictor, computed
once and stored, so that any budget is answered by a bisection instead of a search.

The front is kept in the table's *raw* milliseconds (the plain sum of its entries): a calibration is an
increasing linear map of them, so recalibrating a table (``easnet onboard --quick``) keeps the front valid, and only
new entries or a new predictor call for a new one. Where fronts are stored and found: ``front_store``.
"""

from __future__ import annotations

import bisect
import functools
import hashlib
import json
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from easnet_search.arch import Arch
from easnet_search.latency.table import LatencyTable
from easnet_search.search.budget import NoFeasibleArch, check_budget
from easnet_search.search.evolution import EvolutionConfig, evolutionary_search
from easnet_search.search.scoring import AccuracyModel, Candidate, accuracy_at, pareto_front

log = logging.getLogger(__name__)

FRONT_FORMAT = "easnet-front/1"
#: budgets the evolution is swept over to build a front (geometric between the table's fastest and slowest)
SWEEP_BUDGETS = 24


def entries_id(table: LatencyTable) -> str:
    """SHA-256 of what a front depends on in a table: its entries and resolution (not its calibration); kept on
    the table after the first call (tables are frozen: a changed table is a new object)."""
    cached = getattr(table, "_entries_sha256", None)
    if isinstance(cached, str):
        return cached
    doc = {"resolution": list(table.resolution), "entries": table.entries}
    digest = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()
    try:
        object.__setattr__(table, "_entries_sha256", digest)
    except (AttributeError, TypeError):  # a table type with __slots__: hashed again next time
        pass
    return digest


def predictor_id(predictor: AccuracyModel) -> str:
    """SHA-256 of the predictor's JSON form (any change of model or features gives a new id); a predictor with no
    JSON form gets an id of its own object, which no stored front matches."""
    to_json = getattr(predictor, "to_json", None)
    if to_json is None:
        return f"unserialisable-{type(predictor).__name__}-{id(predictor):x}"
    return hashlib.sha256(json.dumps(to_json(), sort_keys=True, default=str).encode()).hexdigest()


@dataclass(frozen=True)
class FrontPoint:
    """One sub-network on the front: its raw (uncalibrated) table latency and its predicted EPE."""

    arch: Arch
    raw_ms: float
    predicted_epe: float


@dataclass(frozen=True)
class Front:
    """The non-dominated sub-networks of one (table entries, predictor), by increasing latency."""

    table_name: str
    entries_id: str
    predictor_id: str
    points: tuple[FrontPoint, ...]
    method: str = "evolution-sweep"
    seconds: float = 0.0

    def __post_init__(self) -> None:
        raws = [p.raw_ms for p in self.points]
        epes = [p.predicted_epe for p in self.points]
        if not self.points or raws != sorted(raws) or any(b >= a for a, b in zip(epes, epes[1:])):
            raise ValueError("a front needs points sorted by latency with strictly falling predicted EPE")
        object.__setattr__(self, "_raws", raws)

    def matches(self, table: LatencyTable, predictor: AccuracyModel) -> bool:
        """Whether this front describes ``table``'s entries and ``predictor``."""
        return self.entries_id == entries_id(table) and self.predictor_id == predictor_id(predictor)

    def lookup(self, table: LatencyTable, budget_ms: float) -> Candidate:
        """The most accurate point whose calibrated latency on ``table`` is within ``budget_ms``.

        ``NoFeasibleArch`` when even the fastest point is over it (the front starts at the table's fastest).
        """
        budget_ms = check_budget(budget_ms)
        cal = table.calibration
        raw_budget = (budget_ms - cal.intercept) / cal.slope
        i = bisect.bisect_right(self._raws, raw_budget * (1 + 1e-12)) - 1  # type: ignore[attr-defined]
        # float rounding at the boundary: sums in another order may differ in the last bits
        while i >= 0 and table.predict(self.points[i].arch) > budget_ms * (1 + 1e-9):
            i -= 1
        if i < 0:
            raise NoFeasibleArch(budget_ms, table.predict(self.points[0].arch), table.name)
        p = self.points[i]
        return Candidate(p.arch, p.predicted_epe, table.predict(p.arch))

    def to_json(self) -> dict[str, Any]:
        """The stored form."""
        return {
            "format": FRONT_FORMAT,
            "table": self.table_name,
            "entries_sha256": self.entries_id,
            "predictor_sha256": self.predictor_id,
            "method": self.method,
            "seconds": self.seconds,
            "points": [
                {"arch": p.arch.to_json(), "raw_ms": p.raw_ms, "predicted_epe": p.predicted_epe} for p in self.points
            ],
        }

    @classmethod
    def from_json(cls, doc: Any, source: str = "<front>") -> Front:
        """A validated front; ``ValueError`` naming ``source`` otherwise."""
        if not isinstance(doc, dict) or doc.get("format") != FRONT_FORMAT:
            raise ValueError(f"{source}: not a Pareto front file (expected format {FRONT_FORMAT!r})")
        try:
            points = tuple(
                FrontPoint(Arch.from_json(p["arch"]), float(p["raw_ms"]), float(p["predicted_epe"]))
                for p in doc["points"]
            )
            return cls(
                str(doc["table"]),
                str(doc["entries_sha256"]),
                str(doc["predictor_sha256"]),
                points,
                str(doc.get("method", "evolution-sweep")),
                float(doc.get("seconds", 0.0)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: invalid Pareto front ({exc})") from None

    def file_name(self) -> str:
        """``<table>-<entries sha256[:16]>-<predictor sha256[:16]>.json``."""
        return front_file_name(self.table_name, self.entries_id, self.predictor_id)


def front_file_name(table_name: str, entries: str, predictor: str) -> str:
    """Where a front of these hashes is stored, inside a fronts folder."""
    return f"{table_name}-{entries[:16]}-{predictor[:16]}.json"


def sweep_budgets(table: LatencyTable, n: int = SWEEP_BUDGETS) -> list[float]:
    """``n`` budgets from just above the table's fastest to its slowest, geometrically spaced."""
    lo, hi = table.fastest()[1], table.slowest()[1]
    return [float(b) for b in np.geomspace(lo * 1.001, hi, n)] if n > 1 else [float(hi)]


def _with_fastest(table: LatencyTable, predictor: AccuracyModel, pool: dict[str, Candidate]) -> dict[str, Candidate]:
    fastest = table.fastest()[0]
    if fastest.id not in pool:  # so that the front answers every feasible budget
        epe = float(np.asarray(accuracy_at(predictor, table.resolution).predict([fastest]))[0])
        pool[fastest.id] = Candidate(fastest, epe, table.predict_raw(fastest))
    return pool


def _front_of(
    table: LatencyTable, predictor: AccuracyModel, pool: dict[str, Candidate], method: str, started: float
) -> Front:
    front = pareto_front(list(_with_fastest(table, predictor, pool).values()))  # raw latency: same set as calibrated
    points = tuple(FrontPoint(c.arch, c.predicted_latency_ms, c.predicted_epe) for c in front)
    seconds = time.perf_counter() - started
    log.info(
        "%s front of %s: %d points from %d candidates in %.1f s", method, table.name, len(points), len(pool), seconds
    )
    return Front(table.name, entries_id(table), predictor_id(predictor), points, method, seconds)


def _sweep_pool(
    table: LatencyTable, predictor: AccuracyModel, budgets: int, seed: int, config: EvolutionConfig | None
) -> dict[str, Candidate]:
    pool: dict[str, Candidate] = {}
    for k, budget in enumerate(sweep_budgets(table, budgets)):
        result = evolutionary_search(table, predictor, budget, config, np.random.default_rng([seed, k]))
        for c in result.pareto:
            pool.setdefault(c.arch.id, Candidate(c.arch, c.predicted_epe, table.predict_raw(c.arch)))
    return pool


def build_front(
    table: LatencyTable,
    predictor: AccuracyModel,
    budgets: int = SWEEP_BUDGETS,
    seed: int = 0,
    config: EvolutionConfig | None = None,
) -> Front:
    """The front of everything the evolution evaluates over ``budgets`` budgets across the table's range, plus the
    table's fastest sub-network (so the front answers every feasible budget)."""
    started = time.perf_counter()
    return _front_of(table, predictor, _sweep_pool(table, predictor, budgets, seed, config), "evolution-sweep", started)


def _nsga2_pool(
    table: LatencyTable, predictor: AccuracyModel, population: int, generations: int, seed: int
) -> dict[str, Candidate]:
    try:
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.core.problem import Problem
        from pymoo.operators.crossover.sbx import SBX
        from pymoo.operators.mutation.pm import PM
        from pymoo.operators.repair.rounding import RoundingRepair
        from pymoo.operators.sampling.rnd import IntegerRandomSampling
        from pymoo.optimize import minimize
    except ImportError as exc:
        raise ValueError("the nsga2 front needs pymoo: pip install 'easnet-search[nsga2]'") from exc

    from easnet_search.search.encoding import GENE_SIZES, NUM_GENES, arch_from_genes, canonical_genes

    pool: dict[str, Candidate] = {}
    predictor = accuracy_at(predictor, table.resolution)

    class FrontProblem(Problem):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(n_var=NUM_GENES, n_obj=2, xl=0, xu=GENE_SIZES - 1, vtype=int)

        def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
            rows = canonical_genes(np.rint(x).astype(np.int64))
            epe = np.asarray(predictor.predict_genes(rows), dtype=float)
            raws = np.empty(len(rows))
            for i, row in enumerate(rows):
                arch = arch_from_genes(row)
                raws[i] = table.predict_raw(arch)
                pool.setdefault(arch.id, Candidate(arch, float(epe[i]), float(raws[i])))
            out["F"] = np.column_stack([raws, epe])

    algorithm = NSGA2(
        pop_size=population,
        sampling=IntegerRandomSampling(),
        crossover=SBX(prob=0.9, eta=15, vtype=float, repair=RoundingRepair()),
        mutation=PM(eta=20, vtype=float, repair=RoundingRepair()),
        eliminate_duplicates=True,
    )
    minimize(FrontProblem(), algorithm, ("n_gen", generations), seed=seed, verbose=False)
    return pool


def build_front_nsga2(
    table: LatencyTable,
    predictor: AccuracyModel,
    population: int = 200,
    generations: int = 150,
    seed: int = 0,
) -> Front:
    """The front NSGA-II (pymoo) finds over (raw latency, predicted EPE) on the 38 integer genes, plus the table's
    fastest sub-network; needs ``pip install pymoo`` (``easnet-search[nsga2]``)."""
    started = time.perf_counter()
    return _front_of(table, predictor, _nsga2_pool(table, predictor, population, generations, seed), "nsga2", started)


#: the union front's sweep: twice the budgets of the plain sweep, each searched with three seeds
UNION_BUDGETS, UNION_SEEDS = 2 * SWEEP_BUDGETS, 3


def build_front_union(
    table: LatencyTable,
    predictor: AccuracyModel,
    budgets: int = UNION_BUDGETS,
    seeds: int = UNION_SEEDS,
    config: EvolutionConfig | None = None,
    nsga2: bool = True,
) -> Front:
    """The front of everything found by the evolution swept over ``budgets`` budgets with each of ``seeds`` seeds,
    and (``nsga2``, when pymoo is installed) by NSGA-II: a point any of them found and nothing beats is kept, so it
    is at least as good as each of them at every budget."""
    if budgets < 1 or seeds < 1:
        raise ValueError(f"the union front needs budgets >= 1 and seeds >= 1, got {budgets} and {seeds}")
    started = time.perf_counter()
    pool: dict[str, Candidate] = {}
    for seed in range(seeds):
        for arch_id, c in _sweep_pool(table, predictor, budgets, seed, config).items():
            pool.setdefault(arch_id, c)
    if nsga2:
        try:
            extra = _nsga2_pool(table, predictor, 200, 150, 0)
        except ValueError:  # pymoo is optional: the sweep alone
            log.info("pymoo is not installed: the union front of %s is the sweep's alone", table.name)
        else:
            for arch_id, c in extra.items():
                pool.setdefault(arch_id, c)
    return _front_of(table, predictor, pool, "union", started)


#: how a front is built, by name (``easnet front --method``)
FRONT_METHODS = {"evolution-sweep": build_front, "nsga2": build_front_nsga2, "union": build_front_union}


# storage ----------------------------------------------------------------------------------------------------------
@functools.cache
def front_quality(
    front: Front, table: LatencyTable, predictor: AccuracyModel, budgets: Sequence[float], seed: int = 0
) -> list[dict[str, float]]:
    """Per budget: the front's answer against a fresh per-budget evolution (predicted EPE of both, and the gap)."""
    rows = []
    for k, budget in enumerate(budgets):
        looked = front.lookup(table, budget)
        searched = evolutionary_search(table, predictor, budget, None, np.random.default_rng([seed, 1000 + k])).best
        rows.append(
            {
                "budget_ms": float(budget),
                "front_epe": looked.predicted_epe,
                "search_epe": searched.predicted_epe,
                "gap": looked.predicted_epe - searched.predicted_epe,
                "front_ms": looked.predicted_latency_ms,
                "search_ms": searched.predicted_latency_ms,
            }
        )
    return rows


__all__ = [
    "FRONT_FORMAT",
    "FRONT_METHODS",
    "build_front_nsga2",
    "Front",
    "FrontPoint",
    "build_front",
    "entries_id",
    "front_quality",
    "predictor_id",
    "sweep_budgets",
]
