"""The authors' EASNet code (HKBU-HPML/EASNet) for CPU inference, for ``bench/authors.py``: extraction from a git
mirror, import with CPU stand-ins for their CUDA deformable convolution, their sub-networks, plain-conv swaps.

None of their code is copied into this repository: their folder goes on ``sys.path`` at run time.
"""

from __future__ import annotations

import copy
import io
import os
import subprocess
import sys
import tarfile
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn

from easnet_search import Arch
from easnet_search.ops.deform_conv import ModulatedDeformConv2d

#: where ``--extract-to`` finds the bare git mirror of HKBU-HPML/EASNet unless ``--mirror`` names one
MIRROR_ENV = "EASNET_AUTHORS_MIRROR"
#: what ``--extract-to`` takes from their repository (the network code and what documents it)
AUTHORS_PATHS = ("ofa", "benchmark_ofa_stereo.py", "LICENSE", "README.md")


def default_mirror() -> Path | None:
    """The mirror ``$EASNET_AUTHORS_MIRROR`` names, or None."""
    env = os.environ.get(MIRROR_ENV)
    return Path(env).expanduser() if env else None


def extract_authors(mirror: Path | None, dest: Path) -> None:
    """Write the authors' network code from the bare git ``mirror`` into ``dest`` (``git archive HEAD``)."""
    if mirror is None:
        raise SystemExit(
            f"--extract-to needs the bare git mirror of HKBU-HPML/EASNet: pass --mirror DIR or set {MIRROR_ENV}"
        )
    if not mirror.is_dir():
        raise SystemExit(f"no git mirror at {mirror} (--mirror or {MIRROR_ENV})")
    result = subprocess.run(
        ["git", f"--git-dir={mirror}", "archive", "--format=tar", "HEAD", *AUTHORS_PATHS],
        check=True,
        capture_output=True,
    )
    dest.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(result.stdout)) as tar:
        tar.extractall(dest, filter="data")


def mirror_head(mirror: Path | None) -> str | None:
    """The commit the mirror's HEAD names, or None when there is no mirror."""
    if mirror is None or not mirror.is_dir():
        return None
    result = subprocess.run(["git", f"--git-dir={mirror}", "rev-parse", "HEAD"], capture_output=True, text=True)
    return result.stdout.strip() or None


