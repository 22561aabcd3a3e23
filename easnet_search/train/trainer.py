"""The progressive-shrinking training loop: one process, or DDP under torchrun (gloo on CPU, nccl on CUDA)."""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import Dataset

from easnet_search.arch import Arch
from easnet_search.supernet import EASNet
from easnet_search.train.adapt import AdaptConfig, adapt_step, build_real_set
from easnet_search.train.checkpoint import load_checkpoint, save_checkpoint
from easnet_search.train.checkpoint_eval import CheckpointJudge, EvalConfig
from easnet_search.train.loss import distillation_loss, multiscale_loss, valid_mask
from easnet_search.train.stages import StageConfig, sample_stage_arch, stage_smallest
from easnet_search.train.train_data import ResumableSampler, RunAids, build_train_set, make_loader

__all__ = ["ResumableSampler", "TrainConfig", "TrainResult", "build_train_set", "step_archs", "train", "train_step"]

log = logging.getLogger(__name__)
CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.jsonl"


@dataclass
class TrainConfig:
    """Everything a training run needs; the defaults are a CPU-sized run (see ``paper_stages`` for the GPU recipe)."""

    out_dir: Path
    stages: list[StageConfig]
    data: str = "synthetic"
    crop: tuple[int, int] = (144, 288)
    batch_size: int = 4
    synthetic_max_disp: float = 192.0
    #: size the synthetic scenes are rendered at before the random crop (None: render at the crop size)
    synthetic_size: tuple[int, int] | None = None
    #: (min, max) foreground layers per synthetic scene
    synthetic_layers: tuple[int, int] = (4, 12)
    #: shares of thin structures and of textureless layers in synthetic scenes (0: the original world)
    synthetic_thin: float = 0.0
    synthetic_plain: float = 0.0
    #: zoom factors of the synthetic world: scenes alternate between them, each rendered at ``synthetic_size`` (or
    #: the crop) times the factor with ``synthetic_max_disp`` times the factor, i.e. the same world seen nearer;
    #: (1, 1.875) covers Scene Flow at half scale (288x576, 96 px) and at full scale (540x1080, 180 px)
    synthetic_scales: tuple[float, ...] = (1.0,)
    #: the sandwich rule in the shrinking stages: every step also trains the largest sub-network (EASNet-L), so
    #: shrinking does not pull it down; the step then holds at least two sub-networks
    sandwich: bool = False
    #: the full sandwich rule (BigNAS): every shrinking step also trains the stage's smallest sub-network, after
    #: the largest when ``sandwich`` is on; the step then holds at least one sampled sub-network besides
    sandwich_smallest: bool = False
    #: in-place distillation (once-for-all, BigNAS): the weight of a term pulling every other sub-network of a
    #: shrinking step towards the largest one's detached outputs of the same step (0: off); needs ``sandwich``
    distill: float = 0.0
    num_workers: int = 1
    seed: int = 0
    device: str = "cpu"
    bf16: bool = True
    channels_last: bool = True
    log_every: int = 10
    checkpoint_every: int = 25
    init_weights: str | None = None
    #: share of synthetic scenes from the object world (``easnet_search.data.synth_objects``; 0: layers only)
    synthetic_objects: float = 0.0
    #: self-supervised adaptation on real unlabeled pairs beside the synthetic batches (None: off)
    adapt: AdaptConfig | None = None
    #: checkpoints judged on the real pairs and the synthetic held-out set every N steps (None: off)
    evaluation: EvalConfig | None = None

    def __post_init__(self) -> None:
        size = self.synthetic_size
        if size is not None and (size[0] < self.crop[0] or size[1] < self.crop[1]):
            raise ValueError(f"synthetic_size {tuple(size)} must be at least the crop {tuple(self.crop)}")
        if not self.synthetic_scales or any(not (1.0 <= z <= 8.0) for z in self.synthetic_scales):
            raise ValueError(f"synthetic_scales must be factors in [1, 8], got {tuple(self.synthetic_scales)!r}")
        if not (math.isfinite(self.distill) and self.distill >= 0):
            raise ValueError(f"distill is the weight of the distillation term, a number >= 0; got {self.distill!r}")
        if self.distill and not self.sandwich:
            raise ValueError("distill needs sandwich: the teacher is the largest sub-network trained in the same step")
        if self.distill and self.adapt is not None:
            raise ValueError("distill and adaptation to real images do not combine (yet)")
        if not 0.0 <= self.synthetic_objects <= 1.0:
            raise ValueError(f"synthetic_objects is a share in [0, 1], got {self.synthetic_objects!r}")

    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable view (for the checkpoint and the metrics log)."""
        d = asdict(self)
        d["out_dir"] = str(self.out_dir)
        d["stages"] = [asdict(s) for s in self.stages]
        d["crop"] = list(self.crop)
        d["synthetic_size"] = list(self.synthetic_size) if self.synthetic_size else None
        d["synthetic_layers"] = list(self.synthetic_layers)
        d["synthetic_scales"] = list(self.synthetic_scales)
        return json.loads(json.dumps(d))  # nested tuples as lists


def step_archs(stage: StageConfig, sandwich: bool, smallest: bool, rng: np.random.Generator) -> list[Arch]:
    """The sub-networks of one training step of ``stage``, in order: the largest (``sandwich``), the stage's
    smallest (``smallest``), then sampled ones up to the stage's count, at least one (none fixed in ``large``)."""
    fixed = []
    if stage.name != "large":
        fixed += [Arch.largest()] if sandwich else []
        fixed += [stage_smallest(stage.name)] if smallest else []
    n_sampled = max(1, stage.subnets_per_step - len(fixed)) if fixed else stage.subnets_per_step
    return fixed + [sample_stage_arch(stage.name, rng) for _ in range(n_sampled)]


