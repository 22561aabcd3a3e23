"""evaluate_real_pairs on a tiny written folder: per-pair scores by hand, per-dataset means, baselines, pictures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from real_pairs_fakes import SIZE, make_real_pairs, write_pair
from runner_fakes import Const, const_onnx

from easnet_search.data.real_pairs import RealPairsMissing, load_real_pair, load_real_pairs
from easnet_search.real_eval import evaluate_real_pairs, score_pair
from easnet_search.real_report import format_report

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return make_real_pairs(tmp_path / "pairs")


def test_score_pair_by_hand(tmp_path: Path) -> None:
    gt = np.full(SIZE, np.inf, np.float32)
    gt[0, :4] = [10.0, 10.0, 100.0, 40.0]
    mask = np.zeros(SIZE, bool)
    mask[0, 2:4] = True
    pair = load_real_pair(write_pair(tmp_path / "middlebury2014Q-x", gt, "middlebury2014Q", mask=mask))
    pred = torch.zeros(SIZE)
    pred[0, :4] = torch.tensor([10.5, 12.5, 104.0, 45.0])  # errors 0.5, 2.5, 4, 5
    whole, nonocc, pixels = score_pair(pred, pair)
    assert pixels == 4
    assert whole["epe"] == pytest.approx(12.0 / 4) and whole["bad1"] == pytest.approx(75.0)
    assert whole["bad2"] == pytest.approx(75.0) and whole["bad3"] == pytest.approx(50.0)
    assert whole["d1"] == pytest.approx(25.0)  # 4 px at 100 is 4 %: not a D1 outlier; 5 px at 40 is
    assert nonocc == pytest.approx({"epe": 4.5, "bad1": 100.0, "bad2": 100.0, "bad3": 100.0, "d1": 50.0})


@pytest.mark.parametrize(("value", "resolution"), [(8.0, None), (4.0, (48, 48)), (32.0, (96, 384))])
def test_per_pair_and_per_dataset(root: Path, value: float, resolution: tuple[int, int] | None) -> None:
    # a constant answer of 8 px at the pair's size, however it is reached: the width ratio scales it back
    report = evaluate_real_pairs(Const(value), root, resolution)
    assert report.model == "Const" and report.methods == ["Const"]
    assert report.resolution == (list(resolution) if resolution else None)
    by_pair = {r.pair: r for r in report.pairs}
    assert len(by_pair) == 4 and all(r.method == "Const" for r in report.pairs)
    kitti = by_pair["kitti2015-000000_10"]
    # the KITTI pair's truth is 6 px on every other row and every third column (inf elsewhere): 2 px off
    assert kitti.gt_pixels == (SIZE[0] // 2) * (SIZE[1] // 3) and kitti.dataset == "KITTI"
    assert kitti.all == pytest.approx({"epe": 2.0, "bad1": 100.0, "bad2": 0.0, "bad3": 0.0, "d1": 0.0})
    assert kitti.nonocc is None
    assert by_pair["eth3d-playground"].all["epe"] == pytest.approx(0.0)
    assert by_pair["middlebury2014Q-Piano"].nonocc == pytest.approx(dict.fromkeys(kitti.all, 0.0))
    groups = [(r.group, r.pairs) for r in report.summary]
    assert groups == [("ETH3D", 1), ("KITTI", 1), ("Middlebury", 1), ("FlyingThings3D", 1), ("real", 3), ("all", 4)]
    assert report.row(group="real").all["epe"] == pytest.approx(2.0 / 3)
    assert report.row(group="all").all["bad1"] == pytest.approx(25.0)
    assert report.row(group="all").nonocc_pairs == 1 and report.row(group="KITTI").nonocc is None
    json.dumps(report.to_json())  # plain data


def test_pairs_loaded_once_and_limit(root: Path) -> None:
    pairs = load_real_pairs(root)
    assert len(evaluate_real_pairs(Const(), pairs).pairs) == 4
    assert len(evaluate_real_pairs(Const(), pairs, limit=2).pairs) == 2
    with pytest.raises(ValueError, match="no real pairs"):
        evaluate_real_pairs(Const(), [])


def test_baseline_beside_and_pictures(root: Path, tmp_path: Path) -> None:
    pytest.importorskip("cv2")
    vis = tmp_path / "vis"
    report = evaluate_real_pairs(Const(), root, baselines=["sgbm", "SGBM"], vis_dir=vis)  # named twice: run once
    assert report.methods == ["Const", "SGBM"]
    sgbm = [r for r in report.pairs if r.method == "SGBM"]
    assert len(sgbm) == 4 and sgbm[0].detail == "SGBM (32 disparities)"
    assert report.row("SGBM", "ETH3D").pairs == 1
    pictures = sorted(p.name for p in vis.iterdir())
    assert pictures == sorted(f"{r.pair}.png" for r in sgbm)
    # left | ground truth, then prediction | error per method
    assert Image.open(vis / pictures[0]).size == (2 * SIZE[1], 3 * SIZE[0])
    text = format_report(report)
    assert "mean over pairs" in text and "SGBM" in text and "Middlebury" in text


def test_an_exported_graph_refuses_another_resolution(root: Path, tmp_path: Path) -> None:
    graph = const_onnx(tmp_path / "c.onnx", 8.0, SIZE)
    report = evaluate_real_pairs(str(graph), root)
    assert report.kind == "onnx" and report.resolution == list(SIZE)
    assert report.row(group="ETH3D").all["epe"] == pytest.approx(0.0, abs=1e-5)
    with pytest.raises(ValueError, match="fixed input 48x96"):
        evaluate_real_pairs(str(graph), root, (96, 192))


def test_bad_arguments(root: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown baseline"):
        evaluate_real_pairs(Const(), root, baselines=["census"])
    with pytest.raises(ValueError, match="at least 48x48"):
        evaluate_real_pairs(Const(), root, (24, 24))
    with pytest.raises(RealPairsMissing, match="nope"):
        evaluate_real_pairs(Const(), tmp_path / "nope")
