"""The training loop at tiny sizes: stages run, a resumed run equals an uninterrupted one, DDP replicas agree."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from easnet_search import EASNet
from easnet_search.train import StageConfig, TrainConfig, train
from easnet_search.train.checkpoint import load_checkpoint


def _config(out: Path, stages: list[StageConfig], **kw) -> TrainConfig:
    base = dict(crop=(48, 96), batch_size=1, synthetic_max_disp=24.0, num_workers=0, checkpoint_every=2, log_every=1)
    base.update(kw)
    return TrainConfig(out_dir=out, stages=stages, **base)


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_stages_run_and_write_their_outputs(tmp_path):
    stages = [StageConfig("large", 2, 1e-3, 10), StageConfig("width", 1, 5e-4, 10, subnets_per_step=2)]
    result = train(_config(tmp_path, stages), progress=False)
    assert result.weights == tmp_path / "supernet.safetensors" and result.weights.is_file()
    assert (tmp_path / "stage0_large.safetensors").is_file() and (tmp_path / "stage1_width.safetensors").is_file()
    records = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [(r["stage"], r["step"]) for r in records] == [("large", 1), ("large", 2), ("width", 1)]
    assert all(r["loss"] > 0 and r["epe"] >= 0 for r in records)
    loaded = EASNet.load(result.weights)
    assert _same(loaded.state_dict(), {k: v.contiguous() for k, v in result.net.state_dict().items()})
    ckpt = load_checkpoint(tmp_path / "checkpoint.pt")
    assert ckpt["stage_index"] == 1 and ckpt["step"] == 1


@pytest.mark.slow
def test_resumed_run_equals_uninterrupted_run(tmp_path):
    full = [StageConfig("kernel", 4, 1e-3, 2)]
    straight = train(_config(tmp_path / "a", full, bf16=False), progress=False).net.state_dict()
    # "killed" after two steps: a run whose stage is only 2 steps long leaves the step-2 checkpoint behind
    train(_config(tmp_path / "b", [StageConfig("kernel", 2, 1e-3, 2)], bf16=False), progress=False)
    resumed = train(_config(tmp_path / "b", full, bf16=False), resume=True, progress=False).net.state_dict()
    assert _same(straight, resumed)
    fresh = train(_config(tmp_path / "c", full[:1], bf16=False, seed=1), progress=False).net.state_dict()
    assert not _same(straight, fresh)


def test_resume_rejects_a_corrupt_checkpoint(tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable training checkpoint"):
        train(_config(tmp_path, [StageConfig("large", 1, 1e-3, 1)]), resume=True, progress=False)


def _ddp_worker(rank: int, world: int, store: str, out: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{store}", rank=rank, world_size=world)
    try:
        stages = [StageConfig("depth", 2, 1e-3, 10, subnets_per_step=2)]
        result = train(_config(Path(out) / "run", stages), progress=False)
        torch.save(result.net.state_dict(), Path(out) / f"rank{rank}.pt")
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_ddp_replicas_stay_identical(tmp_path):
    mp.spawn(_ddp_worker, args=(2, str(tmp_path / "store"), str(tmp_path)), nprocs=2, join=True)
    a = torch.load(tmp_path / "rank0.pt", weights_only=True)
    b = torch.load(tmp_path / "rank1.pt", weights_only=True)
    # parameters stay identical; BN running statistics are per-replica (DDP re-broadcasts rank 0's each forward)
    params = {name for name, _ in EASNet().named_parameters()}
    differ = [k for k in params if not torch.equal(a[k], b[k])]
    assert not differ, differ[:10]
    assert any(not torch.equal(a[k], b[k]) for k in a if k.endswith("running_mean"))  # the data did differ per rank
    init = EASNet().state_dict()
    assert any(not torch.equal(a[k], init[k]) for k in a if k.endswith("weight"))  # it did train


def test_synthetic_scenes_rendered_larger_are_cropped_to_the_training_crop(tmp_path):
    from easnet_search.train.trainer import build_train_set

    cfg = _config(tmp_path, [StageConfig("large", 1, 1e-3, 1)], synthetic_size=(96, 192), synthetic_layers=(10, 20))
    ds = build_train_set(cfg)
    a, b = ds[3], ds[3]
    assert a["left"].shape == (3, 48, 96) and a["disp"].shape == (48, 96)
    assert torch.equal(a["left"], b["left"]) and torch.equal(a["disp"], b["disp"])  # deterministic per index
    assert float(a["disp"].max()) <= 24.0
    at_crop = build_train_set(_config(tmp_path, [StageConfig("large", 1, 1e-3, 1)]))
    assert at_crop[3]["left"].shape == (3, 48, 96)
    assert not torch.equal(at_crop[3]["left"], a["left"])


def test_a_zoomed_world_alternates_with_the_base_world(tmp_path):
    from easnet_search.train.trainer import build_train_set

    stages = [StageConfig("large", 1, 1e-3, 1)]
    base = build_train_set(_config(tmp_path, stages, synthetic_size=(48, 96)))
    mixed = build_train_set(_config(tmp_path, stages, synthetic_size=(48, 96), synthetic_scales=(1.0, 2.0)))
    # even indices are the base world, unchanged; odd ones are crops of scenes rendered 2x larger, disparity 2x
    assert torch.equal(mixed[0]["left"], base[0]["left"]) and torch.equal(mixed[2]["disp"], base[1]["disp"])
    odd = [mixed[i]["disp"] for i in (1, 3, 5, 7)]
    assert all(d.shape == (48, 96) for d in odd)
    assert max(float(d.max()) for d in odd) > 24.0 and all(float(d.max()) <= 48.0 for d in odd)
    assert all(float(base[i]["disp"].max()) <= 24.0 for i in range(4))


@pytest.mark.parametrize("scales", [(), (0.5,), (1.0, 9.0)])
def test_synthetic_scales_out_of_range_are_refused(tmp_path, scales):
    with pytest.raises(ValueError, match="synthetic_scales"):
        _config(tmp_path, [StageConfig("large", 1, 1e-3, 1)], synthetic_scales=scales)


def test_synthetic_size_smaller_than_the_crop_is_refused(tmp_path):
    with pytest.raises(ValueError, match="must be at least the crop"):
        _config(tmp_path, [StageConfig("large", 1, 1e-3, 1)], synthetic_size=(48, 48))


def test_the_sandwich_rule_trains_the_largest_first_in_every_shrinking_step(tmp_path, monkeypatch):
    from easnet_search.arch import Arch

    seen: list[Arch] = []
    forward = EASNet.forward

    def spy(self, left, right, arch=None, *args, **kw):  # noqa: ANN001, ANN202
        seen.append(arch)
        return forward(self, left, right, arch, *args, **kw)

    monkeypatch.setattr(EASNet, "forward", spy)
    stages = [StageConfig("large", 1, 1e-3, 10), StageConfig("kernel", 2, 5e-4, 10)]
    train(_config(tmp_path, stages, sandwich=True), progress=False)
    largest = Arch.largest()
    # large: one step of the largest; kernel (1 sub-network per step alone): the largest, then a sampled one
    assert len(seen) == 1 + 2 * 2
    assert seen[0] == largest and seen[1] == largest and seen[3] == largest
    assert seen[2] != largest and seen[4] != largest


@pytest.mark.parametrize(
    ("stage", "count", "sandwich", "smallest", "expect"),
    [
        ("kernel", 1, False, False, ["sampled"]),
        ("kernel", 1, True, False, ["largest", "sampled"]),
        ("kernel", 1, True, True, ["largest", "smallest", "sampled"]),
        ("depth", 2, False, True, ["smallest", "sampled"]),
        ("scale", 6, True, False, ["largest"] + ["sampled"] * 5),
        ("scale", 6, True, True, ["largest", "smallest"] + ["sampled"] * 4),
        ("large", 1, True, True, ["largest"]),
    ],
)
def test_step_archs_follow_the_sandwich_rule(stage, count, sandwich, smallest, expect):
    import dataclasses

    import numpy as np

    from easnet_search.arch import Arch
    from easnet_search.train.stages import stage_smallest
    from easnet_search.train.trainer import step_archs

    archs = step_archs(
        StageConfig(stage, 1, 1e-3, 10, subnets_per_step=count), sandwich, smallest, np.random.default_rng(0)
    )
    assert len(archs) == len(expect)
    for arch, kind in zip(archs, expect):
        if kind == "largest":
            assert arch == Arch.largest()
        elif kind == "smallest":
            assert arch == stage_smallest(stage)
    if stage == "scale":
        # all four dimensions unlocked: the smallest is EASNet-S
        assert stage_smallest("scale") == Arch.preset("S")
    if stage == "kernel":
        assert stage_smallest("kernel") == dataclasses.replace(Arch.largest(), ks=(3,) * 16)
