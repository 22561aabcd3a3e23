"""Progressive shrinking: the training stages and the sub-networks each one samples."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from easnet_search.arch import (
    DEPTH_CHOICES,
    EXPAND_CHOICES,
    KERNEL_CHOICES,
    NUM_BLOCKS,
    NUM_UNITS,
    SCALE_CHOICES,
    Arch,
)

# How each elastic dimension is drawn once a stage has unlocked it.
_DIMENSIONS: dict[str, Callable[[Arch, np.random.Generator], Arch]] = {
    "kernel": lambda a, rng: replace(a, ks=tuple(int(k) for k in rng.choice(KERNEL_CHOICES, NUM_BLOCKS))),
    "depth": lambda a, rng: replace(a, d=tuple(int(d) for d in rng.choice(DEPTH_CHOICES, NUM_UNITS))),
    "width": lambda a, rng: replace(a, e=tuple(int(e) for e in rng.choice(EXPAND_CHOICES, NUM_BLOCKS))),
    "scale": lambda a, rng: replace(a, s=int(rng.choice(SCALE_CHOICES))),
}
# Each elastic dimension at its smallest setting.
_SMALLEST: dict[str, Callable[[Arch], Arch]] = {
    "kernel": lambda a: replace(a, ks=(min(KERNEL_CHOICES),) * NUM_BLOCKS),
    "depth": lambda a: replace(a, d=(min(DEPTH_CHOICES),) * NUM_UNITS),
    "width": lambda a: replace(a, e=(min(EXPAND_CHOICES),) * NUM_BLOCKS),
    "scale": lambda a: replace(a, s=min(SCALE_CHOICES)),
}
#: stage order of the paper (section 3.2): each stage unlocks one more elastic dimension
STAGE_ORDER: tuple[str, ...] = ("large", "kernel", "depth", "width", "scale")
#: sub-networks sampled (and gradients summed) per step in each stage, as in the reference
SUBNETS_PER_STEP: dict[str, int] = {"large": 1, "kernel": 1, "depth": 2, "width": 4, "scale": 6}


def unlocked(stage: str) -> tuple[str, ...]:
    """The elastic dimensions sampled in ``stage`` (cumulative in paper order)."""
    if stage not in STAGE_ORDER:
        raise ValueError(f"unknown stage {stage!r}; stages are {list(STAGE_ORDER)}")
    return STAGE_ORDER[1 : STAGE_ORDER.index(stage) + 1]


def sample_stage_arch(stage: str, rng: np.random.Generator) -> Arch:
    """One sub-network for a training step of ``stage``: the largest net with the unlocked dimensions random."""
    arch = Arch.largest()
    for dim in unlocked(stage):
        arch = _DIMENSIONS[dim](arch, rng)
    return arch


def stage_smallest(stage: str) -> Arch:
    """The smallest sub-network ``stage`` samples: the largest net with every unlocked dimension at its minimum."""
    arch = Arch.largest()
    for dim in unlocked(stage):
        arch = _SMALLEST[dim](arch)
    return arch


@dataclass(frozen=True)
class StageConfig:
    """One training stage: its length, learning-rate schedule and sub-networks per step."""

    name: str
    steps: int
    lr: float
    lr_decay_every: int  # steps between halvings of the learning rate
    lr_gamma: float = 0.5
    subnets_per_step: int = 1

    def __post_init__(self) -> None:
        unlocked(self.name)
        if self.steps < 0 or self.lr <= 0 or self.lr_decay_every <= 0 or self.subnets_per_step < 1:
            raise ValueError(f"stage {self.name}: steps >= 0, lr > 0, lr_decay_every > 0, subnets_per_step >= 1 needed")


def paper_stages(steps_per_epoch: int) -> list[StageConfig]:
    """The paper's GPU recipe: 64 epochs of the full net at 1e-3, then four 25-epoch stages at 5e-4 halved every 10."""
    e = steps_per_epoch
    out = [StageConfig("large", 64 * e, 1e-3, 10 * e, 0.5, 1)]
    out += [StageConfig(s, 25 * e, 5e-4, 10 * e, 0.5, SUBNETS_PER_STEP[s]) for s in STAGE_ORDER[1:]]
    return out


def scaled_stages(
    large_steps: int, stage_steps: int, lr_large: float = 1e-3, lr_stage: float = 5e-4
) -> list[StageConfig]:
    """The paper's recipe shortened to a step budget: the rate halves after every 40 % of a stage (10 of 25 epochs)."""
    out = [StageConfig("large", large_steps, lr_large, max(1, int(large_steps * 0.4)), 0.5, 1)]
    out += [
        StageConfig(s, stage_steps, lr_stage, max(1, int(stage_steps * 0.4)), 0.5, SUBNETS_PER_STEP[s])
        for s in STAGE_ORDER[1:]
    ]
    return out