class StandInDeformConv(nn.Conv2d):
    """CPU stand-in for their CUDA ``(Modulated)DeformConv``: the same weight (and bias), offsets and mask ignored."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        stride: int = 1,
        padding: int = 0,
        dilation: int = 1,
        groups: int = 1,
        deformable_groups: int = 1,
        bias: bool = False,
    ) -> None:
        super().__init__(in_channels, out_channels, kernel_size, stride, padding, dilation, groups, bias)
        self.deformable_groups = deformable_groups

    def forward(self, x: torch.Tensor, offset: torch.Tensor | None = None, mask: torch.Tensor | None = None) -> Any:
        """A plain convolution of ``x``."""
        return super().forward(x)


def _unavailable(*_args: object, **_kwargs: object) -> None:
    raise NotImplementedError("the authors' deformable-conv CUDA op is not available on CPU (stand-in only)")


def _stub_module(name: str, **attrs: object) -> None:
    module = types.ModuleType(name, f"stand-in installed by {Path(__file__).name}")
    module.__dict__.update(attrs)
    module.__all__ = list(attrs)  # type: ignore[attr-defined]
    sys.modules[name] = module


def import_authors(repo: Path) -> tuple[type, type]:
    """Their ``OFAAANet`` and ``DeformConv2d`` classes, imported from ``repo`` with the CPU stand-ins in place."""
    if not (repo / "ofa" / "stereo_matching" / "elastic_nn" / "networks" / "ofa_aanet.py").is_file():
        raise SystemExit(f"{repo} does not hold the authors' code (ofa/...); extract it with --extract-to {repo}")
    sys.path.insert(0, str(repo.resolve()))
    _stub_module(
        "ofa.stereo_matching.networks.deform_conv",
        DeformConv=StandInDeformConv,
        ModulatedDeformConv=StandInDeformConv,
        DeformConvPack=StandInDeformConv,
        ModulatedDeformConvPack=StandInDeformConv,
        deform_conv=_unavailable,
        modulated_deform_conv=_unavailable,
    )
    _stub_module("ofa.utils.my_dataloader")  # their data loaders: torch._six and torchvision, not needed here
    import ofa
    from ofa.stereo_matching.elastic_nn.networks.ofa_aanet import OFAAANet
    from ofa.stereo_matching.networks.deform import DeformConv2d

    found = Path(ofa.__file__).resolve()
    if repo.resolve() not in found.parents:
        raise SystemExit(f"imported 'ofa' from {found}, not from {repo}: another package named ofa is installed")
    return OFAAANet, DeformConv2d


def build_authors_supernet(ofa_cls: type, weights: Path | None) -> nn.Module:
    """Their supernet as their benchmark builds it, with ``weights`` (their key naming) loaded when given."""
    net = ofa_cls(ks_list=[3, 5, 7], expand_ratio_list=[2, 4, 6, 8], depth_list=[2, 3, 4], scale_list=[2, 3, 4])
    if weights is not None:
        from easnet_search.reference import read_state_file

        net.load_state_dict(read_state_file(weights))  # their load_state_dict: their spellings, fp16 -> fp32
    return net


def authors_subnet(supernet: nn.Module, arch: Arch) -> nn.Module:
    """Their static sub-network for ``arch`` (the once-for-all ``ks, e, d, s`` encoding is the same as ours)."""
    supernet.set_active_subnet(ks=list(arch.ks), e=list(arch.e), d=list(arch.d), s=arch.s)
    return supernet.get_active_subnet(preserve_weight=True).eval()


def authors_unused_params(sub: nn.Module, scales: int) -> int:
    """Parameters their sub-network keeps but never runs: ``aggregation.final_conv`` of the skipped scales."""
    return sum(p.numel() for conv in list(sub.aggregation.final_conv)[scales:] for p in conv.parameters())


# --- plain-conv swaps ----------------------------------------------------------------------------------------------


def swap_modules(net: nn.Module, kind: type, make: Callable[[Any], nn.Module]) -> int:
    """Replace, in place, every submodule of type ``kind`` by ``make(module)``; returns how many were replaced."""
    targets = [(name, m) for name, m in net.named_modules() if name and isinstance(m, kind)]
    for name, module in targets:
        parent_name, _, attr = name.rpartition(".")
        parent = net.get_submodule(parent_name) if parent_name else net
        setattr(parent, attr, make(module))
    return len(targets)


def _plain_conv(
    weight: torch.Tensor, bias: torch.Tensor | None, stride: Any, padding: Any, dilation: Any, groups: int
) -> nn.Conv2d:
    out_ch, in_per_group, kh, kw = weight.shape
    conv = nn.Conv2d(
        in_per_group * groups, out_ch, (kh, kw), stride, padding, dilation, groups, bias=bias is not None
    ).to(weight.dtype)
    with torch.no_grad():
        conv.weight.copy_(weight)
        if bias is not None:
            conv.bias.copy_(bias)
    return conv.eval()


def plain_like_ours(m: ModulatedDeformConv2d) -> nn.Conv2d:
    """The plain conv of our DCN layer: its weight, padding and dilation, no offset branch, no sampling."""
    return _plain_conv(m.weight, m.bias, 1, m.padding, m.dilation, 1)


def plain_like_theirs(m: nn.Module) -> nn.Conv2d:
    """The plain conv of their ``DeformConv2d`` layer: its deformable conv's weight and geometry, no offset branch."""
    dc = m.deform_conv
    return _plain_conv(dc.weight, dc.bias, dc.stride, dc.padding, dc.dilation, dc.groups)


def ours_plain(sub: nn.Module) -> tuple[nn.Module, int]:
    """A copy of our sub-network with every ``ModulatedDeformConv2d`` swapped for its plain conv."""
    plain = copy.deepcopy(sub)
    return plain.eval(), swap_modules(plain, ModulatedDeformConv2d, plain_like_ours)


def num_params(net: nn.Module) -> int:
    """Parameter count of ``net``."""
    return sum(p.numel() for p in net.parameters())
