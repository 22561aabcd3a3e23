"""What an accuracy-dataset row's ``epe`` is: a ``Target`` computes it from the row's measured terms.

The target is the predictor's unit, so it is named in the dataset, in the predictor file and in every answer.
Targets register themselves in ``TARGETS``; ``easnet accuracy-dataset --target NAME`` picks one. The terms are
those of ``easnet_search.search.accuracy_terms``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from easnet_search.search.accuracy_terms import (
    REAL_RESOLUTIONS,
    pair_values,
    real_term,
    syn_term,
    term_resolutions,
)


@dataclass(frozen=True)
class Target:
    """A row's target from its terms, with what it needs measured and the unit a user reads it in."""

    name: str
    #: the scale a prediction is on, as said to users (CLI, JSON, plot, HTTP)
    unit: str
    #: synthetic validation scenes it reads (``syn0`` .. ``syn<n-1>``)
    scenes: int
    #: whether it reads the real pair (``real<H>_a`` at each of ``REAL_RESOLUTIONS``)
    real: bool
    value_of: Callable[[Mapping[str, float]], float]
    #: run resolutions the target is conditioned on (the predictor then takes the run resolution as an input):
    #: ``at(terms, resolution)`` is the row's target there; empty: one target per row, ``value``
    resolutions: tuple[tuple[int, int], ...] = ()
    value_at: Callable[[Mapping[str, float], tuple[int, int]], float] | None = None

    #: the part of the real pair it reads (``easnet_search.search.accuracy_terms.HALVES``)
    part: str = "a"

    def needs(self) -> list[str]:
        """The term names it reads."""
        names = [syn_term(i) for i in range(self.scenes)]
        if self.real:
            names += [real_term(res, self.part) for res in REAL_RESOLUTIONS]
        return names

    def value(self, terms: Mapping[str, float]) -> float:
        """The row's target; ``ValueError`` naming the missing terms."""
        missing = [t for t in self.needs() if t not in terms]
        if missing:
            raise ValueError(f"target {self.name!r} needs the term(s) {missing}, which the row lacks")
        return float(self.value_of(terms))

    def at(self, terms: Mapping[str, float], resolution: tuple[int, int]) -> float:
        """The row's target at run resolution ``resolution``: one of ``resolutions``, or one the row was also
        measured at (``measured_at``)."""
        res = (int(resolution[0]), int(resolution[1]))
        if self.value_at is None or res not in self.measured_at(terms):
            raise ValueError(f"target {self.name!r} has no value at {res}; it is measured at {self.resolutions}")
        self.value(terms)  # the missing-terms check
        return float(self.value_at(terms, res))

    def measured_at(self, terms: Mapping[str, float]) -> list[tuple[int, int]]:
        """The run resolutions a conditioned target has a value at in a row: ``resolutions`` and any extra one
        whose term the row holds (``easnet accuracy-dataset --add-resolution``)."""
        if not self.resolutions:
            return []
        extra = [r for r in term_resolutions(terms, self.part) if r not in self.resolutions]
        return sorted([*self.resolutions, *extra])


TARGETS: dict[str, Target] = {}


def register_target(target: Target) -> Target:
    """Add ``target`` to ``TARGETS`` (a name is registered once)."""
    if target.name in TARGETS:
        raise ValueError(f"accuracy target {target.name!r} is already registered")
    TARGETS[target.name] = target
    return target


def get_target(name: str) -> Target:
    """The registered target ``name``; ``ValueError`` listing the known ones."""
    try:
        return TARGETS[name]
    except KeyError:
        raise ValueError(f"unknown accuracy target {name!r}; known targets: {sorted(TARGETS)}") from None


def _syn(terms: Mapping[str, float], n: int) -> np.ndarray:
    return np.array([terms[syn_term(i)] for i in range(n)], dtype=float)


def _real_mean(terms: Mapping[str, float], part: str = "a") -> float:
    return float(np.mean([terms[real_term(res, part)] for res in REAL_RESOLUTIONS]))


register_target(
    Target(
        "synthetic-detail-4",
        "px: mean EPE on 4 synthetic-detail scenes at 288x576 (hard scenes: 2-3x the real pair's EPE)",
        scenes=4,
        real=False,
        value_of=lambda t: float(_syn(t, 4).mean()),
    )
)

#: how a real-pair target's unit reads (``{resolution}``: the run resolution a conditioned predictor answers for)
_REAL_UNIT = (
    "px on the real Scene Flow sample pair (FlyingThings3D; half its pixels), run at {run}, scored at 540x960 "
    "(EASNet-L: 4.9 px run at 270x480, 3.7 px at 540x960; the whole image: 4.6 and 3.4)"
)

register_target(
    Target(
        "real-pair",
        _REAL_UNIT.format(run="{resolution}"),
        scenes=0,
        real=True,
        value_of=_real_mean,
        resolutions=REAL_RESOLUTIONS,
        value_at=lambda t, res: float(t[real_term(res, "a")]),
    )
)
# the stricter check's target: the scene's left half only, so that a predictor fitted on it can be judged on the
# right half, content the rows never saw (bench/protocol.py study)
register_target(
    Target(
        "real-pair-left",
        "px on the real Scene Flow sample pair's left half, run at {resolution}, scored at 540x960",
        scenes=0,
        real=True,
        value_of=lambda t: _real_mean(t, "left"),
        resolutions=REAL_RESOLUTIONS,
        value_at=lambda t, res: float(t[real_term(res, "left")]),
        part="left",
    )
)


#: the run resolutions of the real-pairs dataset's rows (``easnet_search.search.real_dataset.RESOLUTIONS``)
PAIRS_RESOLUTIONS: tuple[tuple[int, int], ...] = ((270, 480), (360, 640), (540, 960))


def pairs_mean(terms: Mapping[str, float], resolution: tuple[int, int], metric: str) -> float:
    """The mean of ``metric`` over the real pairs a row holds at run ``resolution`` (each pair weighs the same);
    ``ValueError`` when the row has none there."""
    values = pair_values(terms, resolution, metric)
    if not values:
        raise ValueError(
            f"the row has no real-pairs {metric} terms at {resolution[0]}x{resolution[1]} (measure it with "
            "`easnet accuracy-dataset --target real-pairs`)"
        )
    return float(np.mean(list(values.values())))


def _pairs_target(name: str, metric: str, unit: str) -> Target:
    return Target(
        name,
        unit,
        scenes=0,
        real=False,
        value_of=lambda t: float(np.mean([pairs_mean(t, r, metric) for r in PAIRS_RESOLUTIONS])),
        resolutions=PAIRS_RESOLUTIONS,
        value_at=lambda t, res: pairs_mean(t, res, metric),
        part="pairs",
    )


#: the objective a search can maximise on real scenes -> its target (``--objective``)
OBJECTIVES: dict[str, str] = {"epe": "real-pairs", "bad3": "real-pairs-bad3", "d1": "real-pairs-d1"}
_PAIRS_SCOPE = "over the real pairs with ground truth (ETH3D, KITTI 2015, Middlebury, one FlyingThings3D), run at {resolution}, scored at each pair's size"
register_target(_pairs_target("real-pairs", "epe", "px: mean EPE " + _PAIRS_SCOPE))
register_target(_pairs_target("real-pairs-bad3", "bad3", "%: mean bad-3 (error > 3 px) " + _PAIRS_SCOPE))
register_target(_pairs_target("real-pairs-d1", "d1", "%: mean D1 (error > 3 px and > 5 %) " + _PAIRS_SCOPE))
