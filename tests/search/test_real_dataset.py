"""The real-pairs accuracy dataset: its terms, its targets and a tiny resumable build."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from easnet_search.search.accuracy_target import OBJECTIVES, get_target, pairs_mean
from easnet_search.search.accuracy_terms import pair_term, pair_values, parse_pair_term
from tests.real_pairs_fakes import make_real_pairs


def test_a_pair_term_names_resolution_pair_and_metric_and_parses_back() -> None:
    name = pair_term((270, 480), "kitti2015-000000_10", "bad3")
    assert name == "rp270x480|kitti2015-000000_10|bad3"
    assert parse_pair_term(name) == ((270, 480), "kitti2015-000000_10", "bad3")
    assert parse_pair_term("real270_a") is None and parse_pair_term("syn0") is None
    with pytest.raises(ValueError, match="without '\\|'"):
        pair_term((270, 480), "a|b", "epe")


def _terms() -> dict[str, float]:
    t: dict[str, float] = {}
    for res, base in (((270, 480), 6.0), ((360, 640), 5.0), ((540, 960), 4.0)):
        for i, pair in enumerate(("p1", "p2", "p3")):
            t[pair_term(res, pair, "epe")] = base + i  # p1 base, p2 base+1, p3 base+2
            t[pair_term(res, pair, "bad3")] = 10.0 * (base + i)
    return t


def test_pair_values_pick_one_resolution_and_metric_and_leave_out_pairs() -> None:
    terms = _terms()
    assert pair_values(terms, (270, 480), "epe") == {"p1": 6.0, "p2": 7.0, "p3": 8.0}
    assert pair_values(terms, (540, 960), "bad3", exclude=["p3"]) == {"p1": 40.0, "p2": 50.0}
    assert pair_values(terms, (360, 640), "d1") == {}


def test_the_real_pairs_targets_are_the_mean_over_pairs_at_each_run_resolution() -> None:
    terms = _terms()
    epe = get_target("real-pairs")
    assert epe.at(terms, (270, 480)) == pytest.approx(7.0)  # each pair weighs the same
    assert epe.at(terms, (540, 960)) == pytest.approx(5.0)
    assert epe.value(terms) == pytest.approx(6.0)  # the row's epe: the mean over the run resolutions too
    assert get_target("real-pairs-bad3").at(terms, (360, 640)) == pytest.approx(60.0)
    assert set(OBJECTIVES) == {"epe", "bad3", "d1"} and all(get_target(t) for t in OBJECTIVES.values())
    with pytest.raises(ValueError, match="no real-pairs d1 terms at 270x480"):
        get_target("real-pairs-d1").at(terms, (270, 480))
    with pytest.raises(ValueError, match="no real-pairs epe terms"):
        pairs_mean({"syn0": 1.0}, (270, 480), "epe")


@pytest.mark.slow
def test_a_tiny_real_pairs_dataset_scores_every_pair_and_resumes(tmp_path: Path) -> None:
    from easnet_search.search.accuracy_dataset import read_rows
    from easnet_search.search.real_dataset import RealPairsConfig, build_real_pairs_dataset, target_of

    root = make_real_pairs(tmp_path / "pairs")
    res = ((48, 96), (64, 128))
    config = RealPairsConfig(recalibrate=1, pairs_dir=str(root), resolutions=res, metrics=("epe", "bad3"))
    out = tmp_path / "rp.csv"
    rows = build_real_pairs_dataset(out, 1, config=config)
    assert len(rows) == 1 and rows[0]["target"] == "real-pairs" and rows[0]["source"] == "preset"
    terms = json.loads(rows[0]["terms"])
    pairs = sorted(p.name for p in root.iterdir())
    assert sorted(terms) == sorted(pair_term(r, p, m) for r in res for p in pairs for m in ("epe", "bad3"))
    assert float(rows[0]["epe"]) == pytest.approx(target_of(terms, res), abs=1e-4)
    assert read_rows(out) == rows  # on disk as returned
    again = build_real_pairs_dataset(out, 1, config=config)  # resumed: nothing left to measure
    assert again == rows


def test_a_missing_pairs_folder_fails_before_any_work(tmp_path: Path) -> None:
    from easnet_search.data.real_pairs import RealPairsMissing
    from easnet_search.search.real_dataset import RealPairsConfig, build_real_pairs_dataset

    with pytest.raises(RealPairsMissing):
        build_real_pairs_dataset(tmp_path / "rp.csv", 2, config=RealPairsConfig(pairs_dir=str(tmp_path / "nope")))
    assert not (tmp_path / "rp.csv").exists()


def test_the_config_names_what_it_accepts() -> None:
    from easnet_search.search.real_dataset import RealPairsConfig

    with pytest.raises(ValueError, match="unknown metric"):
        RealPairsConfig(metrics=("epe", "nope"))
    with pytest.raises(ValueError, match="threads"):
        RealPairsConfig(threads=0)