def _dist_setup(device: str) -> tuple[int, int, torch.device]:
    if "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    if dist.is_initialized():
        rank, world = dist.get_rank(), dist.get_world_size()
        if device.startswith("cuda"):
            dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", rank)) % torch.cuda.device_count())
            torch.cuda.set_device(dev)
            return rank, world, dev
        return rank, world, torch.device(device)
    return 0, 1, torch.device(device)


def _initial_net(cfg: TrainConfig) -> EASNet:
    if cfg.init_weights:
        return EASNet.load(cfg.init_weights)
    with torch.random.fork_rng(devices=[]):  # seeded init without disturbing the caller's global RNG
        torch.manual_seed(cfg.seed)
        return EASNet()


def _batch_to(batch: dict[str, torch.Tensor], dev: torch.device, channels_last: bool) -> tuple[torch.Tensor, ...]:
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    left = batch["left"].to(dev, non_blocking=True).contiguous(memory_format=fmt)
    right = batch["right"].to(dev, non_blocking=True).contiguous(memory_format=fmt)
    return left, right, batch["disp"].to(dev, non_blocking=True)


@dataclass
class StepLosses:
    """What one training step's sub-networks gave: summed losses, summed distillation terms, the last outputs."""

    total: float
    distill: float
    outputs: list[torch.Tensor]


