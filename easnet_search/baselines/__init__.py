"""Classical stereo matchers computed beside the network for comparison (``easnet eval --baseline``)."""

from __future__ import annotations

from collections.abc import Callable

import torch

from easnet_search.baselines.sgbm import SGBM_EXTRA, sgbm_predict

__all__ = ["BASELINES", "Baseline", "SGBM_EXTRA", "baseline"]

#: a baseline: (left, right) ``[3, H, W]`` RGB in [0, 1] -> (disparity ``[H, W]`` in pixels, a label for reports)
Baseline = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, str]]

#: name (``--baseline``) -> baseline
BASELINES: dict[str, Baseline] = {"sgbm": sgbm_predict}


def baseline(name: str) -> Baseline:
    """The baseline called ``name``; ``ValueError`` listing the known ones."""
    try:
        return BASELINES[name.strip().lower()]
    except KeyError:
        raise ValueError(f"unknown baseline {name!r}; known: {', '.join(sorted(BASELINES))}") from None
