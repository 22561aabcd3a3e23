"""The EASNet supernet: elastic kernel, width, depth and scale over one set of shared weights."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

import torch

from easnet_search.arch import Arch
from easnet_search.io import atomic_write_bytes, load_tensors, read_config, save_weights
from easnet_search.modules.bn_recalibration import recalibrate_bn
from easnet_search.modules.features import ElasticFeatures
from easnet_search.stereo import StereoNet, StereoTrace, trace_inputs
from easnet_search.subnet import EASNetSubnet

SUPERNET_FORMAT = "easnet-supernet/1"
#: BN recalibration batches ``extract`` uses unless told otherwise: the deployment recipe's synthetic batches
DEFAULT_RECALIBRATION_BATCHES = 8


class EASNet(StereoNet):
    """The weight-sharing supernet. ``net(left, right, arch)`` runs sub-network ``arch`` (None: the largest)."""

    def __init__(self) -> None:
        super().__init__()
        self.features = ElasticFeatures()
        self._init_head(4)

    def forward(
        self, left: torch.Tensor, right: torch.Tensor, arch: Arch | None = None
    ) -> torch.Tensor | list[torch.Tensor]:
        """Eval: disparity ``[B, H, W]`` at the input size; train: all outputs the loss needs.

        In train mode both refinement stages always run whatever ``arch.r``: the answers of ``r = 0`` and ``1`` are
        among the outputs the multi-scale loss supervises, and the shared refinement weights keep training.
        """
        arch = _resolve(arch)
        refine = 2 if self.training else arch.r
        return self._run(left, right, lambda x: self.features(x, arch), refine)

    def trace(self, left: torch.Tensor, right: torch.Tensor, arch: Arch | None = None) -> StereoTrace:
        """Every intermediate of one pass of ``arch`` (input size must be a multiple of 48)."""
        arch = _resolve(arch)
        left, right = trace_inputs(left, right)
        return self._trace(left, right, lambda x: self.features(x, arch), arch.r)

    @torch.no_grad()
    def extract(
        self,
        arch: Arch | None = None,
        recalibrate: int | Iterable[tuple[torch.Tensor, torch.Tensor]] | None = DEFAULT_RECALIBRATION_BATCHES,
    ) -> EASNetSubnet:
        """A standalone static sub-network holding only the weights ``arch`` uses, with BN statistics for ``arch``.

        The supernet's own BN statistics describe one sub-network at most (the shipped file stores EASNet-L's), so
        by default the sub-network's are re-estimated on the deployment recipe's built-in synthetic batches
        (``recalibrate`` = their count, 8: about 14 s for EASNet-L and 8 s for EASNet-S on two 2.00 GHz Xeon cores,
        and 5 s more the first time in a process, when the scenes are rendered;
        ``easnet_search.deploy.recalibration_batches``).
        ``recalibrate`` may also be normalised ``(left, right)`` batches to use instead, or ``None`` (or 0) to keep
        the supernet's statistics: for training code, and for timing, where they do not matter.
        """
        arch = _resolve(arch)
        batches = _recalibration_batches(recalibrate)
        sub = EASNetSubnet(arch, self.features.extract(arch))
        sub.aggregation = self.aggregation.extract(arch.s)
        for mine, theirs in zip(sub.refinement, self.refinement):  # the first arch.r stages only
            mine.load_state_dict(theirs.state_dict())
        sub.train(self.training)
        if batches is not None:
            device = next(self.parameters()).device
            # channels-last: 0.7-0.8x the time of the default layout on the 2-core Xeon (BENCHMARKS.md)
            pairs = ((left.to(device), right.to(device)) for left, right in batches)
            recalibrate_bn(sub, pairs, sub.trace, channels_last=True)
        return sub

    def sort_channels_(self) -> None:
        """Sort middle channels of every feature block by importance (before width shrinking)."""
        self.features.sort_channels_()

    # persistence ------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str], dtype: torch.dtype | None = None) -> None:
        """Write the weights (safetensors, optionally cast to ``dtype``) and a JSON config beside them."""
        path = Path(path)
        save_weights(self.state_dict(), path, {"format": SUPERNET_FORMAT}, dtype=dtype)
        config = {"format": SUPERNET_FORMAT, "weights": path.name, "dtype": str(dtype or torch.float32)}
        atomic_write_bytes(path.with_suffix(".json"), json.dumps(config, indent=2).encode())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> EASNet:
        """Load a supernet written by ``save`` (weights become float32)."""
        read_config(path, SUPERNET_FORMAT)
        net = cls()
        _load_strict(net, load_tensors(path), str(path))
        return net.eval()

    @classmethod
    def from_pretrained(cls) -> EASNet:
        """The supernet trained and shipped with the project (no network access)."""
        path = pretrained_path()
        if not path.is_file():
            raise ValueError(f"no shipped supernet in this installation (expected {path})")
        return cls.load(path)

    @classmethod
    def from_reference_checkpoint(cls, path: str | os.PathLike[str]) -> EASNet:
        """Load a state dict in the authors' key naming (safetensors, or their ``torch.save`` checkpoint)."""
        from easnet_search.reference import load_reference_state

        net = cls()
        _load_strict(net, load_reference_state(path), str(path))
        return net.eval()


def pretrained_path() -> Path:
    """Where the shipped supernet weights live inside the package."""
    return Path(__file__).resolve().parent / "assets" / "supernet.safetensors"


def _resolve(arch: Arch | None) -> Arch:
    if arch is None:
        return Arch.largest()
    if not isinstance(arch, Arch):
        raise ValueError(f"arch must be an easnet_search.Arch or None, got {type(arch).__name__}")
    return arch


def _recalibration_batches(
    recalibrate: int | Iterable[tuple[torch.Tensor, torch.Tensor]] | None,
) -> Iterable[tuple[torch.Tensor, torch.Tensor]] | None:
    """``extract``'s ``recalibrate`` argument as batches (None: keep the statistics)."""
    if recalibrate is None:
        return None
    bad_count = isinstance(recalibrate, bool) or (isinstance(recalibrate, int) and recalibrate < 0)
    if bad_count or not isinstance(recalibrate, int | Iterable):
        raise ValueError(
            f"recalibrate must be a batch count >= 0, an iterable of (left, right) batches or None, got {recalibrate!r}"
        )
    if isinstance(recalibrate, int):
        if recalibrate == 0:
            return None
        from easnet_search.deploy import recalibration_batches  # the data tier, only when a sub-network needs it

        return recalibration_batches(recalibrate)
    return recalibrate


def _load_strict(net: EASNet, state: dict[str, torch.Tensor], source: str) -> None:
    own = net.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    bad_shape = [k for k in own if k in state and tuple(own[k].shape) != tuple(state[k].shape)]
    if missing or unexpected or bad_shape:
        raise ValueError(
            f"{source}: not an EASNet supernet state dict: {len(missing)} missing (e.g. {missing[:3]}), "
            f"{len(unexpected)} unexpected (e.g. {unexpected[:3]}), {len(bad_shape)} of wrong shape (e.g. {bad_shape[:3]})"
        )
    net.load_state_dict(state)
