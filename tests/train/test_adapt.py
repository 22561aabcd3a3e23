"""Training with adaptation to real images and checkpoint evaluation, at tiny sizes: a resumed run continues the
step count, the optimizer state and the evaluation schedule of an uninterrupted one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from easnet_search.data.readers import write_pfm
from easnet_search.data.real_unlabeled import RealUnlabeled, load_unlabeled_pairs
from easnet_search.data.synth_objects import ObjectStereo
from easnet_search.train import StageConfig, TrainConfig, train
from easnet_search.train.adapt import AdaptConfig
from easnet_search.train.checkpoint import load_checkpoint
from easnet_search.train.checkpoint_eval import EvalConfig, load_real_pairs

CROP = (48, 96)


def _write_pair(folder: Path, seed: int, disp: bool) -> None:
    s = ObjectStereo(1, size=(64, 128), max_disp=20.0, seed=seed).render(0)
    folder.mkdir(parents=True)
    for name, img in (("left", s.left), ("right", s.right)):
        Image.fromarray(np.rint(img.transpose(1, 2, 0) * 255).astype(np.uint8)).save(folder / f"{name}.png")
    if disp:
        gt = s.disp.copy()
        gt[:4] = np.inf  # no ground truth there
        write_pfm(folder / "disp.pfm", gt)
    else:
        (folder / "calib.txt").write_text("width=128\nheight=64\nndisp=20\n")


@pytest.fixture
def folders(tmp_path: Path) -> tuple[Path, Path]:
    unlabeled, pairs = tmp_path / "unlabeled", tmp_path / "pairs"
    for k in range(2):
        _write_pair(unlabeled / f"scene{k}", k, disp=False)
    _write_pair(pairs / "kitti-a", 10, disp=True)
    _write_pair(pairs / "sceneflow-b", 11, disp=True)
    return unlabeled, pairs


def _config(out: Path, steps: int, folders: tuple[Path, Path]) -> TrainConfig:
    adapt = AdaptConfig(root=str(folders[0]), batch_size=1, scales=(0.8, 1.2))
    evaluation = EvalConfig(every=2, real_pairs=str(folders[1]), synthetic=1, recalibrate=0, resolution=CROP)
    return TrainConfig(
        out_dir=out,
        stages=[StageConfig("scale", steps, 1e-3, 10, subnets_per_step=3)],
        crop=CROP,
        batch_size=1,
        synthetic_max_disp=16.0,
        synthetic_objects=0.5,
        sandwich=True,
        sandwich_smallest=True,
        num_workers=0,
        checkpoint_every=2,
        log_every=1,
        bf16=False,
        adapt=adapt,
        evaluation=evaluation,
    )


def test_real_pairs_skip_the_excluded_and_mark_missing_ground_truth(folders) -> None:
    pairs = load_real_pairs(folders[1], exclude=("sceneflow",))
    assert [p[0] for p in pairs] == ["kitti-a"]
    gt = pairs[0][3]
    assert torch.isnan(gt[:4]).all() and torch.isfinite(gt[4:]).all()


def test_real_crops_scale_their_pseudo_labels(folders) -> None:
    pairs = load_unlabeled_pairs(folders[0])
    assert [p.ndisp for p in pairs] == [20, 20]

    def threes(p):  # noqa: ANN001, ANN202
        return np.full(p.left.shape[:2], 3.0, np.float32)

    ds = RealUnlabeled(pairs, CROP, scales=(2.0, 2.0), labels=threes)
    item = ds[5]
    assert item["left"].shape == (3, *CROP) and item["disp"].shape == CROP
    assert torch.allclose(item["disp"], torch.full(CROP, 6.0))  # doubled with the image
    capped = RealUnlabeled(pairs, CROP, scales=(2.0, 2.0), labels=threes, max_disp=30.0)  # ndisp 20: 1.5x
    assert torch.allclose(capped[5]["disp"], torch.full(CROP, 4.5))


@pytest.mark.slow
def test_resumed_adaptation_continues_an_uninterrupted_run(tmp_path, folders) -> None:
    pytest.importorskip("cv2")
    straight = train(_config(tmp_path / "a", 4, folders), progress=False).net.state_dict()
    train(_config(tmp_path / "b", 2, folders), progress=False)  # "killed" after its step-2 checkpoint
    resumed = train(_config(tmp_path / "b", 4, folders), resume=True, progress=False).net.state_dict()
    assert all(torch.equal(straight[k], resumed[k]) for k in straight)
    a, b = load_checkpoint(tmp_path / "a" / "checkpoint.pt"), load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert a["step"] == b["step"] == 4
    # Adam's per-parameter step counts (a parameter only some sub-networks use counts only their steps)
    steps_a = {k: float(s["step"]) for k, s in a["optimizer"]["state"].items()}
    steps_b = {k: float(s["step"]) for k, s in b["optimizer"]["state"].items()}
    assert steps_a == steps_b and max(steps_a.values()) == 4.0
    assert all(
        torch.equal(a["optimizer"]["state"][k]["exp_avg"], b["optimizer"]["state"][k]["exp_avg"]) for k in steps_a
    )
    for run in ("a", "b"):
        records = [json.loads(x) for x in (tmp_path / run / "metrics.jsonl").read_text().splitlines()]
        evals = [r for r in records if r.get("kind") == "eval"]
        assert [r["step"] for r in evals] == [0, 2, 4]
        assert [r["step"] for r in records if "loss" in r] == [1, 2, 3, 4]
        assert all(
            set(r["terms"]) == {"supervised", "photometric", "lr", "smooth", "pseudo"} for r in records if "loss" in r
        )
        assert all(np.isfinite(r["L"]["real_epe"]) and list(r["L"]["pairs"]) == ["kitti-a"] for r in evals)
        assert (tmp_path / run / "pseudo-labels").is_dir()
        state = json.loads((tmp_path / run / "eval_state.json").read_text())
        assert state["last_step"] == 4 and state["start"]["step"] == 0
    ea = [json.loads(x) for x in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines() if '"eval"' in x]
    eb = [json.loads(x) for x in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines() if '"eval"' in x]
    assert [r["real_epe"] for r in ea] == pytest.approx([r["real_epe"] for r in eb])
