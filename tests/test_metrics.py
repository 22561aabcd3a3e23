"""Accuracy metrics on hand-made errors."""

import pytest
import torch

from easnet_search.metrics import StereoMetrics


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
