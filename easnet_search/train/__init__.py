"""Training: loss, progressive-shrinking stages, the training loop, checkpoints and BN recalibration."""

from easnet_search.train.bn import recalibrate_bn
from easnet_search.train.loss import multiscale_loss
from easnet_search.train.stages import STAGE_ORDER, StageConfig, paper_stages, sample_stage_arch, scaled_stages
from easnet_search.train.trainer import TrainConfig, TrainResult, train

__all__ = [
    "STAGE_ORDER",
    "StageConfig",
    "TrainConfig",
    "TrainResult",
    "multiscale_loss",
    "paper_stages",
    "recalibrate_bn",
    "sample_stage_arch",
    "scaled_stages",
    "train",
]
