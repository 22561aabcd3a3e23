"""The runtime predictor: predicted EPE of sub-networks with numpy alone, and its JSON file (never pickled).

This is what the search and the HTTP service import, so it must not import scikit-learn.
"""

from __future__ import annotations

import json
import math
import os
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from easnet_search.arch import Arch
from easnet_search.io import atomic_write_bytes
from easnet_search.search.encoding import (
    FEATURE_NAMES,
    FEATURE_VERSION,
    REFERENCE_RESOLUTION,
    features,
    features_genes,
)
from easnet_search.search.predictor.fields import array, number
from easnet_search.search.predictor.registry import PredictorModel, model_from_dict, model_from_json
from easnet_search.search.predictor.report import PredictorReport

PREDICTOR_FORMAT = "easnet-accuracy-predictor/1"


class PredictorMismatch(ValueError):
    """The accuracy predictor was fitted on rows of another supernet than the one being searched."""

    def __init__(self, fitted_on: str, supernet: str, what: str = "the supernet") -> None:
        self.fitted_on, self.supernet = fitted_on, supernet
        on = f"supernet {fitted_on[:12]}" if fitted_on else "an unrecorded supernet"
        super().__init__(
            f"the accuracy predictor was fitted on sub-networks of {on}, not of {what} (sha256 {supernet[:12]}); "
            "its ranking says nothing about this supernet. Make its own: `easnet accuracy-dataset --supernet "
            "FILE -o rows.csv`, then `easnet accuracy-predictor fit --data rows.csv -o predictor.json`, and pass "
            "`--predictor predictor.json` (the service: EASNET_ACCURACY_PREDICTOR)"
        )


class ResolutionRequired(ValueError):
    """A predictor conditioned on the run resolution was asked for EPEs without one."""


DEFAULT_PATH = Path(__file__).resolve().parents[2] / "assets" / "accuracy_predictor.json"


