"""The accuracy dataset's protocol: terms on two halves of a real pair, targets, rows that name their supernet."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from easnet_search.data.readers import write_pfm
from easnet_search.search.accuracy_target import TARGETS, Target, get_target, register_target
from easnet_search.search.accuracy_terms import HALVES, half_masks, real_term, real_terms, syn_term


class HalfConstant(torch.nn.Module):
    """A 'sub-network' answering ``left_value`` on the left half of the image and ``right_value`` on the right."""

    def __init__(self, left_value: float, right_value: float) -> None:
        super().__init__()
        self.values = (left_value, right_value)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        b, _, h, w = left.shape
        cols = torch.arange(w) < w // 2
        return torch.where(cols, self.values[0], self.values[1]).expand(b, h, w).float()


def _pair(h: int = 48, w: int = 96, disp: float = 10.0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    gt = torch.full((h, w), disp)
    gt[:4] = 0.0  # invalid ground truth: never counted
    return {"left": torch.rand(3, h, w, generator=g), "right": torch.rand(3, h, w, generator=g), "disp": gt}


def test_the_parts_split_the_pixels_in_two_twice() -> None:
    """``a``/``b``: a checkerboard of tiles; ``left``/``right``: the image's halves; each pair a partition."""
    masks = half_masks(torch.zeros(2, 6, 10), tile=3)
    assert set(masks) == set(HALVES)
    for one, other in (("a", "b"), ("left", "right")):
        assert torch.equal(masks[one] | masks[other], torch.ones(2, 6, 10, dtype=torch.bool))
        assert not bool((masks[one] & masks[other]).any())
    assert bool(masks["left"][..., :5].all()) and not bool(masks["left"][..., 5:].any())
    a = masks["a"][0]
    assert bool(a[:3, :3].all()) and not bool(a[:3, 3:6].any()) and bool(a[3:6, 3:6].all())


def test_real_terms_score_each_half_on_valid_pixels_only() -> None:
    terms = real_terms(HalfConstant(11.0, 14.0), _pair(), resolutions=[(48, 96)])
    assert terms["real48_left"] == pytest.approx(1.0) and terms["real48_right"] == pytest.approx(4.0)
    # 48x96 with 60-px tiles: a is columns < 60 (both halves' values), b the rest (right half only)
    assert terms["real48_a"] == pytest.approx((48 - 4) * (48 * 1.0 + 12 * 4.0) / ((48 - 4) * 60))
    assert terms["real48_b"] == pytest.approx(4.0)


def test_real_terms_rescale_a_prediction_run_at_another_resolution() -> None:
    # run at half width, a disparity of 5 px is 10 px at the pair's own size: both halves exact away from the seam
    terms = real_terms(HalfConstant(5.0, 5.0), _pair(), resolutions=[(24, 48)])
    assert all(v == pytest.approx(0.0, abs=1e-5) for v in terms.values()) and len(terms) == 4


def test_term_names() -> None:
    assert real_term((270, 480), "a") == "real270_a" and syn_term(3) == "syn3"
    with pytest.raises(ValueError, match="half must be one of"):
        real_term((270, 480), "c")


def test_targets_are_registered_and_name_what_they_lack() -> None:
    assert {"real-pair", "real-pair-left", "synthetic-detail-4"} <= set(TARGETS)
    assert get_target("real-pair-left").needs() == ["real270_left", "real540_left"]
    with pytest.raises(ValueError, match="known targets"):
        get_target("imagenet")
    target = get_target("real-pair")
    with pytest.raises(ValueError, match="real540_a"):
        target.value({"real270_a": 4.0})
    with pytest.raises(ValueError, match="already registered"):
        register_target(Target("real-pair", "px", 0, False, lambda t: 0.0))


def test_the_real_pair_target_is_the_left_half_at_each_run_resolution() -> None:
    """Conditioned on the run resolution: at each one, the real pair's left half run there; the row's ``epe`` is
    their mean. Half b (the judge) is never read."""
    target = get_target("real-pair")
    terms = {"real270_a": 5.0, "real540_a": 3.0, "real270_b": 50.0, "real540_b": 30.0}
    assert target.resolutions == ((270, 480), (540, 960))
    assert (target.at(terms, (270, 480)), target.at(terms, (540, 960))) == (5.0, 3.0)
    assert target.value(terms) == 4.0
    assert all(not t.endswith("_b") for t in target.needs())
    assert "real Scene Flow sample pair" in target.unit
    with pytest.raises(ValueError, match="no value at"):
        target.at(terms, (360, 640))