def train_step(
    model: torch.nn.Module,
    left: torch.Tensor,
    right: torch.Tensor,
    gt: torch.Tensor,
    archs: list[Arch],
    amp: contextlib.AbstractContextManager[Any],
    distill: float = 0.0,
    world: int = 1,
) -> StepLosses:
    """Forward and backward of every sub-network of one step (gradients summed; the optimizer step is the caller's).

    With ``distill`` > 0 the first sub-network must be the largest (the sandwich rule) and is the teacher: every
    later one adds ``distill`` times its distillation loss against the teacher's detached outputs.
    """
    if distill and (not archs or archs[0] != Arch.largest()):
        raise ValueError("distillation needs the largest sub-network first in the step (the sandwich rule)")
    total = kd_total = 0.0
    teacher: list[torch.Tensor] | None = None
    outputs: list[torch.Tensor] = []
    for k, arch in enumerate(archs):
        last = k == len(archs) - 1
        # DDP reduces gradients once, on the step's last backward
        sync = model.no_sync() if (world > 1 and not last) else contextlib.nullcontext()  # type: ignore[operator]
        with sync:
            with amp:
                outputs = model(left, right, arch)
            loss = multiscale_loss(outputs, gt)
            if teacher is not None:
                kd = distillation_loss(outputs, teacher)
                kd_total += float(kd.detach())
                loss = loss + distill * kd
            loss.backward()
        if distill and k == 0:
            teacher = [o.detach() for o in outputs]
        total += float(loss.detach())
    return StepLosses(total, kd_total, outputs)


@dataclass
class TrainResult:
    """What a training run leaves: the trained supernet (this process's replica) and where it was written."""

    net: EASNet
    weights: Path


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> TrainResult:
    """Run (or resume) every stage of ``cfg``; rank 0 writes stage weights and the final supernet."""
    rank, world, dev = _dist_setup(cfg.device)
    out = Path(cfg.out_dir)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    net = _initial_net(cfg)
    ckpt: dict[str, Any] | None = None
    if resume and (out / CHECKPOINT).is_file():
        ckpt = load_checkpoint(out / CHECKPOINT)
        net.load_state_dict(ckpt["model"])
        log.info("resuming at stage %d step %d", ckpt["stage_index"], ckpt["step"])
    net = net.to(dev)
    if cfg.channels_last:
        net = net.to(memory_format=torch.channels_last)
    model: torch.nn.Module = net
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(net, find_unused_parameters=True)
    dataset = build_train_set(cfg)
    aids = RunAids(
        build_real_set(cfg.adapt, cfg.crop, out, cfg.seed) if cfg.adapt else None,
        CheckpointJudge(cfg.evaluation, out, METRICS) if cfg.evaluation and rank == 0 else None,
        float(ckpt.get("elapsed", 0.0)) if ckpt else 0.0,
    )
    first_stage = ckpt["stage_index"] if ckpt else 0
    for si in range(first_stage, len(cfg.stages)):
        stage = cfg.stages[si]
        resuming_here = ckpt is not None and ckpt["stage_index"] == si
        start = int(ckpt["step"]) if resuming_here and ckpt else 0
        if stage.name == "width" and start == 0:
            net.sort_channels_()  # before width shrinking (the narrow widths keep the important channels)
        _run_stage(
            cfg,
            si,
            stage,
            net,
            model,
            dataset,
            start,
            ckpt if resuming_here else None,
            rank,
            world,
            dev,
            progress,
            aids,
        )
        if rank == 0:
            net.save(out / f"stage{si}_{stage.name}.safetensors")
        ckpt = None
    final = out / "supernet.safetensors"
    if rank == 0:
        net.save(final)
    if world > 1:
        dist.barrier()
    return TrainResult(net, final)


