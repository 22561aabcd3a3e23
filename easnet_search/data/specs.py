"""Dataset specs (``sceneflow-sample[:<path>]``, ``real-pairs[:<path>]``, ``synthetic[:<length>]``,
``synthetic-objects[:<length>]``, ``<name>:<root>``) and their registry."""

from __future__ import annotations

from collections.abc import Callable

from torch.utils.data import Dataset

from easnet_search.data.datasets import KITTI2012, KITTI2015, SceneFlow, SceneFlowSample, Sintel, StereoFolder
from easnet_search.data.real_pairs import RealPairs
from easnet_search.data.synth_objects import ObjectStereo
from easnet_search.data.synthetic import SyntheticStereo

__all__ = ["DATASETS", "make_dataset"]

#: scenes and (H, W) of the spec ``synthetic`` (``synthetic:<length>`` overrides the length)
SYNTHETIC_LENGTH = 1000
SYNTHETIC_SIZE = (288, 576)


def _synthetic_kind(name: str, cls: Callable[..., Dataset]) -> Callable[[str | None], Dataset]:
    """The factory of a synthetic world's spec: ``name`` or ``name:<length>``, scenes at ``SYNTHETIC_SIZE``."""

    def make(arg: str | None) -> Dataset:
        if arg is None:
            return cls(SYNTHETIC_LENGTH, size=SYNTHETIC_SIZE)
        try:
            length = int(arg)
        except ValueError:
            raise ValueError(f"dataset spec '{name}:{arg}': expected '{name}' or '{name}:<length>'") from None
        return cls(length, size=SYNTHETIC_SIZE)

    return make


_synthetic = _synthetic_kind("synthetic", SyntheticStereo)


def _rooted(name: str, cls: Callable[[str], Dataset]) -> Callable[[str | None], Dataset]:
    def make(arg: str | None) -> Dataset:
        if not arg:
            raise ValueError(f"dataset spec {name!r} needs a root folder: '{name}:<root>'")
        return cls(arg)

    return make


#: spec name -> factory taking the part after the first ':' (None when absent)
DATASETS: dict[str, Callable[[str | None], Dataset]] = {
    "sceneflow-sample": lambda arg: SceneFlowSample(arg or None),
    "real-pairs": lambda arg: RealPairs(arg or None),
    "synthetic": _synthetic,
    "synthetic-objects": _synthetic_kind("synthetic-objects", ObjectStereo),
    "sceneflow": _rooted("sceneflow", SceneFlow),
    "kitti2012": _rooted("kitti2012", KITTI2012),
    "kitti2015": _rooted("kitti2015", KITTI2015),
    "sintel": _rooted("sintel", Sintel),
    "folder": _rooted("folder", StereoFolder),
}


def make_dataset(spec: str) -> Dataset:
    """A dataset from a spec: ``sceneflow-sample[:<path>]``, ``real-pairs[:<path>]``, ``synthetic[:<length>]`` or
    ``<name>:<root>`` with name in sceneflow, kitti2012, kitti2015, sintel, folder (defaults for the other options)."""
    name, sep, arg = spec.partition(":")
    factory = DATASETS.get(name.strip().lower())
    if factory is None:
        raise ValueError(f"unknown dataset {name!r} in spec {spec!r}; known: {', '.join(sorted(DATASETS))}")
    return factory(arg if sep else None)
