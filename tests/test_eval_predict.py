"""`easnet eval` and `easnet predict` end to end at tiny resolutions, and the shipped supernet."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from PIL import Image
from shared_data import needs

from easnet_search import Arch, EASNet
from easnet_search.cli import main
from easnet_search.data import default_sample_path, read_pfm
from easnet_search.deploy import recalibration_batches
from easnet_search.evaluate import evaluate, predict_disparity, synthetic_validation_set
from easnet_search.supernet import pretrained_path


def _eval_json(capsys, *args: str) -> dict:
    assert main(["eval", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
@pytest.mark.parametrize("data", ["synthetic", "synthetic-detail"])
def test_eval_on_synthetic_validation_set(capsys, data):
    out = _eval_json(
        capsys,
        "--arch",
        "S",
        "--data",
        data,
        "--synthetic-pairs",
        "1",
        "--resolution",
        "96x192",
        "--recalibrate",
        "1",
    )
    assert out["pairs"] == 1 and out["pixels"] == 288 * 576
    assert {"epe", "d1", "bad1", "bad2", "bad3", "seconds_per_pair", "arch"} <= out.keys()
    assert 0 <= out["bad3"] <= out["bad2"] <= out["bad1"] <= 100 and out["epe"] > 0
    assert Arch.from_json(out["arch"]) == Arch.preset("S")


@needs(default_sample_path(), "the real Scene Flow pair")
@pytest.mark.slow
def test_eval_on_sceneflow_sample(capsys):
    out = _eval_json(
        capsys, "--arch", "S", "--data", "sceneflow-sample", "--resolution", "96x192", "--recalibrate", "0"
    )
    assert out["pairs"] == 1 and out["pixels"] > 0.9 * 540 * 960


def test_eval_rejects_bad_options(capsys):
    assert main(["eval", "--recalibrate", "-1", "--data", "synthetic"]) == 2
    assert "--recalibrate" in capsys.readouterr().err
    assert main(["eval", "--data", "nosuchset:/x"]) == 2


def test_running_at_lower_resolution_rescales_disparity():
    # a constant-disparity "prediction" at half width must come back doubled at full width
    class Const(torch.nn.Module):
        def forward(self, left, right):
            return torch.full(left.shape[:1] + left.shape[2:], 5.0)

    x = torch.zeros(1, 3, 96, 192)
    disp = predict_disparity(Const(), x, x, (48, 96))
    assert disp.shape == (1, 96, 192) and torch.allclose(disp, torch.full_like(disp, 10.0))


def test_evaluate_counts_every_pair():
    sub = EASNet().extract(Arch.preset("S"), recalibrate=None).eval()
    result = evaluate(sub, synthetic_validation_set(2), resolution=(96, 192))
    assert result.metrics["pairs"] == 2 and result.seconds_per_pair > 0


@pytest.mark.slow
def test_predict_writes_png_and_pfm(tmp_path, capsys):
    rng = np.random.default_rng(0)
    for name in ("l", "r"):
        Image.fromarray(rng.integers(0, 255, (96, 128, 3), dtype=np.uint8)).save(tmp_path / f"{name}.png")
    code = main(
        [
            "predict",
            "--left",
            str(tmp_path / "l.png"),
            "--right",
            str(tmp_path / "r.png"),
            "--arch",
            "S",
            "-o",
            str(tmp_path / "d.png"),
            "--pfm",
            str(tmp_path / "d.pfm"),
            "--recalibrate",
            "0",
        ]
    )
    assert code == 0
    png = np.asarray(Image.open(tmp_path / "d.png"))
    assert png.shape == (96, 128, 3) and png.dtype == np.uint8
    pfm = read_pfm(tmp_path / "d.pfm")
    assert pfm.shape == (96, 128) and np.isfinite(pfm).all() and (pfm >= 0).all()


def test_predict_rejects_mismatched_sizes(tmp_path, capsys):
    Image.fromarray(np.zeros((96, 128, 3), np.uint8)).save(tmp_path / "l.png")
    Image.fromarray(np.zeros((96, 120, 3), np.uint8)).save(tmp_path / "r.png")
    code = main(
        [
            "predict",
            "--left",
            str(tmp_path / "l.png"),
            "--right",
            str(tmp_path / "r.png"),
            "-o",
            str(tmp_path / "d.png"),
        ]
    )
    assert code == 2 and "sizes must match" in capsys.readouterr().err
    assert not (tmp_path / "d.png").exists()


def test_shipped_supernet_loads():
    assert pretrained_path().is_file(), "the trained supernet must ship with the package"
    net = EASNet.from_pretrained()
    assert not net.training
    assert pretrained_path().stat().st_size < 25 * 2**20


@needs(default_sample_path(), "the real Scene Flow pair")
@pytest.mark.slow
@pytest.mark.timeout(900)  # EASNet-L with BN recalibration on a full 540x960 pair: the slowest test
def test_shipped_supernet_meets_the_quality_bar_on_the_real_pair():
    """EASNet-L of the shipped supernet: dense EPE <= 6.0 px on the real Scene Flow pair, run at 270x480 and scored
    at 540x960 (BENCHMARKS.md measured 4.87 px; a broken supernet, loader or recalibration lands far above)."""
    from easnet_search.data import SceneFlowSample

    sub = EASNet.from_pretrained().extract(Arch.preset("L"))
    metrics = evaluate(sub, SceneFlowSample(), resolution=(270, 480)).metrics
    assert metrics["epe"] <= 6.0, metrics


@pytest.mark.parametrize("scene", [(96, 192), None])
def test_recalibration_batches_are_normalised_deterministic_crops(scene):
    batches = list(recalibration_batches(2, batch_size=2, crop=(48, 96), scene=scene, layers=(2, 6)))
    again = list(recalibration_batches(2, batch_size=2, crop=(48, 96), scene=scene, layers=(2, 6)))
    assert len(batches) == 2
    for (left, right), (left2, right2) in zip(batches, again):
        assert left.shape == right.shape == (2, 3, 48, 96)
        assert torch.equal(left, left2) and torch.equal(right, right2)
        assert float(left.min()) < 0 < float(left.max())  # ImageNet-normalised, not [0, 1]
    other = next(recalibration_batches(1, batch_size=2, crop=(48, 96), scene=scene, layers=(2, 6), seed=8))
    assert not torch.equal(other[0], batches[0][0])


def test_the_detail_validation_set_holds_thin_structures_the_plain_one_lacks():
    from easnet_search.evaluate import detail_validation_set

    plain, detail = synthetic_validation_set(2), detail_validation_set(2)
    assert not torch.equal(plain[0]["disp"], detail[0]["disp"])

    # a thin structure makes many one-pixel disparity steps along rows: count strong horizontal edges
    def edges(sample):  # type: ignore[no-untyped-def]
        d = sample["disp"]
        return int((d[:, 1:] - d[:, :-1]).abs().gt(2).sum())

    assert edges(detail[0]) + edges(detail[1]) > edges(plain[0]) + edges(plain[1])


def test_the_accuracy_dataset_refuses_an_unknown_validation_set():
    from easnet_search.search.accuracy_dataset import AccuracyConfig

    with pytest.raises(ValueError, match="val_set must be one of"):
        AccuracyConfig(val_set="kitti")
