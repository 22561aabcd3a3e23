"""BN recalibration re-estimates statistics exactly and only from the batches given, on any module."""

import pytest
import torch
from torch import nn

from easnet_search import Arch, EASNet
from easnet_search.modules.bn_recalibration import recalibrate_bn


def _batch(seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(2, 3, 48, 96, generator=g), torch.randn(2, 3, 48, 96, generator=g)


def test_recalibration_is_the_average_over_batches():
    sub = EASNet().extract(Arch.preset("S"), recalibrate=None).eval()
    first_bn = sub.features.units[0][0].expand.bn
    conv = sub.features.units[0][0].expand.conv
    b1, b2 = _batch(1), _batch(2)
    assert recalibrate_bn(sub, [b1, b2], sub.trace) == 2
    means = [conv(torch.cat(b, 0)).mean((0, 2, 3)) for b in (b1, b2)]
    torch.testing.assert_close(first_bn.running_mean, (means[0] + means[1]) / 2, rtol=1e-4, atol=1e-5)
    assert not sub.training and all(not m.training for m in sub.modules() if isinstance(m, nn.BatchNorm2d))
    assert first_bn.momentum == 0.1


def test_recalibration_works_on_any_module_and_restores_its_modes():
    net = nn.Sequential(nn.Linear(4, 3), nn.BatchNorm1d(3), nn.Dropout(0.5)).train()
    g = torch.Generator().manual_seed(0)
    batches = [(torch.randn(8, 4, generator=g),) for _ in range(3)]
    assert recalibrate_bn(net, batches) == 3  # default pass: net(*batch)
    with torch.no_grad():
        means = [net[0](x).mean(0) for (x,) in batches]
    torch.testing.assert_close(net[1].running_mean, sum(means) / 3)
    assert net.training and net[1].training and net[2].training
    assert net[1].momentum == 0.1


def test_recalibration_changes_supernet_output_for_the_arch():
    net = EASNet().eval()
    arch = Arch.preset("M")
    left, right = _batch(3)
    with torch.no_grad():
        before = net(left, right, arch)
    recalibrate_bn(net, [_batch(4)], lambda lt, rt: net.trace(lt, rt, arch))
    with torch.no_grad():
        after = net(left, right, arch)
    assert not torch.allclose(before, after)


def test_recalibration_needs_batches():
    with pytest.raises(ValueError, match="at least one"):
        recalibrate_bn(EASNet().extract(Arch.preset("S"), recalibrate=None), [])


def test_extract_with_calibration_recalibrates_the_subnet():
    net = EASNet().eval()
    arch = Arch.preset("S")
    batches = [_batch(5)]
    sub = net.extract(arch, recalibrate=batches)
    manual = net.extract(arch, recalibrate=None)
    recalibrate_bn(manual, batches, manual.trace, channels_last=True)
    for a, b in zip(sub.state_dict().values(), manual.state_dict().values()):
        assert torch.equal(a, b)
    assert not torch.equal(
        sub.features.units[0][0].expand.bn.running_mean,
        net.extract(arch, recalibrate=None).features.units[0][0].expand.bn.running_mean,
    )


def test_channels_last_gives_the_same_statistics_and_the_default_layout_back():
    net = EASNet().eval()
    arch = Arch.preset("S")
    batches = [_batch(6), _batch(7)]
    plain = net.extract(arch, recalibrate=None)
    fast = net.extract(arch, recalibrate=None)
    recalibrate_bn(plain, batches, plain.trace)
    recalibrate_bn(fast, batches, fast.trace, channels_last=True)
    for (name, a), b in zip(plain.state_dict().items(), fast.state_dict().values()):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5, msg=name)
        assert b.is_contiguous(), name  # the weights are saved and run in the default layout
