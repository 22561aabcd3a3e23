"""The training loop's data: the resumable index sampler and the training set (synthetic worlds or a dataset)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
from torch.utils.data import DataLoader, Dataset, Sampler

if TYPE_CHECKING:
    from easnet_search.train.checkpoint_eval import CheckpointJudge

__all__ = ["DataSettings", "ResumableSampler", "RunAids", "build_train_set", "make_loader"]


class DataSettings(Protocol):
    """What of a ``trainer.TrainConfig`` the training data reads (a protocol: the trainer imports this module,
    never the reverse)."""

    data: str
    crop: tuple[int, int]
    synthetic_max_disp: float
    synthetic_size: tuple[int, int] | None
    synthetic_layers: tuple[int, int]
    synthetic_thin: float
    synthetic_plain: float
    synthetic_scales: tuple[float, ...]
    synthetic_objects: float
    num_workers: int
    seed: int
    device: str


class ResumableSampler(Sampler[int]):
    """Dataset indices from position ``start`` on: seeded permutations epoch after epoch, split over ranks."""

    def __init__(self, n: int, count: int, seed: int, start: int = 0, rank: int = 0, world: int = 1) -> None:
        self.n, self.count, self.seed, self.start, self.rank, self.world = n, count, seed, start, rank, world
        # a permutation of a huge (synthetic) index space is pointless: every index is a fresh scene
        self.shuffle = n <= 1_000_000

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[int]:
        cached_epoch, perm = -1, None
        for k in range(self.count):
            p = self.start + k * self.world + self.rank
            epoch, pos = divmod(p, self.n)
            if not self.shuffle:
                yield pos
                continue
            if epoch != cached_epoch:
                perm = np.random.default_rng([self.seed, epoch]).permutation(self.n)
                cached_epoch = epoch
            assert perm is not None
            yield int(perm[pos])


@dataclass
class RunAids:
    """What a run may add to its stages: real unlabeled data, a checkpoint judge, the time spent before a resume."""

    real: Dataset | None
    judge: CheckpointJudge | None
    elapsed: float  # seconds of the run before this process
    t0: float = field(default_factory=time.perf_counter)

    def seconds(self) -> float:
        """Seconds of the run so far, over every process that ran it."""
        return self.elapsed + time.perf_counter() - self.t0


def make_loader(
    dataset: Dataset, batch: int, steps: int, start: int, seed: int, cfg: DataSettings, rank: int, world: int
) -> DataLoader:
    """Batches of ``dataset`` for ``steps`` steps from step ``start`` on (resumable: the same indices again)."""
    sampler = ResumableSampler(
        len(dataset), steps * batch, seed=seed, start=start * batch * world, rank=rank, world=world
    )
    return DataLoader(
        dataset,
        batch_size=batch,
        sampler=sampler,
        num_workers=cfg.num_workers,
        persistent_workers=False,
        pin_memory=cfg.device.startswith("cuda"),
        drop_last=True,
    )


def _world(cfg: DataSettings, k: int, size: tuple[int, int], zoom: float) -> Dataset:
    """The synthetic scenes of zoom level ``k``: the layered world, mixed with the object world's share."""
    from easnet_search.data import SyntheticStereo
    from easnet_search.data.synth_objects import ObjectStereo, SyntheticMix

    # the first world keeps the run's seed, so a single-scale run renders what it always did
    seed = cfg.seed if k == 0 else cfg.seed + 7919 * k
    layered = SyntheticStereo(
        length=10**9,
        size=size,
        max_disp=cfg.synthetic_max_disp * zoom,
        seed=seed,
        layers=cfg.synthetic_layers,
        thin=cfg.synthetic_thin,
        plain=cfg.synthetic_plain,
    )
    if cfg.synthetic_objects <= 0:
        return layered
    objects = ObjectStereo(length=10**9, size=size, max_disp=cfg.synthetic_max_disp * zoom, seed=seed + 104729)
    if cfg.synthetic_objects >= 1:
        return objects
    return SyntheticMix([layered, objects], [1 - cfg.synthetic_objects, cfg.synthetic_objects], seed=seed)


def build_train_set(cfg: DataSettings) -> Dataset:
    """Normalised training samples: synthetic scenes (rendered at crop size, or larger and randomly cropped, as
    real training crops a larger image), or a user dataset with random crops."""
    from easnet_search.data import EvalTransform, Interleaved, TrainAugment, make_dataset

    if cfg.data == "synthetic":
        base = tuple(cfg.synthetic_size or cfg.crop)
        worlds = []
        for k, zoom in enumerate(cfg.synthetic_scales):
            size = (round(base[0] * zoom), round(base[1] * zoom))
            synthetic = _world(cfg, k, size, zoom)
            if size == tuple(cfg.crop):
                worlds.append(EvalTransform().wrap(synthetic))
            else:
                worlds.append(TrainAugment(synthetic, crop=cfg.crop, seed=cfg.seed + k))
        return worlds[0] if len(worlds) == 1 else Interleaved(worlds)
    return TrainAugment(make_dataset(cfg.data), crop=cfg.crop, seed=cfg.seed)
