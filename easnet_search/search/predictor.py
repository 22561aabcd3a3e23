"""The accuracy predictor: predicted EPE (px) of a sub-network from its encoding, fitted on measured sub-networks.

``fit`` reads the accuracy dataset (``easnet accuracy-dataset``), holds out a fixed 20 % split, compares a few
scikit-learn models by cross-validation on the rest, keeps the best one whose parameters are plain arrays
(ridge, RBF kernel ridge, RBF SVR, MLP; gradient boosting is scored for reference only) and reports it on the
held-out split next to the "rank by FLOPs" baseline. The model is saved as JSON (never pickled) and predicts with
numpy alone, so loading and predicting need no scikit-learn.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from easnet_search.arch import Arch
from easnet_search.io import atomic_write_bytes
from easnet_search.search.encoding import (
    FEATURE_NAMES,
    FEATURE_VERSION,
    REFERENCE_RESOLUTION,
    arch_flops,
    features,
    features_genes,
)

log = logging.getLogger(__name__)

PREDICTOR_FORMAT = "easnet-accuracy-predictor/1"
PACKAGE_DIR = Path(__file__).resolve().parent.parent
DEFAULT_DATA = PACKAGE_DIR / "data" / "accuracy.csv"
DEFAULT_PATH = PACKAGE_DIR / "assets" / "accuracy_predictor.json"
#: the quality bar of the shipped predictor (held-out Kendall tau, and better than ranking by FLOPs)
TAU_BAR = 0.7
TEST_FRACTION = 0.2
MIN_ROWS = 10
MODEL_KINDS: tuple[str, ...] = ("linear", "rbf_kernel", "mlp")
ACTIVATIONS: tuple[str, ...] = ("relu", "tanh", "identity", "logistic")


# data ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AccuracyData:
    """Measured sub-networks: one canonical arch per row with its mean EPE (px)."""

    archs: tuple[Arch, ...]
    epe: np.ndarray
    sha256: str
    path: str


def read_accuracy_csv(path: str | os.PathLike[str]) -> AccuracyData:
    """Read an accuracy CSV (columns ``arch`` and ``epe`` at least); duplicate archs are averaged."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(
            f"{path}: no such accuracy dataset (write one with `easnet accuracy-dataset`; expected a CSV with "
            "columns arch,arch_id,source,epe,d1,bad3,seconds)"
        )
    raw = path.read_bytes()
    reader = csv.DictReader(raw.decode("utf-8").splitlines())
    missing = [c for c in ("arch", "epe") if c not in (reader.fieldnames or [])]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing}; the header must contain arch and epe")
    sums: dict[Arch, list[float]] = {}
    for line, row in enumerate(reader, start=2):
        try:
            arch = Arch.from_json(row["arch"] or "")
        except ValueError as exc:
            raise ValueError(f"{path}:{line}: bad arch: {exc}") from exc
        try:
            epe = float(row["epe"] or "")
        except ValueError as exc:
            raise ValueError(f"{path}:{line}: epe {row['epe']!r} is not a number") from exc
        if not math.isfinite(epe) or epe < 0:
            raise ValueError(f"{path}:{line}: epe must be a finite number >= 0, got {epe}")
        sums.setdefault(arch.canonical(), []).append(epe)
    if len(sums) < MIN_ROWS:
        raise ValueError(f"{path}: {len(sums)} distinct sub-networks; fitting needs at least {MIN_ROWS}")
    dupes = sum(len(v) > 1 for v in sums.values())
    if dupes:
        log.info("%s: %d sub-networks appear more than once; their EPEs are averaged", path, dupes)
    archs = tuple(sums)
    epe_arr = np.array([float(np.mean(sums[a])) for a in archs])
    return AccuracyData(archs, epe_arr, hashlib.sha256(raw).hexdigest(), str(path))


