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
from easnet_search.ops.disparity import resize, upsample_disparity
from easnet_search.stereo import (
    StereoNet,
    StereoTrace,
    as_input,
    check_pair,
    check_resolution,
    format_resolution,
    parse_resolution,
    trace_inputs,
)

SUBNET_FORMAT = "easnet-subnet/1"


class EASNetSubnet(StereoNet):
    """One sub-network of EASNet as an ordinary static ``nn.Module``: ``sub(left, right)``.

    With a ``run_resolution`` (the search's choice below a camera's resolution), an eval pass of another size
    resizes the pair to it, runs there, and returns the disparity resized back to the input's size with its values
    rescaled: the deployed network takes the camera's pair and gives the camera's disparity, and its ONNX and
    OpenVINO graphs hold the resizes."""

    def __init__(
        self, arch: Arch, features: Features | None = None, run_resolution: tuple[int, int] | None = None
    ) -> None:
        super().__init__()
        self.arch = arch
        self.features = features if features is not None else _empty_features(arch)
        self._init_head(arch.s, arch.r)  # only the refinement stages it runs
        self.run_resolution = None if run_resolution is None else check_resolution(tuple(run_resolution))

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor | list[torch.Tensor]:
        """Eval: disparity ``[B, H, W]`` at the input's size; train: its outputs (the pyramid, then the refinements
        it has) at the input's size."""
        run = self.run_resolution
        if run is None or self.training or tuple(left.shape[-2:]) == run:
            return self._run(left, right, self.features, self.arch.r)
        check_pair(left, right)
        size = (int(left.size(-2)), int(left.size(-1)))
        disp = self._run(resize(as_input(left), run), resize(as_input(right), run), self.features, self.arch.r)
        return upsample_disparity(disp.unsqueeze(1), size)[:, 0]  # type: ignore[union-attr]  # no ONNX If

    def running_at(self, resolution: tuple[int, int] | None) -> EASNetSubnet:
        """This sub-network (sharing its weights) taking any input size and running at ``resolution`` (None: at
        the input's own size)."""
        other = copy.copy(self)
        other.run_resolution = None if resolution is None else check_resolution(tuple(resolution))
        return other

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
        # the run resolution is written only when set, so a network running at its input's size keeps its bytes
        run = {} if self.run_resolution is None else {"run_resolution": format_resolution(self.run_resolution)}
        save_weights(self.state_dict(), path, {"format": SUBNET_FORMAT, "arch": json.dumps(self.arch.to_json()), **run})
        config = {"format": SUBNET_FORMAT, "arch": self.arch.to_json(), **run, "weights": path.name}
        atomic_write_bytes(path.with_suffix(".json"), json.dumps(config, indent=2).encode())


def _empty_features(arch: Arch) -> Features:
    units: list[list[MBBlock]] = [[] for _ in range(arch.s)]
    for u, p, i in arch.blocks():
        cin, cout, stride, se = block_io(u, p)
        mid = middle_channels(cin, arch.e[i])
        units[u].append(MBBlock(cin, mid, cout, arch.ks[i], stride, se_channels(mid) if se else None))
    return Features(units)


def load_subnet(path: str | os.PathLike[str]) -> EASNetSubnet:
    """Load a sub-network written by ``EASNetSubnet.save`` (safetensors; its arch and run resolution ride in the
    metadata)."""
    from safetensors.torch import load_file

    path = Path(path)
    meta = read_config(path, SUBNET_FORMAT)
    arch = Arch.from_json(meta["arch"])
    run = meta.get("run_resolution")
    try:
        sub = EASNetSubnet(arch, run_resolution=None if run is None else parse_resolution(run))
    except ValueError as exc:
        raise ValueError(f"{path}: bad run_resolution in its metadata: {exc}") from None
    state = load_file(str(path))
    missing, unexpected = sub.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ValueError(
            f"{path}: not a sub-network of arch {arch.summary()}: missing {missing[:5]}, unexpected {unexpected[:5]}"
        )
    return sub.eval()
