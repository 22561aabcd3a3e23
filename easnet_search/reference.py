"""Loading state dicts in the key naming of the authors' reference implementation."""

from __future__ import annotations

import os
import re
from pathlib import Path

import torch

from easnet_search.arch import BLOCKS_PER_UNIT

_BN = r"(weight|bias|running_mean|running_var|num_batches_tracked)"

# (pattern on the authors' key after spelling normalisation, replacement in ours)
_RULES: list[tuple[re.Pattern[str], str]] = [
    (re.compile(p), r)
    for p, r in [
        # feature blocks: feature_extractor.{i}.conv.{part}...; {i} is rewritten to units.{u}.{p} afterwards
        (r"^feature_extractor\.(\d+)\.conv\.inverted_bottleneck\.conv\.weight$", r"features.B\1.expand.conv.weight"),
        (rf"^feature_extractor\.(\d+)\.conv\.inverted_bottleneck\.bn\.{_BN}$", r"features.B\1.expand.bn.\2"),
        (r"^feature_extractor\.(\d+)\.conv\.depth_conv\.conv\.weight$", r"features.B\1.dw.conv.weight"),
        (r"^feature_extractor\.(\d+)\.conv\.depth_conv\.conv\.7to5_matrix$", r"features.B\1.transform_7to5"),
        (r"^feature_extractor\.(\d+)\.conv\.depth_conv\.conv\.5to3_matrix$", r"features.B\1.transform_5to3"),
        (rf"^feature_extractor\.(\d+)\.conv\.depth_conv\.bn\.{_BN}$", r"features.B\1.dw.bn.\2"),
        (
            r"^feature_extractor\.(\d+)\.conv\.depth_conv\.se\.fc\.(reduce|expand)\.(weight|bias)$",
            r"features.B\1.se.\2.\3",
        ),
        (r"^feature_extractor\.(\d+)\.conv\.point_linear\.conv\.weight$", r"features.B\1.project.conv.weight"),
        (rf"^feature_extractor\.(\d+)\.conv\.point_linear\.bn\.{_BN}$", r"features.B\1.project.bn.\2"),
        # aggregation
        (
            r"^aggregation\.fusions\.(\d+)\.branches\.(\d+)\.0\.conv([13])\.weight$",
            r"aggregation.stages.\1.branches.\2.conv\3.conv.weight",
        ),
        (
            r"^aggregation\.fusions\.(\d+)\.branches\.(\d+)\.0\.conv2\.(?:deform_conv\.)?weight$",
            r"aggregation.stages.\1.branches.\2.conv2.conv.weight",
        ),
        (
            r"^aggregation\.fusions\.(\d+)\.branches\.(\d+)\.0\.conv2\.offset_conv\.(weight|bias)$",
            r"aggregation.stages.\1.branches.\2.conv2.conv.offset_conv.\3",
        ),
        (
            rf"^aggregation\.fusions\.(\d+)\.branches\.(\d+)\.0\.bn([123])\.{_BN}$",
            r"aggregation.stages.\1.branches.\2.conv\3.bn.\4",
        ),
        (
            r"^aggregation\.fusions\.(\d+)\.fuse_layers\.(\d+)\.(\d+)\.(\d+)\.0\.weight$",
            r"aggregation.stages.\1.fuse.\2.\3.\4.conv.weight",
        ),
        (
            rf"^aggregation\.fusions\.(\d+)\.fuse_layers\.(\d+)\.(\d+)\.(\d+)\.1\.{_BN}$",
            r"aggregation.stages.\1.fuse.\2.\3.\4.bn.\5",
        ),
        (
            r"^aggregation\.fusions\.(\d+)\.fuse_layers\.(\d+)\.(\d+)\.0\.weight$",
            r"aggregation.stages.\1.fuse.\2.\3.conv.weight",
        ),
        (
            rf"^aggregation\.fusions\.(\d+)\.fuse_layers\.(\d+)\.(\d+)\.1\.{_BN}$",
            r"aggregation.stages.\1.fuse.\2.\3.bn.\4",
        ),
        (r"^aggregation\.final_conv\.(\d+)\.(weight|bias)$", r"aggregation.heads.\1.\2"),
        # refinement
        (r"^refinement\.(\d+)\.conv1\.0\.weight$", r"refinement.\1.image_conv.conv.weight"),
        (rf"^refinement\.(\d+)\.conv1\.1\.{_BN}$", r"refinement.\1.image_conv.bn.\2"),
        (r"^refinement\.(\d+)\.conv2\.0\.weight$", r"refinement.\1.disp_conv.conv.weight"),
        (rf"^refinement\.(\d+)\.conv2\.1\.{_BN}$", r"refinement.\1.disp_conv.bn.\2"),
        (
            r"^refinement\.(\d+)\.dilated_blocks\.(\d+)\.conv([12])\.weight$",
            r"refinement.\1.blocks.\2.conv\3.conv.weight",
        ),
        (rf"^refinement\.(\d+)\.dilated_blocks\.(\d+)\.bn([12])\.{_BN}$", r"refinement.\1.blocks.\2.conv\3.bn.\4"),
        (r"^refinement\.(\d+)\.final_conv\.(weight|bias)$", r"refinement.\1.out.\2"),
    ]
]

_BLOCK = re.compile(r"^features\.B(\d+)\.")


def _normalise_spelling(key: str) -> str:
    """Bring the older spellings the authors' loader accepts to the current one."""
    if key.startswith("module."):  # saved from DataParallel / DDP
        key = key[len("module.") :]
    key = key.replace(".mobile_inverted_conv.", ".conv.")
    if key.startswith("feature_extractor."):
        # their loader accepts both ".bn.bn.weight" and ".bn.weight" (and likewise conv, linear): use the short form
        for doubled, single in ((".bn.bn.", ".bn."), (".conv.conv.", ".conv."), (".linear.linear.", ".linear.")):
            key = key.replace(doubled, single)
    return key


def translate_key(key: str) -> str:
    """The project's name for a tensor named ``key`` in the authors' state dict."""
    norm = _normalise_spelling(key)
    for pattern, repl in _RULES:
        if pattern.match(norm):
            ours = pattern.sub(repl, norm)
            m = _BLOCK.match(ours)
            if m:
                i = int(m.group(1))
                ours = f"features.units.{i // BLOCKS_PER_UNIT}.{i % BLOCKS_PER_UNIT}." + ours[m.end() :]
            return ours
    raise ValueError(f"unrecognised key {key!r} in the authors' state dict")


def read_state_file(path: str | os.PathLike[str]) -> dict[str, torch.Tensor]:
    """A state dict from safetensors, or from a ``torch.save`` checkpoint (``weights_only=True``)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such checkpoint file")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    try:
        obj = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for foreign or corrupt pickles
        raise ValueError(f"{path}: cannot be read as a weights-only torch checkpoint ({exc})") from exc
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    elif isinstance(obj, dict) and isinstance(obj.get("model"), dict):
        obj = obj["model"]
    if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise ValueError(f"{path}: expected a state dict (or a dict with a 'state_dict' entry) of tensors")
    return obj


def load_reference_state(path: str | os.PathLike[str]) -> dict[str, torch.Tensor]:
    """Read the authors' checkpoint at ``path`` and rename its tensors to the project's keys (float32)."""
    state = read_state_file(path)
    out: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        ours = translate_key(key)
        if ours in out:
            raise ValueError(f"{path}: two keys map to {ours!r} (one is {key!r})")
        out[ours] = value.float() if value.is_floating_point() else value
    return out
