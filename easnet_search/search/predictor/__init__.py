"""The accuracy predictor: predicted EPE (px) of a sub-network from its encoding, fitted on measured sub-networks.

``fit`` reads the accuracy dataset (``easnet accuracy-dataset``), holds out a fixed 20 % split, compares a few
scikit-learn models by cross-validation on the rest, keeps the best one whose parameters are plain arrays
(ridge, RBF kernel ridge, RBF SVR, MLP, gradient boosting, the mean of SVR and gradient boosting) and reports it on the
held-out split next to the "rank by FLOPs" baseline. The model is saved as JSON (never pickled) and predicts with
numpy alone, so loading and predicting need no scikit-learn.

Modules: ``runtime`` (``AccuracyPredictor``, numpy only), ``registry`` and ``kinds`` (the model kinds of the file
format), ``dataset`` (the CSV), ``candidates``, ``fitting`` and ``report`` (fitting; they import scikit-learn
lazily, so importing this package does not).
"""

from easnet_search.search.predictor.candidates import CANDIDATE_NAMES, Candidate, candidates
from easnet_search.search.predictor.corrected import CorrectedModel, fit_correction
from easnet_search.search.predictor.dataset import DEFAULT_DATA, MIN_ROWS, PACKAGE_DIR, AccuracyData, read_accuracy_csv
from easnet_search.search.predictor.fitting import TEST_FRACTION, fit, rank_metrics
from easnet_search.search.predictor.kinds import (
    ACTIVATIONS,
    LinearModel,
    MeanModel,
    MlpModel,
    RbfKernelModel,
    TreeEnsembleModel,
)
from easnet_search.search.predictor.registry import (
    MODELS,
    PredictorModel,
    known_kinds,
    model_from_dict,
    model_from_json,
    model_from_sklearn,
    register_model,
)
from easnet_search.search.predictor.report import TAU_BAR, ModelScore, PredictorReport
from easnet_search.search.predictor.runtime import DEFAULT_PATH, PREDICTOR_FORMAT, AccuracyPredictor, PredictorMismatch

#: the kinds registered by this package (``known_kinds()`` also lists kinds registered later)
MODEL_KINDS: tuple[str, ...] = known_kinds()

__all__ = [
    "CorrectedModel",
    "fit_correction",
    "ACTIVATIONS",
    "CANDIDATE_NAMES",
    "DEFAULT_DATA",
    "DEFAULT_PATH",
    "MIN_ROWS",
    "MODELS",
    "MODEL_KINDS",
    "PACKAGE_DIR",
    "PREDICTOR_FORMAT",
    "TAU_BAR",
    "TEST_FRACTION",
    "AccuracyData",
    "AccuracyPredictor",
    "Candidate",
    "LinearModel",
    "MeanModel",
    "MlpModel",
    "ModelScore",
    "PredictorMismatch",
    "PredictorModel",
    "PredictorReport",
    "RbfKernelModel",
    "TreeEnsembleModel",
    "candidates",
    "fit",
    "known_kinds",
    "model_from_dict",
    "model_from_json",
    "model_from_sklearn",
    "rank_metrics",
    "read_accuracy_csv",
    "register_model",
]
