"""Training: loss, progressive-shrinking stages, the training loop and checkpoints."""

from easnet_search.train.adapt import AdaptConfig
from easnet_search.train.checkpoint_eval import EvalConfig
from easnet_search.train.loss import multiscale_loss
from easnet_search.train.stages import STAGE_ORDER, StageConfig, paper_stages, sample_stage_arch, scaled_stages
from easnet_search.train.trainer import TrainConfig, TrainResult, train

__all__ = [
    "STAGE_ORDER",
    "AdaptConfig",
    "EvalConfig",
    "StageConfig",
    "TrainConfig",
    "TrainResult",
    "multiscale_loss",
    "paper_stages",
    "sample_stage_arch",
    "scaled_stages",
    "train",
]
