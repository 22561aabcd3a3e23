"""Loss weights and masking; which dimensions each progressive-shrinking stage samples."""

import numpy as np
import pytest
import torch

from easnet_search import Arch
from easnet_search.train.loss import multiscale_loss, output_weights
from easnet_search.train.stages import STAGE_ORDER, paper_stages, sample_stage_arch, scaled_stages


@pytest.mark.parametrize("n, expected", [(4, [1 / 3, 2 / 3, 1, 1]), (6, [1 / 3, 2 / 3, 1, 1, 1, 1])])
def test_output_weights(n, expected):
    assert output_weights(n) == pytest.approx(expected)


def test_loss_zero_for_exact_outputs_and_ignores_invalid_pixels():
    gt = torch.full((1, 48, 96), 12.0)
    gt[:, :, :10] = 0  # invalid
    gt[:, :5] = 500  # beyond max disparity: invalid too
    # pyramid maps at 1/3 and 1/6 (values in their own pixel units), then refined maps at 1/2 and full size
    outs = [torch.full((1, 8, 16), 2.0), torch.full((1, 16, 32), 4.0), torch.full((1, 24, 48), 6.0), gt.clone()]
    outs[-1][:, :, :10] = 99.0  # errors at invalid pixels must not count
    outs[-1][:, :5] = 1.0
    assert float(multiscale_loss(outs, gt)) == pytest.approx(0.0, abs=1e-6)


def test_loss_weights_coarse_outputs_less():
    gt = torch.full((1, 48, 96), 10.0)
    good = [torch.full((1, 8, 16), 10 / 6), torch.full((1, 16, 32), 10 / 3), torch.full((1, 24, 48), 5.0), gt.clone()]
    bad_coarse = [o.clone() for o in good]
    bad_coarse[0] += 1.0  # +6 px at full resolution, weight 1/3
    bad_fine = [o.clone() for o in good]
    bad_fine[-1] += 6.0  # +6 px, weight 1
    lc, lf = float(multiscale_loss(bad_coarse, gt)), float(multiscale_loss(bad_fine, gt))
    assert lc == pytest.approx(lf / 3, rel=1e-4)


def test_stages_unlock_one_dimension_each():
    rng = np.random.default_rng(0)
    largest = Arch.largest()
    seen = {s: [sample_stage_arch(s, rng) for _ in range(60)] for s in STAGE_ORDER}
    assert all(a == largest for a in seen["large"])
    assert {k for a in seen["kernel"] for k in a.ks} == {3, 5, 7}
    assert all(set(a.e) == {8} and set(a.d) == {4} and a.s == 4 for a in seen["kernel"])
    assert {d for a in seen["depth"] for d in a.d} == {2, 3, 4} and all(set(a.e) == {8} for a in seen["depth"])
    assert {e for a in seen["width"] for e in a.e} == {2, 4, 6, 8} and all(a.s == 4 for a in seen["width"])
    assert {a.s for a in seen["scale"]} == {2, 3, 4}


def test_stage_sampling_is_seeded():
    a = [sample_stage_arch("scale", np.random.default_rng(5)) for _ in range(3)]
    b = [sample_stage_arch("scale", np.random.default_rng(5)) for _ in range(3)]
    assert a == b
    with pytest.raises(ValueError, match="unknown stage"):
        sample_stage_arch("huge", np.random.default_rng(0))


def test_recipes():
    paper = paper_stages(100)
    assert [s.name for s in paper] == list(STAGE_ORDER)
    assert paper[0].steps == 6400 and paper[0].lr == 1e-3
    assert all(s.steps == 2500 and s.lr == 5e-4 and s.lr_decay_every == 1000 for s in paper[1:])
    assert [s.subnets_per_step for s in paper] == [1, 1, 2, 4, 6]
    scaled = scaled_stages(100, 10)
    assert scaled[0].steps == 100 and all(s.steps == 10 for s in scaled[1:])
