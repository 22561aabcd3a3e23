"""Scoring sub-networks for a search: latency and predicted EPE per canonical architecture, computed once, with
the repair step that shrinks an over-budget child, the search's result type and the Pareto front."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from easnet_search.arch import Arch
from easnet_search.search.encoding import _D0, _E0, _K0, _R0, NUM_GENES, _canonical, arch_from_genes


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


def accuracy_at(accuracy: AccuracyModel, resolution: Sequence[int]) -> AccuracyModel:
    """``accuracy`` answering for sub-networks run at ``resolution``: ``accuracy.at(resolution)`` for a model
    conditioned on the run resolution (``AccuracyPredictor``), else ``accuracy`` itself."""
    at = getattr(accuracy, "at", None)
    return at(resolution) if callable(at) else accuracy


def table_fastest(latency: LatencyModel) -> tuple[Arch, float] | None:
    """``latency.fastest()`` if the model has it."""
    fastest = getattr(latency, "fastest", None)
    if not callable(fastest):
        return None
    arch, ms = fastest()
    return arch, float(ms)


def latency_name(latency: LatencyModel) -> str | None:
    """The latency table's name, when the model carries one (for messages)."""
    name = getattr(latency, "name", None)
    return name if isinstance(name, str) else None


class Evaluator:
    """Latency and predicted EPE per canonical architecture (keyed by its canonical gene bytes), computed once."""

    def __init__(self, latency: LatencyModel, accuracy: AccuracyModel) -> None:
        self.latency_model = latency
        resolution = getattr(latency, "resolution", None)
        # a table knows the resolution its sub-networks run at: a conditioned predictor answers for it
        self.accuracy = accuracy = accuracy_at(accuracy, resolution) if resolution is not None else accuracy
        self.predict_genes = getattr(accuracy, "predict_genes", None)
        self.latency_ms: dict[bytes, float] = {}
        self.rows: dict[bytes, np.ndarray] = {}
        self.archs: dict[bytes, Arch] = {}
        self.epe: dict[bytes, float] = {}
        self.min_latency = math.inf

    @staticmethod
    def keys(rows: np.ndarray) -> tuple[list[bytes], np.ndarray]:
        """Canonical keys and canonical rows of gene rows ``[N, 38]`` (valid by construction)."""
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
    depths of the units that run, the refinement depth; never the scale count, never a ``frozen`` gene."""
    out = [_R0] if row[_R0] > 0 and not frozen[_R0] else []
    for u, p, i in arch_from_genes(row, validate=False).blocks():
        # every running unit has a block 0: its depth gene comes before its blocks' genes
        if p == 0 and row[_D0 + u] > 0 and not frozen[_D0 + u]:
            out.append(_D0 + u)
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
