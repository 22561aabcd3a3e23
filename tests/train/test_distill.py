"""In-place distillation: the loss term, its targets, and one training step with the largest net as teacher."""

from __future__ import annotations

import contextlib
from pathlib import Path

import pytest
import torch

from easnet_search import Arch, EASNet
from easnet_search.train import StageConfig, TrainConfig
from easnet_search.train.loss import distillation_loss, multiscale_loss
from easnet_search.train.stages import stage_smallest
from easnet_search.train.trainer import train_step


def _maps(seed: int, sizes: list[tuple[int, int]]) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.rand(2, h, w, generator=g) * 20 for h, w in sizes]


SIZES = [(3, 6), (6, 12), (12, 24), (24, 48), (48, 96)]


def test_the_term_is_zero_against_itself_and_positive_against_another_answer():
    teacher = _maps(0, SIZES)
    assert float(distillation_loss(teacher, teacher)) == 0.0
    assert float(distillation_loss(_maps(1, SIZES), teacher)) > 0.1


def test_fewer_scales_are_matched_from_the_finest_end():
    """A sub-network with fewer pyramid scales is compared with the teacher's finest maps, not its coarsest."""
    teacher = _maps(0, SIZES)
    assert float(distillation_loss(teacher[2:], teacher)) == 0.0
    assert float(distillation_loss(teacher[:3], teacher)) > 0.1
    with pytest.raises(ValueError, match="fewer than the student"):
        distillation_loss(teacher, teacher[1:])


def test_no_gradient_reaches_the_teacher_through_its_target():
    teacher = [t.requires_grad_() for t in _maps(0, SIZES)]
    student = [t.requires_grad_() for t in _maps(1, SIZES)]
    distillation_loss(student, teacher).backward()
    assert all(t.grad is None for t in teacher)
    assert all(s.grad is not None and float(s.grad.abs().sum()) > 0 for s in student)


def test_the_term_is_computed_at_full_resolution_over_every_pixel():
    """Disparities at a coarse scale are upsampled with values rescaled, as the ground-truth loss does."""
    coarse = torch.full((1, 4, 8), 2.0)
    fine = torch.full((1, 8, 16), 4.0)  # the same answer one scale finer, in its own pixels
    # three outputs so the weights are 1/3, 2/3, 1; both lists hold the same answer at every scale
    a = [coarse, fine, torch.full((1, 16, 32), 8.0)]
    assert float(distillation_loss(a, a)) == 0.0
    b = [torch.full((1, 4, 8), 2.5), fine, a[2]]  # 0.5 coarse px = 2 full-res px off: smooth-L1 1.5, weight 1/3
    assert float(distillation_loss(b, a)) == pytest.approx(1.5 / 3)


@pytest.fixture(scope="module")
def tiny_step():
    torch.manual_seed(0)
    net = EASNet().train()
    g = torch.Generator().manual_seed(3)
    left, right = torch.randn(1, 3, 48, 96, generator=g), torch.randn(1, 3, 48, 96, generator=g)
    gt = torch.rand(1, 48, 96, generator=g) * 20 + 1
    return net, left, right, gt


def test_the_teacher_alone_trains_as_without_distillation(tiny_step):
    net, left, right, gt = tiny_step
    plain = train_step(net, left, right, gt, [Arch.largest()], contextlib.nullcontext())
    net.zero_grad()
    taught = train_step(net, left, right, gt, [Arch.largest()], contextlib.nullcontext(), distill=1.0)
    net.zero_grad()
    assert taught.distill == 0.0 and taught.total == pytest.approx(plain.total, rel=1e-6)


def test_a_student_adds_its_weighted_term_and_the_gradients_of_both(tiny_step):
    net, left, right, gt = tiny_step
    archs = [Arch.largest(), stage_smallest("scale")]
    with torch.no_grad():  # eval-free reference: the same passes in train mode, without gradients
        outs = [net(left, right, a) for a in archs]
        expected_kd = float(distillation_loss(outs[1], outs[0]))
        gt_losses = [float(multiscale_loss(o, gt)) for o in outs]
    for weight in (0.5, 2.0):
        net.zero_grad()
        step = train_step(net, left, right, gt, archs, contextlib.nullcontext(), distill=weight)
        assert step.distill == pytest.approx(expected_kd, rel=1e-4) and expected_kd > 0
        assert step.total == pytest.approx(sum(gt_losses) + weight * expected_kd, rel=1e-4)
    assert any(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in net.parameters())
    net.zero_grad()
    with pytest.raises(ValueError, match="largest sub-network first"):
        train_step(net, left, right, gt, archs[::-1], contextlib.nullcontext(), distill=1.0)


def test_the_config_names_what_distillation_needs(tmp_path: Path):
    stages = [StageConfig("scale", 1, 1e-4, 1, subnets_per_step=2)]
    with pytest.raises(ValueError, match="needs sandwich"):
        TrainConfig(out_dir=tmp_path, stages=stages, distill=1.0)
    with pytest.raises(ValueError, match=">= 0"):
        TrainConfig(out_dir=tmp_path, stages=stages, distill=-0.5, sandwich=True)
    assert TrainConfig(out_dir=tmp_path, stages=stages, distill=1.0, sandwich=True).to_json()["distill"] == 1.0
