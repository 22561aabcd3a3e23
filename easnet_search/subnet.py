"""A static, extracted EASNet sub-network: plain convs only, no elastic machinery."""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import torch

from easnet_search.arch import Arch
from easnet_search.io import atomic_write_bytes, read_config, save_weights
from easnet_search.layers.conv_bn import fuse_bn_
from easnet_search.layers.mbconv import MBBlock, middle_channels, se_channels
from easnet_search.modules.features import Features, block_io
from easnet_search.stereo import StereoNet, StereoTrace, trace_inputs

SUBNET_FORMAT = "easnet-subnet/1"


class EASNetSubnet(StereoNet):
    """One sub-network of EASNet as an ordinary static ``nn.Module``: ``sub(left, right)``."""

    def __init__(self, arch: Arch, features: Features | None = None) -> None:
        super().__init__()
        self.arch = arch
        self.features = features if features is not None else _empty_features(arch)
        self._init_head(arch.s, arch.r)  # only the refinement stages it runs

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor | list[torch.Tensor]:
        """Eval: disparity ``[B, H, W]``; train: its outputs (the pyramid, then the refinements it has)."""
        return self._run(left, right, self.features, self.arch.r)

    def trace(self, left: torch.Tensor, right: torch.Tensor) -> StereoTrace:
        """Every intermediate of one pass (input size must be a multiple of 48)."""
        left, right = trace_inputs(left, right)
        return self._trace(left, right, self.features, self.arch.r)

    def fuse(self) -> EASNetSubnet:
        """A copy with every BatchNorm folded into its conv, for inference and export."""
        return fuse_bn_(copy.deepcopy(self).eval())

    def num_params(self) -> int:
        """Parameter count (of the unfused network)."""
        return sum(p.numel() for p in self.parameters())

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write ``path`` (safetensors) and ``path`` with ``.json`` (the arch), atomically."""
        path = Path(path)
        save_weights(self.state_dict(), path, {"format": SUBNET_FORMAT, "arch": json.dumps(self.arch.to_json())})
        config = {"format": SUBNET_FORMAT, "arch": self.arch.to_json(), "weights": path.name}
        atomic_write_bytes(path.with_suffix(".json"), json.dumps(config, indent=2).encode())


def _empty_features(arch: Arch) -> Features:
    units: list[list[MBBlock]] = [[] for _ in range(arch.s)]
    for u, p, i in arch.blocks():
        cin, cout, stride, se = block_io(u, p)
        mid = middle_channels(cin, arch.e[i])
        units[u].append(MBBlock(cin, mid, cout, arch.ks[i], stride, se_channels(mid) if se else None))
    return Features(units)


def load_subnet(path: str | os.PathLike[str]) -> EASNetSubnet:
    """Load a sub-network written by ``EASNetSubnet.save`` (safetensors; its arch rides in the metadata)."""
    from safetensors.torch import load_file

    path = Path(path)
    meta = read_config(path, SUBNET_FORMAT)
    arch = Arch.from_json(meta["arch"])
    sub = EASNetSubnet(arch)
    state = load_file(str(path))
    missing, unexpected = sub.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ValueError(
            f"{path}: not a sub-network of arch {arch.summary()}: missing {missing[:5]}, unexpected {unexpected[:5]}"
        )
    return sub.eval()
