"""Accuracy metrics on hand-made errors."""

import math

import pytest
import torch

from easnet_search.metrics import StereoMetrics, mean_over_pairs


def test_metrics_known_errors():
    gt = torch.tensor([[[10.0, 10.0, 100.0, 0.0, 50.0]]])  # the 0 is invalid
    pred = torch.tensor([[[10.5, 12.5, 104.0, 7.0, 50.0]]])
    m = StereoMetrics()
    m.update(pred, gt)
    s = m.summary()
    assert s["pixels"] == 4 and s["pairs"] == 1
    assert s["epe"] == pytest.approx((0.5 + 2.5 + 4.0 + 0.0) / 4)
    assert s["bad1"] == pytest.approx(50.0) and s["bad2"] == pytest.approx(50.0) and s["bad3"] == pytest.approx(25.0)
    assert s["d1"] == pytest.approx(0.0)  # 4 px error at 100 px is under 5 %


def test_metrics_accumulate_and_check_shapes():
    m = StereoMetrics()
    m.update(torch.ones(2, 4, 4) * 5, torch.ones(2, 4, 4))
    assert m.summary()["d1"] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="differ in shape"):
        m.update(torch.ones(1, 4, 4), torch.ones(1, 4, 5))


# errors 0.5, 2.5, 4, 1.5, 0, 5 on ground truth 10, 10, 100, 20, 50, 40 (the 0 is invalid, the 250 is beyond 192)
GT = torch.tensor([[[10.0, 10.0, 100.0, 20.0, 50.0, 40.0, 0.0, 250.0]]])
PRED = torch.tensor([[[10.5, 12.5, 104.0, 21.5, 50.0, 45.0, 9.0, 260.0]]])
# by hand over the six valid pixels: EPE 13.5 / 6; bad-1: 2.5, 4, 1.5, 5; bad-2: 2.5, 4, 5; bad-3: 4, 5;
# D1: 5 px at 40 (12.5 %) only, as 4 px at 100 is 4 % of the truth
HAND = {"epe": 13.5 / 6, "bad1": 400 / 6, "bad2": 300 / 6, "bad3": 200 / 6, "d1": 100 / 6}


@pytest.mark.parametrize("metric", sorted(HAND))
def test_each_metric_by_hand(metric):
    m = StereoMetrics()
    m.update(PRED, GT)
    assert m.summary()["pixels"] == 6
    assert m.summary()[metric] == pytest.approx(HAND[metric])


def test_unbounded_range_scores_every_ground_truth_pixel():
    m = StereoMetrics()
    m.update(PRED, GT, max_disp=math.inf)
    s = m.summary()
    # the 250 px pixel joins with a 10 px error: > 3 px and 4 % of 250, so bad-k but not D1
    assert s["pixels"] == 7
    assert (
        s["epe"] == pytest.approx(23.5 / 7)
        and s["bad3"] == pytest.approx(300 / 7)
        and s["d1"] == pytest.approx(100 / 7)
    )


def test_mask_keeps_only_its_pixels():
    mask = torch.tensor([[[False, True, True, False, False, True, True, True]]])
    m = StereoMetrics()
    m.update(PRED, GT, mask)
    s = m.summary()
    # valid and masked: errors 2.5, 4, 5 (the 0 and the 250 stay out)
    assert s["pixels"] == 3
    assert s["epe"] == pytest.approx(11.5 / 3) and s["bad1"] == pytest.approx(100.0)
    assert s["bad3"] == pytest.approx(200 / 3) and s["d1"] == pytest.approx(100 / 3)
    with pytest.raises(ValueError, match="mask"):
        m.update(PRED, GT, mask[..., :4])


def test_mean_over_pairs_weighs_pairs_alike():
    a = {"epe": 1.0, "bad1": 10.0, "bad2": 5.0, "bad3": 2.0, "d1": 1.0, "pixels": 10}
    b = {"epe": 3.0, "bad1": 30.0, "bad2": 15.0, "bad3": 6.0, "d1": 3.0, "pixels": 1000}
    mean = mean_over_pairs([a, b])
    assert mean == {"epe": 2.0, "bad1": 20.0, "bad2": 10.0, "bad3": 4.0, "d1": 2.0, "pairs": 2}
    assert mean_over_pairs([]) == {"pairs": 0}