def _run_stage(
    cfg: TrainConfig,
    si: int,
    stage: StageConfig,
    net: EASNet,
    model: torch.nn.Module,
    dataset: Dataset,
    start: int,
    ckpt: dict[str, Any] | None,
    rank: int,
    world: int,
    dev: torch.device,
    progress: bool,
    aids: RunAids,
) -> None:
    opt = torch.optim.Adam(net.parameters(), lr=stage.lr, betas=(0.9, 0.999))
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=stage.lr_decay_every, gamma=stage.lr_gamma)
    # the same arch stream on every rank (DDP needs the same sub-network everywhere in a step)
    arch_rng = np.random.default_rng([cfg.seed, si])
    if ckpt is not None:
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        arch_rng.bit_generator.state = json.loads(ckpt["arch_rng"])
    remaining = stage.steps - start
    if remaining <= 0:
        return
    loader = make_loader(dataset, cfg.batch_size, remaining, start, cfg.seed + si, cfg, rank, world)
    real = None
    if aids.real is not None and cfg.adapt is not None:
        real = iter(make_loader(aids.real, cfg.adapt.batch_size, remaining, start, cfg.seed + si, cfg, rank, world))
    offset = sum(s.steps for s in cfg.stages[:si])  # the run's global step at this stage's step 0
    if aids.judge is not None and aids.judge.due(offset + start):
        aids.judge.run(net, offset + start, {"stage": stage.name, "hours": aids.seconds() / 3600})
    bar = None
    if progress and rank == 0:
        from tqdm import tqdm

        bar = tqdm(total=stage.steps, initial=start, desc=f"{si}:{stage.name}", dynamic_ncols=True)
    model.train()
    t_last, steps_since = time.perf_counter(), 0
    amp = torch.autocast(dev.type, dtype=torch.bfloat16, enabled=cfg.bf16)
    out = Path(cfg.out_dir)
    for step, batch in enumerate(loader, start=start):
        left, right, gt = _batch_to(batch, dev, cfg.channels_last)
        opt.zero_grad(set_to_none=True)
        archs = step_archs(stage, cfg.sandwich, cfg.sandwich_smallest, arch_rng)
        if real is not None and cfg.adapt is not None:
            real_batch = _batch_to(next(real), dev, cfg.channels_last)
            losses = adapt_step(model, (left, right, gt), real_batch, archs, amp, cfg.adapt)  # type: ignore[assignment]
        else:
            losses = train_step(model, left, right, gt, archs, amp, distill=cfg.distill, world=world)
        total = losses.total
        opt.step()
        sched.step()
        steps_since += 1
        with torch.no_grad():
            mask = valid_mask(gt)
            epe = float((losses.outputs[-1].detach().float() - gt).abs()[mask].mean()) if bool(mask.any()) else math.nan
        if rank == 0:
            done = step + 1
            if done % cfg.log_every == 0 or done == stage.steps:
                now = time.perf_counter()
                rate = steps_since / max(now - t_last, 1e-9)
                t_last, steps_since = now, 0
                record = {
                    "stage": stage.name,
                    "stage_index": si,
                    "step": done,
                    "loss": total / len(archs),
                    "distill": losses.distill / max(1, len(archs) - 1) if cfg.distill else None,  # type: ignore[union-attr]
                    "epe": epe,
                    "lr": sched.get_last_lr()[0],
                    "steps_per_s": rate,
                    "time": time.time(),
                }
                if cfg.adapt is not None:
                    record["terms"] = {k: v / len(archs) for k, v in losses.terms.items()}  # type: ignore[union-attr]
                with open(out / METRICS, "a") as f:
                    f.write(json.dumps(record) + "\n")
                log.info(
                    "stage %s step %d: loss %.3f, EPE %.2f px, %.3f steps/s",
                    stage.name,
                    done,
                    record["loss"],
                    epe,
                    rate,
                )
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{total / len(archs):.3f}", epe=f"{epe:.2f}")
            judge_now = aids.judge is not None and aids.judge.due(offset + done)
            if done % cfg.checkpoint_every == 0 or done == stage.steps or judge_now:
                save_checkpoint(
                    out / CHECKPOINT,
                    {
                        "model": net.state_dict(),
                        "optimizer": opt.state_dict(),
                        "scheduler": sched.state_dict(),
                        "arch_rng": json.dumps(arch_rng.bit_generator.state),
                        "stage_index": si,
                        "step": done,
                        "config": json.dumps(cfg.to_json()),
                        "elapsed": aids.seconds(),
                    },
                )
            if judge_now and aids.judge is not None:
                aids.judge.run(net, offset + done, {"stage": stage.name, "hours": aids.seconds() / 3600})
    if bar is not None:
        bar.close()
