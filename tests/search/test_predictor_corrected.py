"""A base predictor corrected to another target: per run resolution and refinement level, its ranking kept."""

from __future__ import annotations

import json

import numpy as np
import pytest

from easnet_search.arch import Arch
from easnet_search.search import predictor as P
from easnet_search.search.accuracy_target import PAIRS_RESOLUTIONS
from easnet_search.search.accuracy_terms import pair_term
from easnet_search.search.predictor.corrected import CorrectedModel, fit_correction
from easnet_search.search.predictor.dataset import AccuracyData

#: what the real scenes do that the base does not: a level per run resolution and per refinement depth
LEVEL = {(270, 480): 1.0, (360, 640): 1.6, (540, 960): 3.1}
R_LEVEL = {0: 0.6, 1: -0.2, 2: 0.0}


def _data(n: int = 40) -> AccuracyData:
    base = P.AccuracyPredictor.default()
    rng = np.random.default_rng(3)
    archs = list(dict.fromkeys(Arch.sample(rng).canonical() for _ in range(n)))
    terms = [{} for _ in archs]
    for res in PAIRS_RESOLUTIONS:
        pred = base.at(res).predict(archs)
        for t, a, p in zip(terms, archs, pred, strict=True):
            for k, pair in enumerate(("p0", "p1")):
                t[pair_term(res, pair, "epe")] = 1.2 * p + LEVEL[res] + R_LEVEL[a.r] + 0.1 * k
    epe = np.array([np.mean(list(t.values())) for t in terms])
    return AccuracyData(tuple(archs), epe, "0" * 64, "mem.csv", target="real-pairs", terms=tuple(terms))


def test_a_correction_learns_the_levels_the_base_misses_and_keeps_its_ranking(tmp_path) -> None:
    data = _data()
    base = P.AccuracyPredictor.default()
    corrected = fit_correction(base, data, ridge=1e-6)
    assert corrected.target == "real-pairs" and corrected.resolutions == base.resolutions
    probe = [Arch.sample(np.random.default_rng(100 + i)).canonical() for i in range(20)]
    for res in PAIRS_RESOLUTIONS:
        want = 1.2 * base.at(res).predict(probe) + LEVEL[res] + np.array([R_LEVEL[a.r] for a in probe]) + 0.05
        assert np.allclose(corrected.at(res).predict(probe), want, atol=0.05)
    corrected.save(tmp_path / "c.json")  # a plain predictor file: JSON, loaded by the runtime with numpy alone
    back = P.AccuracyPredictor.load(tmp_path / "c.json")
    assert back.model.kind == "corrected" and json.loads((tmp_path / "c.json").read_text())["model"]["terms"]
    assert np.array_equal(back.at((270, 480)).predict(probe), corrected.at((270, 480)).predict(probe))


def test_a_correction_file_names_its_bad_terms() -> None:
    good = fit_correction(P.AccuracyPredictor.default(), _data(20)).model.to_json()
    with pytest.raises(ValueError, match="model.terms"):
        CorrectedModel.from_json({**good, "terms": [["x"]]})
    model = CorrectedModel.from_json({**good, "terms": [[10_000]] * len(good["terms"])})
    with pytest.raises(ValueError, match="model.terms must be non-empty lists"):
        model.check(len(P.AccuracyPredictor.default().x_mean))


def test_an_unconditioned_base_cannot_be_corrected() -> None:
    from search_fakes import linear_predictor

    with pytest.raises(ValueError, match="conditioned on the run resolution"):
        fit_correction(linear_predictor(n=60), _data(10))


def test_the_cli_corrects_the_shipped_predictor_to_a_csv(tmp_path, capsys) -> None:
    from easnet_search.cli import main
    from easnet_search.search.accuracy_dataset import write_rows

    data = _data(24)
    rows = [
        {"arch": json.dumps(a.to_json()), "arch_id": a.id, "source": "design", "epe": f"{e:.5f}",
         "target": "real-pairs", "supernet": "0" * 64, "terms": json.dumps(t), "seconds": "1.0"}
        for a, e, t in zip(data.archs, data.epe, data.terms, strict=True)
    ]  # fmt: skip
    write_rows(tmp_path / "rp.csv", rows)
    out = tmp_path / "corrected.json"
    argv = ["accuracy-predictor", "fit", "--data", str(tmp_path / "rp.csv"), "--correct", "shipped", "-o", str(out)]
    assert main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["rows"] == 24 and report["target"] == "real-pairs"
    assert P.AccuracyPredictor.load(out).model.kind == "corrected"