@dataclass(frozen=True, eq=False)
class AccuracyPredictor:
    """Predicted EPE (px, lower is better) of sub-networks; ``predict`` uses numpy only."""

    #: a registered model kind (a dict in ``to_json`` form, arrays allowed, is converted to one)
    model: PredictorModel
    x_mean: np.ndarray
    x_scale: np.ndarray
    y_mean: float
    y_scale: float
    data_sha256: str = ""
    report: PredictorReport | None = None
    #: SHA-256 of the supernet file its rows were measured on ("": not recorded, an older file)
    supernet_sha256: str = ""
    #: the rows' target (``easnet_search.search.accuracy_target``), the unit of every prediction
    target: str = ""
    #: the run resolutions its rows were measured at, when the model takes the run height as a last feature;
    #: empty: one EPE per sub-network whatever the resolution
    resolutions: tuple[tuple[int, int], ...] = ()
    #: the run resolution this predictor answers for (``at``); needed when ``resolutions`` is not empty
    resolution: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        n = len(FEATURE_NAMES) + (1 if self.resolutions else 0)
        if self.x_mean.shape != (n,) or self.x_scale.shape != (n,):
            raise ValueError(f"scaler must have {n} entries (one per feature), got {self.x_mean.shape}")
        if not (np.all(np.isfinite(self.x_mean)) and np.all(np.isfinite(self.x_scale)) and np.all(self.x_scale > 0)):
            raise ValueError("scaler means must be finite and scales finite and > 0")
        if not (math.isfinite(self.y_mean) and math.isfinite(self.y_scale) and self.y_scale > 0):
            raise ValueError(f"target scaling must be finite with scale > 0, got {self.y_mean}, {self.y_scale}")
        if isinstance(self.model, dict):
            # models used to be plain dicts; callers that build one by hand keep working
            object.__setattr__(self, "model", model_from_dict(self.model))
        self.model.check(n)

    @property
    def conditioned(self) -> bool:
        """Whether predictions depend on the run resolution (``at`` chooses it)."""
        return bool(self.resolutions)

    def at(self, resolution: Sequence[int]) -> AccuracyPredictor:
        """This predictor answering for sub-networks run at ``resolution`` (itself when it is not conditioned):
        at the measured run resolution nearest to it in pixel count (a model is not trusted between or beyond
        the resolutions its rows were run at; ``unit`` says which one answers). One object per resolution, so
        that indexes kept per predictor object stay warm."""
        if not self.resolutions:
            return self
        pixels = math.log(max(int(resolution[0]) * int(resolution[1]), 1))
        res = min(self.resolutions, key=lambda r: (abs(math.log(r[0] * r[1]) - pixels), r))
        if res == self.resolution:
            return self
        bound = _BOUND.setdefault(self, {})
        if res not in bound:
            bound[res] = replace(self, resolution=res)
        return bound[res]

    def predict(self, archs: Sequence[Arch]) -> np.ndarray:
        """``[N]`` predicted EPE (px) of ``archs``."""
        if len(archs) == 0:
            return np.zeros(0)
        return self._predict_features(features(archs))

    def predict_genes(self, g: np.ndarray) -> np.ndarray:
        """``[N]`` predicted EPE (px) of gene rows ``[N, 38]`` (``easnet_search.search.encoding``), the search's path."""
        return self._predict_features(features_genes(g))

    def _predict_features(self, x: np.ndarray) -> np.ndarray:
        if self.resolutions:
            if self.resolution is None:
                raise ResolutionRequired(
                    "this accuracy predictor is conditioned on the run resolution (measured at "
                    f"{', '.join(f'{h}x{w}' for h, w in self.resolutions)}); ask predictor.at((H, W)) for EPEs"
                )
            x = np.column_stack([x, np.full(len(x), float(self.resolution[0]))])
        return self.model.predict((x - self.x_mean) / self.x_scale) * self.y_scale + self.y_mean

    def __call__(self, archs: Sequence[Arch]) -> np.ndarray:
        """Same as ``predict``."""
        return self.predict(archs)

    @property
    def unit(self) -> str:
        """What a prediction measures, as said to users: its target's unit."""
        from easnet_search.search.accuracy_target import TARGETS

        known = TARGETS.get(self.target)
        unit = known.unit if known is not None else f"px ({self.target or 'an unrecorded'} target)"
        if self.resolution is not None:
            unit = unit.replace("{resolution}", f"{self.resolution[0]}x{self.resolution[1]}")
        return unit.replace("run at {resolution}", "run at the table's resolution")

    def check_supernet(self, sha256: str, what: str = "the supernet") -> None:
        """``PredictorMismatch`` unless this predictor's rows were measured on the supernet file of ``sha256``."""
        if self.supernet_sha256 != sha256:
            raise PredictorMismatch(self.supernet_sha256, sha256, what)

    # persistence ------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The JSON document ``save`` writes."""
        return {
            "format": PREDICTOR_FORMAT,
            "feature_spec": {
                "version": FEATURE_VERSION,
                "names": list(FEATURE_NAMES),
                "reference_resolution": list(REFERENCE_RESOLUTION),
                **({"run_resolutions": [list(r) for r in self.resolutions]} if self.resolutions else {}),
            },
            "scaler": {"mean": self.x_mean.tolist(), "scale": self.x_scale.tolist()},
            "target": {"mean": self.y_mean, "scale": self.y_scale},
            "model": self.model.to_json(),
            "training_data": {
                "sha256": self.data_sha256,
                "supernet_sha256": self.supernet_sha256,
                "target": self.target,
            },
            "report": self.report.to_json() if self.report is not None else None,
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the predictor as JSON, atomically."""
        data = json.dumps(self.to_json(), allow_nan=False, separators=(",", ":")).encode()
        atomic_write_bytes(path, data)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> AccuracyPredictor:
        """Read a predictor written by ``save``; ``ValueError`` naming the file if it is not a valid one."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"{path}: no such accuracy predictor file")
        try:
            doc = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: not valid JSON ({exc})") from exc
        try:
            return cls.from_json(doc)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc

    @classmethod
    def from_json(cls, doc: Any) -> AccuracyPredictor:
        """Parse the ``to_json`` document, checking format, feature spec and array shapes."""
        if not isinstance(doc, dict):
            raise ValueError(f"an accuracy predictor is a JSON object, got {type(doc).__name__}")
        if doc.get("format") != PREDICTOR_FORMAT:
            raise ValueError(f"format is {doc.get('format')!r}, expected {PREDICTOR_FORMAT!r}")
        missing = [k for k in ("feature_spec", "scaler", "target", "model") if k not in doc]
        if missing:
            raise ValueError(f"missing key(s) {missing}")
        spec = doc["feature_spec"]
        if (
            not isinstance(spec, dict)
            or spec.get("version") != FEATURE_VERSION
            or spec.get("names") != list(FEATURE_NAMES)
        ):
            raise ValueError(
                f"its feature spec differs from this version's (feature version {FEATURE_VERSION}, "
                f"{len(FEATURE_NAMES)} features); refit it with `easnet accuracy-predictor fit`"
            )
        runs = spec.get("run_resolutions", [])
        if not isinstance(runs, list) or not all(
            isinstance(r, list) and len(r) == 2 and all(isinstance(v, int) and v > 0 for v in r) for r in runs
        ):
            raise ValueError(f"feature_spec.run_resolutions must be [[H, W], ...] of positive ints, got {runs!r}")
        scaler, target = doc["scaler"], doc["target"]
        if not isinstance(scaler, dict) or not isinstance(target, dict):
            raise ValueError("scaler and target must be objects")
        model = model_from_json(doc["model"])
        report = doc.get("report")
        training = doc.get("training_data") or {}
        return cls(
            model=model,
            x_mean=array(scaler.get("mean"), "scaler.mean", 1),
            x_scale=array(scaler.get("scale"), "scaler.scale", 1),
            y_mean=number(target.get("mean"), "target.mean"),
            y_scale=number(target.get("scale"), "target.scale"),
            data_sha256=str(training.get("sha256", "")) if isinstance(training, dict) else "",
            report=PredictorReport.from_json(report) if report is not None else None,
            supernet_sha256=str(training.get("supernet_sha256", "")) if isinstance(training, dict) else "",
            target=str(training.get("target", "")) if isinstance(training, dict) else "",
            resolutions=tuple((int(h), int(w)) for h, w in runs),
        )

    @classmethod
    def open(cls, path: str | os.PathLike[str] | None = None) -> AccuracyPredictor:
        """The predictor in ``path`` (``load``), or the shipped one (``default``) when ``path`` is None."""
        return cls.load(path) if path is not None else cls.default()

    @classmethod
    def for_objective(cls, objective: str = "epe") -> AccuracyPredictor:
        """The shipped predictor of ``objective`` (``accuracy_target.OBJECTIVES``): ``epe`` the default one, the
        others ``accuracy_predictor_<objective>.json`` beside it."""
        from easnet_search.search import predictor
        from easnet_search.search.accuracy_target import OBJECTIVES

        if objective not in OBJECTIVES:
            raise ValueError(f"unknown objective {objective!r}; accepted: {', '.join(OBJECTIVES)}")
        if objective == "epe":
            return cls.default()
        path = Path(predictor.DEFAULT_PATH).with_name(f"accuracy_predictor_{objective}.json")
        if not path.is_file():
            raise ValueError(
                f"no {objective} predictor shipped at {path}; fit one with `easnet accuracy-predictor fit --data "
                f"easnet_search/data/accuracy_real_pairs.csv --target {OBJECTIVES[objective]} -o {path}`"
            )
        st = path.stat()
        key = (str(path), st.st_mtime_ns, st.st_size)
        if _OBJECTIVE.get(objective, (None,))[0] != key:
            _OBJECTIVE[objective] = (key, cls.load(path))
        return _OBJECTIVE[objective][1]  # type: ignore[no-any-return]

    @classmethod
    def default(cls) -> AccuracyPredictor:
        """The predictor shipped in ``easnet_search/assets/accuracy_predictor.json``."""
        # looked up on the package at call time: ``easnet_search.search.predictor.DEFAULT_PATH`` is the public
        # name, and setting it there (as tests and callers do) must redirect this
        from easnet_search.search import predictor

        path = Path(predictor.DEFAULT_PATH)
        try:
            st = path.stat()
        except OSError:
            st = None
        if st is None or not path.is_file():
            raise ValueError(
                f"no accuracy predictor shipped at {path}; fit one with `easnet accuracy-predictor fit` "
                "(it reads easnet_search/data/accuracy.csv, written by `easnet accuracy-dataset`)"
            )
        # one object per file version: the stored fronts' index is kept per predictor object, so repeated
        # lookups from Python neither re-read the file nor re-hash the predictor
        key = (str(path), st.st_mtime_ns, st.st_size)
        if _DEFAULT[0] != key or _DEFAULT[1] is None:
            _DEFAULT[:] = [key, cls.load(path)]
        return _DEFAULT[1]  # type: ignore[return-value]


#: the ``at`` views of each predictor, by resolution
_BOUND: weakref.WeakKeyDictionary[AccuracyPredictor, dict[tuple[int, int], AccuracyPredictor]] = (
    weakref.WeakKeyDictionary()
)
#: (file key, predictor) of the last ``AccuracyPredictor.default()``
_DEFAULT: list[Any] = [None, None]
#: objective -> (file key, predictor) of ``AccuracyPredictor.for_objective``
_OBJECTIVE: dict[str, tuple[Any, Any]] = {}
