"""The measured terms of an accuracy-dataset row: per-scene synthetic EPEs and the real pair's EPE on its parts.

A row of the accuracy dataset is one sub-network extracted with the deployment recipe. What it is scored on is a
set of named *terms*, each an EPE in px:

- ``syn<i>``: synthetic validation scene ``i`` (``synthetic-detail``: thin structures, textureless layers), run at
  the scenes' own 288x576;
- ``rp<H>x<W>|<pair>|<metric>``: a pair of the real-pairs folder (``easnet_search.data.real_pairs``) run at
  ``H`` x ``W`` and scored at its own size over every ground-truth pixel (``easnet_search.search.real_dataset``);
- ``real<H>_<part>``: the real Scene Flow sample pair run at ``H`` x ``2H`` (the disparity resized back and
  rescaled) and scored at its own 540x960 over one part of the image: ``a`` and ``b`` are the two colours of a
  checkerboard of 60x60-pixel tiles (each half of the pixels, spread over the whole scene), ``left`` and
  ``right`` the image's two halves. Part ``a`` may train the predictor; ``b`` never does, so that agreement with
  real data is always judged on pixels the rows did not see; ``left``/``right`` are kept for the stricter check
  of a predictor fitted on one half of the scene and judged on the other (``bench/protocol.py study``).

The row's target, the predictor's unit, is computed from these terms by a ``Target``
(``easnet_search.search.accuracy_target``); the terms are kept in the CSV so that a target can be changed and
refitted without re-measuring.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence

import torch

from easnet_search.metrics import StereoMetrics
from easnet_search.stereo import normalize_image
from easnet_search.subnet import EASNetSubnet

#: the parts of the real pair's image: ``a`` may be a row term, ``b`` judges agreement with real data (the two
#: colours of a checkerboard of TILE x TILE pixels); ``left`` and ``right`` are the image's halves
HALVES: tuple[str, ...] = ("a", "b", "left", "right")
#: the checkerboard's tile size in pixels of the scored (ground-truth) resolution
TILE = 60
#: the run resolutions the real pair is scored at in every row (those of the shipped latency tables' extremes)
REAL_RESOLUTIONS: tuple[tuple[int, int], ...] = ((270, 480), (540, 960))
#: the run resolutions some rows add (``easnet accuracy-dataset --add-resolution``): the other shipped tables'
EXTRA_RESOLUTIONS: tuple[tuple[int, int], ...] = ((360, 640),)
_REAL_TERM = re.compile(r"^real(\d+)_([a-z]+)$")


def real_term(resolution: Sequence[int], half: str) -> str:
    """The term name of the real pair run at ``resolution`` scored on ``half``: ``real270_a`` etc."""
    if half not in HALVES:
        raise ValueError(f"half must be one of {list(HALVES)}, got {half!r}")
    return f"real{int(resolution[0])}_{half}"


def run_width(height: int) -> int:
    """The run width of a run height in terms (every run resolution is the pair's 16:9): 270 -> 480."""
    return int(round(int(height) * 16 / 9))


def term_resolutions(terms: Iterable[str], half: str = "a") -> list[tuple[int, int]]:
    """The run resolutions of the real-pair terms named in ``terms`` on ``half``, smallest first."""
    heights = {int(m[1]) for m in map(_REAL_TERM.match, terms) if m is not None and m[2] == half}
    return [(h, run_width(h)) for h in sorted(heights)]


#: a real-pairs term: ``rp<H>x<W>|<pair folder>|<metric>`` (``easnet_search.search.real_dataset``)
_PAIR_TERM = re.compile(r"^rp(\d+)x(\d+)\|([^|]+)\|([a-z0-9]+)$")


def pair_term(resolution: Sequence[int], pair: str, metric: str) -> str:
    """The term name of real pair ``pair`` (its folder name) run at ``resolution`` and scored with ``metric``
    over its ground-truth pixels at its own size: ``rp270x480|kitti2015-000000_10|epe``."""
    if not pair or "|" in pair:
        raise ValueError(f"a pair name must be non-empty and without '|', got {pair!r}")
    return f"rp{int(resolution[0])}x{int(resolution[1])}|{pair}|{metric}"


def parse_pair_term(name: str) -> tuple[tuple[int, int], str, str] | None:
    """``(resolution, pair, metric)`` of a real-pairs term name, or None for any other term."""
    m = _PAIR_TERM.match(name)
    return None if m is None else ((int(m[1]), int(m[2])), m[3], m[4])


def pair_values(
    terms: Mapping[str, float], resolution: Sequence[int], metric: str, exclude: Iterable[str] = ()
) -> dict[str, float]:
    """pair -> value of ``metric`` at run ``resolution`` in ``terms`` (without the pairs of ``exclude``)."""
    res = (int(resolution[0]), int(resolution[1]))
    skip = set(exclude)
    out: dict[str, float] = {}
    for name, value in terms.items():
        parsed = parse_pair_term(name)
        if parsed is not None and parsed[0] == res and parsed[2] == metric and parsed[1] not in skip:
            out[parsed[1]] = float(value)
    return out


def syn_term(index: int) -> str:
    """The term name of synthetic validation scene ``index``: ``syn0`` etc."""
    return f"syn{int(index)}"


def half_masks(gt: torch.Tensor, tile: int = TILE) -> dict[str, torch.Tensor]:
    """Boolean masks of ``gt``'s shape: ``a``/``b`` the checkerboard's two colours of ``tile``-pixel tiles (tile
    (0, 0) is ``a``), ``left``/``right`` the columns before and from the middle."""
    h, w = gt.shape[-2:]
    rows = torch.arange(h, device=gt.device)[:, None] // tile
    cols = torch.arange(w, device=gt.device)[None, :]
    a = ((rows + cols // tile) % 2 == 0).expand(gt.shape)
    left = (cols < w // 2).expand(gt.shape)
    return {"a": a, "b": ~a, "left": left, "right": ~left}


@torch.no_grad()
def real_terms(
    sub: EASNetSubnet, sample: dict[str, torch.Tensor], resolutions: Sequence[Sequence[int]] = REAL_RESOLUTIONS
) -> dict[str, float]:
    """EPE of ``sub`` on one real pair (dict with [0, 1] ``left``/``right`` and ``disp``) per run resolution and
    part (``HALVES``): ``{"real270_a": ..., "real270_b": ..., ...}``. Invalid ground truth (0, or beyond the
    metric's range) is skipped in each part, as in ``StereoMetrics``."""
    from easnet_search.evaluate import predict_disparity

    left = normalize_image(sample["left"].unsqueeze(0))
    right = normalize_image(sample["right"].unsqueeze(0))
    gt = sample["disp"].unsqueeze(0)
    masks = half_masks(gt)
    out: dict[str, float] = {}
    for res in resolutions:
        pred = predict_disparity(sub, left, right, (int(res[0]), int(res[1])))
        for half in HALVES:
            m = StereoMetrics()
            # ground truth outside the half counts as invalid (0), so the metric's own validity rule still applies
            m.update(pred, torch.where(masks[half], gt, torch.zeros_like(gt)))
            out[real_term(res, half)] = m.summary()["epe"]
    return out


@torch.no_grad()
def scene_terms(
    sub: EASNetSubnet, samples: Sequence[dict[str, torch.Tensor]], resolution: Sequence[int] | None = None
) -> dict[str, float]:
    """EPE of ``sub`` on each synthetic scene: ``{"syn0": ..., "syn1": ...}`` (run at ``resolution`` if given)."""
    from easnet_search.evaluate import evaluate

    res = (int(resolution[0]), int(resolution[1])) if resolution is not None else None
    return {syn_term(i): evaluate(sub, [s], resolution=res).metrics["epe"] for i, s in enumerate(samples)}