# metrics ------------------------------------------------------------------------------------------
def _rank_metrics(pred: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(RMSE, Kendall tau, Spearman rho) of predictions against targets (0 correlation if either is constant)."""
    from scipy.stats import kendalltau, spearmanr

    rmse = float(np.sqrt(np.mean((pred - y) ** 2)))
    if np.ptp(pred) == 0 or np.ptp(y) == 0:
        return rmse, 0.0, 0.0
    return rmse, float(kendalltau(pred, y).statistic), float(spearmanr(pred, y).statistic)


@dataclass(frozen=True)
class ModelScore:
    """Cross-validated score of one candidate model on the training split."""

    name: str
    rmse: float
    kendall_tau: float
    #: whether its parameters serialize to arrays (only those can be chosen)
    serializable: bool

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {
            "name": self.name,
            "rmse": self.rmse,
            "kendall_tau": self.kendall_tau,
            "serializable": self.serializable,
        }


@dataclass(frozen=True)
class PredictorReport:
    """How well the fitted predictor ranks the held-out split, next to ranking by FLOPs."""

    model: str
    seed: int
    n_train: int
    n_test: int
    rmse: float
    kendall_tau: float
    spearman_rho: float
    flops_rmse: float
    flops_kendall_tau: float
    flops_spearman_rho: float
    cv: tuple[ModelScore, ...] = field(default_factory=tuple)

    @property
    def meets_bar(self) -> bool:
        """Held-out Kendall tau >= 0.7 and better than the FLOPs ranking (tau and rho)."""
        return (
            self.kendall_tau >= TAU_BAR
            and self.kendall_tau > self.flops_kendall_tau
            and self.spearman_rho > self.flops_spearman_rho
        )

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (with ``meets_bar``)."""
        return {
            "model": self.model,
            "seed": self.seed,
            "n_train": self.n_train,
            "n_test": self.n_test,
            "rmse": self.rmse,
            "kendall_tau": self.kendall_tau,
            "spearman_rho": self.spearman_rho,
            "flops_rmse": self.flops_rmse,
            "flops_kendall_tau": self.flops_kendall_tau,
            "flops_spearman_rho": self.flops_spearman_rho,
            "meets_bar": self.meets_bar,
            "cv": [s.to_json() for s in self.cv],
        }

    @classmethod
    def from_json(cls, data: Any, where: str = "report") -> PredictorReport:
        """Parse ``to_json`` output; ``ValueError`` naming ``where`` on bad input."""
        if not isinstance(data, dict):
            raise ValueError(f"{where}: must be an object")
        try:
            cv = tuple(
                ModelScore(str(s["name"]), float(s["rmse"]), float(s["kendall_tau"]), bool(s["serializable"]))
                for s in data.get("cv", [])
            )
            return cls(
                model=str(data["model"]),
                seed=int(data["seed"]),
                n_train=int(data["n_train"]),
                n_test=int(data["n_test"]),
                rmse=float(data["rmse"]),
                kendall_tau=float(data["kendall_tau"]),
                spearman_rho=float(data["spearman_rho"]),
                flops_rmse=float(data["flops_rmse"]),
                flops_kendall_tau=float(data["flops_kendall_tau"]),
                flops_spearman_rho=float(data["flops_spearman_rho"]),
                cv=cv,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where}: malformed report ({type(exc).__name__}: {exc})") from exc

    def summary(self) -> str:
        """A few human-readable lines."""
        lines = [
            f"model {self.model} (seed {self.seed}, {self.n_train} train / {self.n_test} held out)",
            f"  predictor   RMSE {self.rmse:.4f} px  Kendall tau {self.kendall_tau:.3f}  Spearman rho {self.spearman_rho:.3f}",
            f"  FLOPs rank  RMSE {self.flops_rmse:.4f} px  Kendall tau {self.flops_kendall_tau:.3f}  "
            f"Spearman rho {self.flops_spearman_rho:.3f}",
            f"  bar (tau >= {TAU_BAR} and better than FLOPs): {'met' if self.meets_bar else 'NOT met'}",
            "  cross-validation on the training split:",
        ]
        for s in self.cv:
            note = "" if s.serializable else "  (reference only: not serializable)"
            lines.append(f"    {s.name:<13} RMSE {s.rmse:.4f}  tau {s.kendall_tau:.3f}{note}")
        return "\n".join(lines)


# numpy models -------------------------------------------------------------------------------------
def _act(name: str, x: np.ndarray) -> np.ndarray:
    if name == "relu":
        return np.maximum(x, 0.0)
    if name == "tanh":
        return np.tanh(x)
    if name == "logistic":
        return 1.0 / (1.0 + np.exp(-x))
    return x


def _model_predict(model: dict[str, Any], x: np.ndarray) -> np.ndarray:
    """Evaluate a serialized model on standardized features ``x`` ``[N, F]`` (standardized targets)."""
    kind = model["kind"]
    if kind == "linear":
        return x @ model["coef"] + model["intercept"]
    if kind == "rbf_kernel":
        centers = model["centers"]
        d2 = (x * x).sum(1)[:, None] + (centers * centers).sum(1)[None, :] - 2.0 * x @ centers.T
        return np.exp(-model["gamma"] * np.maximum(d2, 0.0)) @ model["dual_coef"] + model["intercept"]
    if kind == "mlp":
        h = x
        n = len(model["coefs"])
        for i, (w, b) in enumerate(zip(model["coefs"], model["intercepts"])):
            h = h @ w + b
            if i < n - 1:
                h = _act(model["activation"], h)
        return h[:, 0]
    raise ValueError(f"unknown model kind {kind!r}; known kinds: {list(MODEL_KINDS)}")


def _serialize(estimator: Any) -> dict[str, Any]:
    """The array parameters of a fitted scikit-learn estimator as a model dict (``_model_predict`` form)."""
    from sklearn.kernel_ridge import KernelRidge
    from sklearn.linear_model import Ridge, RidgeCV
    from sklearn.model_selection import GridSearchCV
    from sklearn.neural_network import MLPRegressor
    from sklearn.svm import SVR

    if isinstance(estimator, GridSearchCV):
        estimator = estimator.best_estimator_
    if isinstance(estimator, (Ridge, RidgeCV)):
        return {"kind": "linear", "coef": np.asarray(estimator.coef_, float), "intercept": float(estimator.intercept_)}
    if isinstance(estimator, KernelRidge) and estimator.kernel == "rbf":
        return {
            "kind": "rbf_kernel",
            "gamma": float(estimator.gamma),
            "centers": np.asarray(estimator.X_fit_, float),
            "dual_coef": np.asarray(estimator.dual_coef_, float).reshape(-1),
            "intercept": 0.0,
        }
    if isinstance(estimator, SVR) and estimator.kernel == "rbf":
        return {
            "kind": "rbf_kernel",
            "gamma": float(estimator._gamma),
            "centers": np.asarray(estimator.support_vectors_, float),
            "dual_coef": np.asarray(estimator.dual_coef_, float).reshape(-1),
            "intercept": float(np.asarray(estimator.intercept_).reshape(-1)[0]),
        }
    if isinstance(estimator, MLPRegressor):
        return {
            "kind": "mlp",
            "activation": str(estimator.activation),
            "coefs": [np.asarray(w, float) for w in estimator.coefs_],
            "intercepts": [np.asarray(b, float) for b in estimator.intercepts_],
        }
    raise ValueError(f"cannot serialize a {type(estimator).__name__} to arrays")


def _candidates(seed: int, n_features: int) -> dict[str, tuple[Callable[[], Any], bool]]:
    """name -> (estimator factory, serializable) of the models compared by cross-validation."""
    from sklearn.ensemble import GradientBoostingRegressor
    from sklearn.kernel_ridge import KernelRidge
    from sklearn.linear_model import RidgeCV
    from sklearn.model_selection import GridSearchCV
    from sklearn.neural_network import MLPRegressor
    from sklearn.svm import SVR

    gammas = [g / n_features for g in (0.1, 0.3, 1.0, 3.0)]
    return {
        "ridge": (lambda: RidgeCV(alphas=np.logspace(-3, 3, 13)), True),
        "kernel_ridge": (
            lambda: GridSearchCV(KernelRidge(kernel="rbf"), {"alpha": [1e-3, 1e-2, 1e-1, 1.0], "gamma": gammas}, cv=3),
            True,
        ),
        "svr": (
            lambda: GridSearchCV(
                SVR(kernel="rbf"), {"C": [1.0, 10.0, 100.0], "gamma": gammas, "epsilon": [0.05]}, cv=3
            ),
            True,
        ),
        "mlp": (
            lambda: MLPRegressor(
                hidden_layer_sizes=(64, 32), solver="lbfgs", alpha=1.0, max_iter=1000, random_state=seed
            ),
            True,
        ),
        "gradient_boosting": (
            lambda: GradientBoostingRegressor(n_estimators=200, max_depth=3, learning_rate=0.05, random_state=seed),
            False,
        ),
    }


CANDIDATE_NAMES: tuple[str, ...] = ("ridge", "kernel_ridge", "svr", "mlp", "gradient_boosting")


# the predictor ------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class AccuracyPredictor:
    """Predicted EPE (px, lower is better) of sub-networks; ``predict`` uses numpy only."""

    model: dict[str, Any]
    x_mean: np.ndarray
    x_scale: np.ndarray
    y_mean: float
    y_scale: float
    data_sha256: str = ""
    report: PredictorReport | None = None

    def __post_init__(self) -> None:
        n = len(FEATURE_NAMES)
        if self.x_mean.shape != (n,) or self.x_scale.shape != (n,):
            raise ValueError(f"scaler must have {n} entries (one per feature), got {self.x_mean.shape}")
        if not (np.all(np.isfinite(self.x_mean)) and np.all(np.isfinite(self.x_scale)) and np.all(self.x_scale > 0)):
            raise ValueError("scaler means must be finite and scales finite and > 0")
        if not (math.isfinite(self.y_mean) and math.isfinite(self.y_scale) and self.y_scale > 0):
            raise ValueError(f"target scaling must be finite with scale > 0, got {self.y_mean}, {self.y_scale}")
        _check_model(self.model, n)

    def predict(self, archs: Sequence[Arch]) -> np.ndarray:
        """``[N]`` predicted EPE (px) of ``archs``."""
        if len(archs) == 0:
            return np.zeros(0)
        return self._predict_features(features(archs))

    def predict_genes(self, g: np.ndarray) -> np.ndarray:
        """``[N]`` predicted EPE (px) of gene rows ``[N, 37]`` (``easnet_search.search.encoding``), the search's path."""
        return self._predict_features(features_genes(g))

    def _predict_features(self, x: np.ndarray) -> np.ndarray:
        return _model_predict(self.model, (x - self.x_mean) / self.x_scale) * self.y_scale + self.y_mean

    def __call__(self, archs: Sequence[Arch]) -> np.ndarray:
        """Same as ``predict``."""
        return self.predict(archs)

    # persistence ------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The JSON document ``save`` writes."""
        model = {k: _to_list(v) for k, v in self.model.items()}
        return {
            "format": PREDICTOR_FORMAT,
            "feature_spec": {
                "version": FEATURE_VERSION,
                "names": list(FEATURE_NAMES),
                "reference_resolution": list(REFERENCE_RESOLUTION),
            },
            "scaler": {"mean": self.x_mean.tolist(), "scale": self.x_scale.tolist()},
            "target": {"mean": self.y_mean, "scale": self.y_scale},
            "model": model,
            "training_data": {"sha256": self.data_sha256},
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
        scaler, target = doc["scaler"], doc["target"]
        if not isinstance(scaler, dict) or not isinstance(target, dict):
            raise ValueError("scaler and target must be objects")
        model = doc["model"]
        if not isinstance(model, dict) or "kind" not in model:
            raise ValueError("model must be an object with a 'kind'")
        report = doc.get("report")
        training = doc.get("training_data") or {}
        return cls(
            model=_model_from_json(model),
            x_mean=_array(scaler.get("mean"), "scaler.mean", 1),
            x_scale=_array(scaler.get("scale"), "scaler.scale", 1),
            y_mean=_number(target.get("mean"), "target.mean"),
            y_scale=_number(target.get("scale"), "target.scale"),
            data_sha256=str(training.get("sha256", "")) if isinstance(training, dict) else "",
            report=PredictorReport.from_json(report) if report is not None else None,
        )

    @classmethod
    def default(cls) -> AccuracyPredictor:
        """The predictor shipped in ``easnet_search/assets/accuracy_predictor.json``."""
        if not DEFAULT_PATH.is_file():
            raise ValueError(
                f"no accuracy predictor shipped at {DEFAULT_PATH}; fit one with `easnet accuracy-predictor fit` "
                "(it reads easnet_search/data/accuracy.csv, written by `easnet accuracy-dataset`)"
            )
        return cls.load(DEFAULT_PATH)


def _to_list(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, list):
        return [_to_list(x) for x in v]
    return v


def _number(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    return float(v)


def _array(v: Any, name: str, ndim: int) -> np.ndarray:
    def numeric(x: Any) -> bool:
        if isinstance(x, list):
            return all(numeric(y) for y in x)
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    if not isinstance(v, list) or not numeric(v):
        raise ValueError(f"{name} must be a {ndim}-d array of numbers")
    try:
        arr = np.array(v, dtype=float)
    except ValueError as exc:  # ragged
        raise ValueError(f"{name} must be a rectangular {ndim}-d array of numbers") from exc
    if arr.ndim != ndim or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a {ndim}-d array of finite numbers, got shape {list(arr.shape)}")
    return arr


def _model_from_json(m: dict[str, Any]) -> dict[str, Any]:
    kind = m["kind"]
    if kind == "linear":
        return {
            "kind": kind,
            "coef": _array(m.get("coef"), "model.coef", 1),
            "intercept": _number(m.get("intercept"), "model.intercept"),
        }
    if kind == "rbf_kernel":
        return {
            "kind": kind,
            "gamma": _number(m.get("gamma"), "model.gamma"),
            "centers": _array(m.get("centers"), "model.centers", 2),
            "dual_coef": _array(m.get("dual_coef"), "model.dual_coef", 1),
            "intercept": _number(m.get("intercept"), "model.intercept"),
        }
    if kind == "mlp":
        coefs, intercepts = m.get("coefs"), m.get("intercepts")
        if not isinstance(coefs, list) or not isinstance(intercepts, list) or len(coefs) != len(intercepts):
            raise ValueError("model.coefs and model.intercepts must be lists of equal length")
        return {
            "kind": kind,
            "activation": m.get("activation"),
            "coefs": [_array(w, f"model.coefs[{i}]", 2) for i, w in enumerate(coefs)],
            "intercepts": [_array(b, f"model.intercepts[{i}]", 1) for i, b in enumerate(intercepts)],
        }
    raise ValueError(f"unknown model kind {kind!r}; known kinds: {list(MODEL_KINDS)}")


def _check_model(m: dict[str, Any], n_features: int) -> None:
    """``ValueError`` if the model's array shapes do not fit ``n_features`` inputs and one output."""
    kind = m.get("kind")
    if kind == "linear":
        if m["coef"].shape != (n_features,):
            raise ValueError(f"model.coef must have {n_features} entries, got {list(m['coef'].shape)}")
    elif kind == "rbf_kernel":
        c, d = m["centers"], m["dual_coef"]
        if c.ndim != 2 or c.shape[1] != n_features or d.shape != (c.shape[0],) or c.shape[0] == 0:
            raise ValueError(
                f"model.centers must be [M, {n_features}] and model.dual_coef [M], got {list(c.shape)} and {list(d.shape)}"
            )
        if m["gamma"] <= 0:
            raise ValueError(f"model.gamma must be > 0, got {m['gamma']}")
    elif kind == "mlp":
        if m.get("activation") not in ACTIVATIONS:
            raise ValueError(f"model.activation must be one of {list(ACTIVATIONS)}, got {m.get('activation')!r}")
        width = n_features
        if not m["coefs"]:
            raise ValueError("model.coefs must hold at least one layer")
        for i, (w, b) in enumerate(zip(m["coefs"], m["intercepts"])):
            if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
                raise ValueError(
                    f"model layer {i}: weight {list(w.shape)} / bias {list(b.shape)} do not chain from {width}"
                )
            width = w.shape[1]
        if width != 1:
            raise ValueError(f"the model's last layer must have 1 output, got {width}")
    else:
        raise ValueError(f"unknown model kind {kind!r}; known kinds: {list(MODEL_KINDS)}")


# fitting ------------------------------------------------------------------------------------------
def _split(n: int, seed: int, test_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Fixed train / held-out indices for ``seed``."""
    perm = np.random.default_rng(seed).permutation(n)
    n_test = max(2, int(round(test_fraction * n)))
    return np.sort(perm[n_test:]), np.sort(perm[:n_test])


def fit(
    csv_path: str | os.PathLike[str] = DEFAULT_DATA,
    seed: int = 0,
    models: Sequence[str] | None = None,
    test_fraction: float = TEST_FRACTION,
) -> tuple[AccuracyPredictor, PredictorReport]:
    """Fit the predictor on an accuracy CSV; the chosen model and its held-out report (see the module docstring)."""
    names = tuple(models) if models is not None else CANDIDATE_NAMES
    unknown = [m for m in names if m not in CANDIDATE_NAMES]
    if unknown or not names:
        raise ValueError(f"unknown model(s) {unknown}; choose from {list(CANDIDATE_NAMES)}")
    if not 0.0 < test_fraction < 0.5:
        raise ValueError(f"test_fraction must be in (0, 0.5), got {test_fraction}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    data = read_accuracy_csv(csv_path)
    from threadpoolctl import threadpool_limits  # a scikit-learn dependency

    # one BLAS thread: these matrices are small, and threads make lbfgs many times slower on a busy machine
    with threadpool_limits(1), warnings.catch_warnings():
        from sklearn.exceptions import ConvergenceWarning

        warnings.simplefilter("ignore", ConvergenceWarning)
        return _fit(data, int(seed), names, test_fraction)


def _fit(
    data: AccuracyData, seed: int, names: tuple[str, ...], test_fraction: float
) -> tuple[AccuracyPredictor, PredictorReport]:
    """``fit`` on parsed data."""
    from sklearn.model_selection import KFold

    x_all = features(data.archs)
    y_all = data.epe
    train, test = _split(len(y_all), seed, test_fraction)

    x_mean = x_all[train].mean(0)
    x_scale = x_all[train].std(0)
    x_scale = np.where(x_scale > 1e-12, x_scale, 1.0)
    y_mean = float(y_all[train].mean())
    y_scale = float(y_all[train].std()) or 1.0
    xs = (x_all - x_mean) / x_scale
    ys = (y_all - y_mean) / y_scale

    factories = _candidates(seed, x_all.shape[1])
    folds = min(5, len(train) // 4)
    if folds < 2:
        raise ValueError(f"{data.path}: too few rows for cross-validation ({len(train)} in the training split)")
    kfold = KFold(folds, shuffle=True, random_state=seed)
    scores = []
    for name in names:
        make, serializable = factories[name]
        pred = np.empty(len(train))
        for tr, va in kfold.split(train):
            est = make().fit(xs[train[tr]], ys[train[tr]])
            pred[va] = est.predict(xs[train[va]])
        rmse, tau, _rho = _rank_metrics(pred * y_scale + y_mean, y_all[train])
        scores.append(ModelScore(name, rmse, tau, serializable))
        log.info("cv %s: RMSE %.4f tau %.3f", name, rmse, tau)
    usable = [s for s in scores if s.serializable]
    if not usable:
        raise ValueError(
            f"models {list(names)} include no serializable one ({[n for n in CANDIDATE_NAMES if factories[n][1]]})"
        )
    best = max(usable, key=lambda s: (s.kendall_tau, -s.rmse))
    estimator = factories[best.name][0]().fit(xs[train], ys[train])
    model = _serialize(estimator)

    predictor = AccuracyPredictor(model, x_mean, x_scale, y_mean, y_scale, data.sha256)
    pred_test = predictor.predict([data.archs[i] for i in test])
    rmse, tau, rho = _rank_metrics(pred_test, y_all[test])

    flops = np.array([arch_flops(a, REFERENCE_RESOLUTION) for a in data.archs], dtype=float) / 1e9
    slope, intercept = np.polyfit(flops[train], y_all[train], 1)
    f_rmse, _, _ = _rank_metrics(slope * flops[test] + intercept, y_all[test])
    _, f_tau, f_rho = _rank_metrics(-flops[test], y_all[test])

    report = PredictorReport(
        model=best.name,
        seed=seed,
        n_train=len(train),
        n_test=len(test),
        rmse=rmse,
        kendall_tau=tau,
        spearman_rho=rho,
        flops_rmse=f_rmse,
        flops_kendall_tau=f_tau,
        flops_spearman_rho=f_rho,
        cv=tuple(scores),
    )
    if not report.meets_bar:
        log.warning("the accuracy predictor misses the bar: %s", report.summary().splitlines()[3].strip())
    return AccuracyPredictor(model, x_mean, x_scale, y_mean, y_scale, data.sha256, report), report
