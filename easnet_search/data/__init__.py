"""Stereo data: file readers, dataset classes, a synthetic generator with exact ground truth, augmentation."""

from easnet_search.data.augment import EvalTransform, TrainAugment, denormalize, normalize
from easnet_search.data.datasets import (
    KITTI2012,
    KITTI2015,
    Interleaved,
    SceneFlow,
    SceneFlowSample,
    Sintel,
    StereoDataset,
    StereoFolder,
    default_sample_path,
)
from easnet_search.data.readers import (
    read_disparity,
    read_image,
    read_kitti_disparity,
    read_pfm,
    read_sintel_disparity,
    write_pfm,
)
from easnet_search.data.real_pairs import (
    RealPair,
    RealPairDamaged,
    RealPairs,
    RealPairsError,
    RealPairsMissing,
    default_real_pairs_path,
    load_real_pairs,
)
from easnet_search.data.specs import DATASETS, make_dataset
from easnet_search.data.synthetic import MIN_DISP, SyntheticSample, SyntheticStereo, load_photo_textures

__all__ = [
    "DATASETS",
    "KITTI2012",
    "Interleaved",
    "KITTI2015",
    "MIN_DISP",
    "RealPair",
    "RealPairDamaged",
    "RealPairs",
    "RealPairsError",
    "RealPairsMissing",
    "EvalTransform",
    "SceneFlow",
    "SceneFlowSample",
    "Sintel",
    "StereoDataset",
    "StereoFolder",
    "SyntheticSample",
    "SyntheticStereo",
    "TrainAugment",
    "default_real_pairs_path",
    "default_sample_path",
    "denormalize",
    "load_photo_textures",
    "load_real_pairs",
    "make_dataset",
    "normalize",
    "read_disparity",
    "read_image",
    "read_kitti_disparity",
    "read_pfm",
    "read_sintel_disparity",
    "write_pfm",
]