def _write_pair(folder: Path, h: int = 96, w: int = 192) -> Path:
    folder.mkdir()
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    right = np.roll(left, -8, axis=1)
    Image.fromarray(left).save(folder / "left.png")
    Image.fromarray(right).save(folder / "right.png")
    write_pfm(folder / "disp.pfm", np.full((h, w), 8.0, dtype=np.float32))
    return folder


@pytest.mark.slow
def test_a_tiny_dataset_is_deterministic_names_its_supernet_and_refuses_to_mix(tmp_path: Path) -> None:
    from easnet_search.search.accuracy_dataset import COLUMNS, AccuracyConfig, build_accuracy_dataset, supernet_sha256

    pair = _write_pair(tmp_path / "pair")
    config = AccuracyConfig(
        val_pairs=4, resolution=(96, 192), recalibrate=1, real_pair=str(pair), real_resolutions=((48, 96), (96, 192))
    )
    first = build_accuracy_dataset(tmp_path / "a.csv", 1, config=config)  # one row: each is a full measurement
    again = build_accuracy_dataset(tmp_path / "b.csv", 1, config=config)
    assert [r["epe"] for r in first] == [r["epe"] for r in again]
    with (tmp_path / "a.csv").open(newline="") as f:
        assert tuple(csv.DictReader(f).fieldnames or ()) == COLUMNS
    row = first[0]
    assert row["supernet"] == supernet_sha256(None) and row["target"] == "real-pair"
    terms = json.loads(row["terms"])
    assert {"syn0", "syn3", "real48_a", "real48_b", "real96_left", "real96_right"} <= set(terms)
    with pytest.raises(ValueError, match="another supernet or target"):
        build_accuracy_dataset(tmp_path / "a.csv", 3, config=AccuracyConfig(target="synthetic-detail-4", val_pairs=4))


@pytest.mark.slow
def test_a_run_resolution_added_to_the_first_rows_keeps_their_target(tmp_path: Path) -> None:
    from easnet_search.search.accuracy_dataset import AccuracyConfig, add_run_resolution, build_accuracy_dataset

    pair = _write_pair(tmp_path / "pair")
    config = AccuracyConfig(recalibrate=1, real_pair=str(pair), real_resolutions=((48, 96), (96, 192)))
    rows = build_accuracy_dataset(tmp_path / "a.csv", 2, config=config)
    added = add_run_resolution(tmp_path / "a.csv", (72, 128), 1, config=config)
    assert [r["epe"] for r in added] == [r["epe"] for r in rows]
    first, second = (json.loads(r["terms"]) for r in added)
    assert {"real72_a", "real72_b", "real72_left", "real72_right"} <= set(first) and "real72_a" not in second
    assert add_run_resolution(tmp_path / "a.csv", (72, 128), 1, config=config) == added  # resumed: nothing to do
    with pytest.raises(ValueError, match="no rows"):
        add_run_resolution(tmp_path / "none.csv", (72, 128), 1, config=config)


def test_a_missing_real_pair_fails_before_any_work(tmp_path: Path) -> None:
    from easnet_search.search.accuracy_dataset import AccuracyConfig, build_accuracy_dataset

    with pytest.raises(FileNotFoundError, match="SceneFlowSample"):
        build_accuracy_dataset(tmp_path / "a.csv", 2, config=AccuracyConfig(real_pair=str(tmp_path / "nope")))
    assert not (tmp_path / "a.csv").exists()


def test_config_checks_the_target_gets_what_it_reads() -> None:
    from easnet_search.search.accuracy_dataset import AccuracyConfig

    with pytest.raises(ValueError, match="reads 4 scenes"):
        AccuracyConfig(target="synthetic-detail-4", val_pairs=2)
    with pytest.raises(ValueError, match="unknown accuracy target"):
        AccuracyConfig(target="nope")
