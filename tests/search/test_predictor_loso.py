"""Leave-one-scene-out validation: each pair ranked by a model fitted on the others."""

from __future__ import annotations

import numpy as np
import pytest

from easnet_search.arch import Arch
from easnet_search.search.accuracy_target import PAIRS_RESOLUTIONS
from easnet_search.search.accuracy_terms import pair_term
from easnet_search.search.encoding import arch_flops
from easnet_search.search.predictor.dataset import AccuracyData
from easnet_search.search.predictor.loso import leave_one_scene_out, pair_names

RES = ((270, 480), (540, 960))


def _data(contrary: str | None = None, n: int = 40, resolutions: tuple = RES) -> AccuracyData:
    """Rows whose error on every pair falls with FLOPs (plus a pair offset and a little noise); ``contrary``: one
    pair where it rises instead."""
    rng = np.random.default_rng(0)
    archs = []
    while len(archs) < n:
        a = Arch.sample(rng).canonical()
        if a not in archs:
            archs.append(a)
    terms = []
    for a in archs:
        t = {}
        for r in resolutions:
            g = arch_flops(a, r) / 1e10
            for k, pair in enumerate(("p0", "p1", "p2", "p3")):
                slope = 1.0 if pair == contrary else -1.0
                t[pair_term(r, pair, "epe")] = 10 + k + slope * g + 0.01 * rng.standard_normal()
        terms.append(t)
    epe = np.array([np.mean(list(t.values())) for t in terms])
    return AccuracyData(tuple(archs), epe, "0" * 64, "mem.csv", target="real-pairs", terms=tuple(terms))


def test_pairs_that_agree_are_each_ranked_by_a_model_of_the_others() -> None:
    data = _data()
    assert pair_names(data) == ["p0", "p1", "p2", "p3"]
    report = leave_one_scene_out(data, model="ridge", folds=4, resolutions=RES)
    assert [p.pair for p in report.pairs] == ["p0", "p1", "p2", "p3"]
    assert set(report.pairs[0].tau) == {"270x480", "540x960"}
    assert report.mean("tau") > 0.3 and report.mean("flops_tau") > 0.8 and report.mean("others_tau") > 0.8
    assert np.isnan(report.mean("fixed_tau")) and report.to_json()["mean"]["fixed_tau"] is None


def test_a_pair_unlike_the_others_shows_as_a_negative_tau_and_a_fixed_model_is_scored_too() -> None:
    data = _data(contrary="p2")
    report = leave_one_scene_out(
        data,
        model="ridge",
        folds=4,
        resolutions=RES,
        fixed=lambda archs, r: np.array([arch_flops(a, r) for a in archs]),
    )
    by = {p.pair: p for p in report.pairs}
    assert np.mean(list(by["p2"].tau.values())) < -0.3  # the others' mean ranks it backwards: measured, not hidden
    assert np.mean(list(by["p0"].tau.values())) > 0.3
    assert np.mean(list(by["p2"].fixed_tau.values())) > 0.8  # FLOPs up = error up on p2


def test_it_names_what_it_needs() -> None:
    data = _data(n=6)
    with pytest.raises(ValueError, match="too few for 5 folds"):
        leave_one_scene_out(data, resolutions=RES)
    with pytest.raises(ValueError, match="unknown model"):
        leave_one_scene_out(_data(), model="nope", resolutions=RES)


def test_the_cli_reports_tau_per_held_out_pair_from_a_csv(tmp_path, capsys) -> None:
    import json

    from easnet_search.cli import main
    from easnet_search.search.accuracy_dataset import write_rows

    data = _data(n=24, resolutions=PAIRS_RESOLUTIONS)  # the CLI ranks at every run resolution of the dataset
    rows = [
        {
            "arch": json.dumps(a.to_json()),
            "arch_id": a.id,
            "source": "design",
            "epe": f"{e + 20:.5f}",  # shifted to be an error >= 0: the ranks are the same
            "target": "real-pairs",
            "supernet": "0" * 64,
            "terms": json.dumps({k: v + 20 for k, v in t.items()}),
            "seconds": "1.0",
        }
        for a, e, t in zip(data.archs, data.epe, data.terms, strict=True)
    ]
    write_rows(tmp_path / "rp.csv", rows)
    argv = ["accuracy-predictor", "loso", "--data", str(tmp_path / "rp.csv"), "--model", "ridge", "--folds", "3"]
    assert main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [p["pair"] for p in report["pairs"]] == ["p0", "p1", "p2", "p3"]
    assert report["mean"]["flops_tau"] > 0.8 and report["predictor"] == "shipped"
    assert main(argv) == 0
    assert "mean" in capsys.readouterr().out
