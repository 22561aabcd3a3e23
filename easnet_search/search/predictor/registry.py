"""The registry of model kinds: the base class every kind implements and the dispatch from JSON and scikit-learn.

A kind registers itself with ``@register_model("name")``; the name is the ``"kind"`` of its JSON object. Loading
and serializing look kinds up here, so adding one is a new class and nothing else.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import numpy as np

from easnet_search.search.predictor.fields import to_list


class PredictorModel(abc.ABC):
    """A fitted regression model on standardized features whose parameters are plain arrays (never pickled)."""

    #: the registry name and JSON ``"kind"``, set by ``register_model``
    kind: ClassVar[str] = ""

    @abc.abstractmethod
    def predict(self, x: np.ndarray) -> np.ndarray:
        """``[N]`` standardized targets of standardized features ``x`` ``[N, F]``, with numpy only."""

    @abc.abstractmethod
    def check(self, n_features: int) -> None:
        """``ValueError`` if the parameters do not fit ``n_features`` inputs and one output."""

    @abc.abstractmethod
    def to_json(self) -> dict[str, Any]:
        """The JSON object of the model, ``"kind"`` first."""

    @classmethod
    @abc.abstractmethod
    def from_json(cls, data: dict[str, Any]) -> PredictorModel:
        """Parse ``to_json`` output; ``ValueError`` naming the bad field."""

    @classmethod
    @abc.abstractmethod
    def from_sklearn(cls, estimator: Any) -> PredictorModel | None:
        """The arrays of a fitted scikit-learn estimator, or None if this kind does not represent its type."""


MODELS: dict[str, type[PredictorModel]] = {}

M = TypeVar("M", bound=type[PredictorModel])


def register_model(kind: str) -> Callable[[M], M]:
    """Class decorator: register a ``PredictorModel`` subclass under ``kind``."""

    def deco(cls: M) -> M:
        if kind in MODELS:
            raise ValueError(f"model kind {kind!r} is already registered (by {MODELS[kind].__name__})")
        cls.kind = kind
        MODELS[kind] = cls
        return cls

    return deco


def known_kinds() -> tuple[str, ...]:
    """The registered kind names, in registration order."""
    return tuple(MODELS)


def model_from_json(data: Any) -> PredictorModel:
    """Parse a model JSON object by its ``"kind"``; ``ValueError`` naming the known kinds if it is not one."""
    if not isinstance(data, dict) or "kind" not in data:
        raise ValueError("model must be an object with a 'kind'")
    kind = data["kind"]
    cls = MODELS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ValueError(f"unknown model kind {kind!r}; known kinds: {list(MODELS)}")
    return cls.from_json(data)


def model_from_dict(data: dict[str, Any]) -> PredictorModel:
    """A model from a dict like ``to_json``'s that may hold numpy arrays (the form of the old in-memory models)."""
    # through the JSON form, so that in-memory dicts are checked exactly like files are
    return model_from_json({k: to_list(v) for k, v in data.items()})


def model_from_sklearn(estimator: Any) -> PredictorModel:
    """The first registered kind that represents the fitted ``estimator`` (a grid search stands for its best)."""
    from sklearn.model_selection import GridSearchCV

    if isinstance(estimator, GridSearchCV):
        estimator = estimator.best_estimator_
    for cls in MODELS.values():
        model = cls.from_sklearn(estimator)
        if model is not None:
            return model
    raise ValueError(f"cannot serialize a {type(estimator).__name__} to arrays")
