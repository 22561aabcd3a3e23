"""Training crop/normalisation and the evaluation transform."""

from __future__ import annotations

import pytest
import torch
from torch.utils.data import Dataset

from easnet_search import stereo
from easnet_search.data import EvalTransform, TrainAugment, denormalize, normalize
from easnet_search.stereo import IMAGENET_MEAN, IMAGENET_STD


class Coordinates(Dataset):
    """Pixels encode their position: left = x / W, right = y / H, disp = y * W + x + 1 (unique, all valid)."""

    def __init__(self, length: int = 3, size: tuple[int, int] = (20, 30)) -> None:
        self.length, self.size = length, size

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        h, w = self.size
        y, x = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
        return {
            "left": (x / w).expand(3, h, w).clone(),
            "right": (y / h).expand(3, h, w).clone(),
            "disp": y * w + x + 1 + index,
        }


def window(item: dict[str, torch.Tensor], w: int = 30) -> tuple[int, int]:
    """(y0, x0) of a crop of :class:`Coordinates` sample 0, from its disparity."""
    first = int(item["disp"][0, 0]) - 1
    return first // w, first % w


def test_normalize_uses_the_imagenet_statistics() -> None:
    # the published ImageNet statistics, written out: the mean colour maps to 0 and mean + std to 1, per channel
    assert IMAGENET_MEAN == (0.485, 0.456, 0.406) and IMAGENET_STD == (0.229, 0.224, 0.225)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1).expand(3, 2, 5)
    std = torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1).expand(3, 2, 5)
    torch.testing.assert_close(normalize(mean), torch.zeros(3, 2, 5))
    torch.testing.assert_close(normalize(mean + std), torch.ones(3, 2, 5))
    torch.testing.assert_close(normalize(torch.zeros(3, 2, 5)), -mean / std)
    # the dtype is kept (float64 gets the constants in float64: the mean colour maps to exactly 0), and denormalize
    # undoes normalize
    mean64 = torch.tensor([0.485, 0.456, 0.406], dtype=torch.float64).view(3, 1, 1).expand(3, 2, 5)
    assert torch.equal(normalize(mean64), torch.zeros(3, 2, 5, dtype=torch.float64))
    rgb = Coordinates()[0]["left"].double()
    assert normalize(rgb).dtype == denormalize(rgb).dtype == torch.float64
    torch.testing.assert_close(denormalize(normalize(rgb)), rgb)
    # it is the network's own convention: the same as stereo.normalize_image on a batch of one
    torch.testing.assert_close(normalize(rgb), stereo.normalize_image(rgb[None])[0])


def test_crop_is_the_same_window_everywhere() -> None:
    aug = TrainAugment(Coordinates(), crop=(8, 12), seed=0)
    item = aug[0]
    assert item["left"].shape == (3, 8, 12) and item["disp"].shape == (8, 12)
    y0, x0 = window(item)
    left = denormalize(item["left"])
    right = denormalize(item["right"])
    torch.testing.assert_close(left[0, 0, 0], torch.tensor(x0 / 30.0))
    torch.testing.assert_close(right[0, 0, 0], torch.tensor(y0 / 20.0))
    expected = Coordinates()[0]
    torch.testing.assert_close(item["disp"], expected["disp"][y0 : y0 + 8, x0 : x0 + 12])
    torch.testing.assert_close(item["left"], normalize(expected["left"][:, y0 : y0 + 8, x0 : x0 + 12]))


def test_deterministic_per_seed_epoch_index() -> None:
    a = TrainAugment(Coordinates(length=8), crop=(4, 4), seed=1)
    b = TrainAugment(Coordinates(length=8), crop=(4, 4), seed=1)
    assert all(torch.equal(a[i]["disp"], b[i]["disp"]) for i in range(8))
    epoch0 = [window(a[i]) for i in range(8)]
    a.set_epoch(1)
    epoch1 = [window(a[i]) for i in range(8)]
    assert epoch0 != epoch1
    a.set_epoch(0)
    assert [window(a[i]) for i in range(8)] == epoch0
    other_seed = TrainAugment(Coordinates(length=8), crop=(4, 4), seed=2)
    assert [window(other_seed[i]) for i in range(8)] != epoch0


def test_pads_small_images_with_invalid_disparity() -> None:
    aug = TrainAugment(Coordinates(size=(5, 7)), crop=(8, 10))
    item = aug[0]
    assert item["left"].shape == (3, 8, 10) and item["disp"].shape == (8, 10)
    assert float(item["disp"][5:].abs().max()) == 0.0 and float(item["disp"][:, 7:].abs().max()) == 0.0
    assert float(item["left"][:, 5:].abs().max()) == 0.0
    assert bool((item["disp"][:5, :7] > 0).all())


def test_colour_jitter_is_optional_and_deterministic() -> None:
    plain = TrainAugment(Coordinates(), crop=(8, 12), seed=0)[1]
    jit_a = TrainAugment(Coordinates(), crop=(8, 12), seed=0, color_jitter=True)[1]
    jit_b = TrainAugment(Coordinates(), crop=(8, 12), seed=0, color_jitter=True)[1]
    assert torch.equal(jit_a["left"], jit_b["left"])
    assert not torch.equal(jit_a["left"], plain["left"])
    assert torch.equal(jit_a["disp"], plain["disp"])


def test_eval_transform_only_normalises() -> None:
    sample = Coordinates()[0]
    out = EvalTransform()(sample)
    torch.testing.assert_close(out["left"], normalize(sample["left"]))
    torch.testing.assert_close(denormalize(out["right"]), sample["right"])
    assert torch.equal(out["disp"], sample["disp"])
    # The package's batch normalisation agrees.
    torch.testing.assert_close(out["left"], stereo.normalize_image(sample["left"][None])[0])
    wrapped = EvalTransform().wrap(Coordinates(length=2))
    assert len(wrapped) == 2 and torch.equal(wrapped[1]["left"], EvalTransform()(Coordinates()[1])["left"])


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="crop"):
        TrainAugment(Coordinates(), crop=(0, 4))
    with pytest.raises(ValueError, match="left"):
        EvalTransform()({"image": torch.zeros(3, 2, 2)})
