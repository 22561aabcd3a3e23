"""Reading the accuracy dataset CSV: checks that name the file and line, and averaged duplicates."""

from __future__ import annotations

from pathlib import Path

import pytest
from search_fakes import write_accuracy_csv

from easnet_search.search import predictor as P


def test_csv_errors(tmp_path: Path) -> None:
    """Bad CSVs name the file (and line) and what is expected."""
    good = write_accuracy_csv(tmp_path / "good.csv", 12).read_text().splitlines()
    cases = {
        "nohdr.csv": ("arch,score\n", "missing column"),
        "arch.csv": ("\n".join(good[:2] + ['"{""ks"": [1]}",x,random,1.0,0,0,0'] + good[3:]), "arch.csv:3: bad arch"),
        "epe.csv": ("\n".join(good[:3] + [good[3].replace(good[3].split(",")[-4], "fast")]), "not a number"),
        "neg.csv": ("\n".join(good[:3] + [good[3].replace(good[3].split(",")[-4], "-1")]), ">= 0"),
        "few.csv": ("\n".join(good[:5]), "at least 10"),
    }
    for name, (text, match) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(ValueError, match=match):
            P.read_accuracy_csv(path)
    with pytest.raises(ValueError, match="easnet accuracy-dataset"):
        P.read_accuracy_csv(tmp_path / "missing.csv")


def test_duplicates_are_averaged(tmp_path: Path) -> None:
    """An arch measured twice counts once with its mean EPE."""
    path = write_accuracy_csv(tmp_path / "a.csv", 12)
    lines = path.read_text().splitlines()
    first = lines[1].split(",")
    epe_col = len(first) - 4
    dup = ",".join(first[:epe_col] + [f"{float(first[epe_col]) + 1.0:.5f}"] + first[epe_col + 1 :])
    path.write_text("\n".join([*lines, dup]) + "\n")
    data = P.read_accuracy_csv(path)
    assert len(data.archs) == 12
    assert data.epe[0] == pytest.approx(float(first[epe_col]) + 0.5)


def _rows_csv(path: Path, supernets: list[str], target: str = "real-pair", refine: float = 0.0, extra: int = 0) -> Path:
    """Rows whose real-pair terms follow ``synthetic_epe``; refinement stages cost ``refine`` px per stage run at
    270x480 and save as much at 540x960; the first ``extra`` rows are also measured at 360x640 (1 px worse than
    540x960)."""
    import csv
    import json

    import numpy as np
    from search_fakes import synthetic_epe

    from easnet_search.arch import Arch
    from easnet_search.search.accuracy_dataset import COLUMNS

    rng = np.random.default_rng(0)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for i, sha in enumerate(supernets):
            a = Arch.sample(rng).canonical()
            base = synthetic_epe(a)
            terms = {"real270_a": base + refine * a.r, "real540_a": base - refine * a.r}
            terms |= {"real270_b": terms["real270_a"], "real540_b": terms["real540_a"]}
            if i < extra:
                terms |= {"real360_a": terms["real540_a"] + 1.0, "real360_b": terms["real540_a"] + 1.0}
            w.writerow(
                {
                    "arch": json.dumps(a.to_json()),
                    "arch_id": a.id,
                    "source": "random",
                    "epe": f"{base:.5f}",
                    "target": target,
                    "supernet": sha,
                    "terms": json.dumps(terms),
                    "seconds": "1.0",
                }
            )
    return path


def test_the_dataset_names_one_supernet_and_one_target(tmp_path: Path) -> None:
    from easnet_search.search.predictor import read_accuracy_csv

    data = read_accuracy_csv(_rows_csv(tmp_path / "ok.csv", ["ab" * 32] * 12))
    assert (data.supernet_sha256, data.target) == ("ab" * 32, "real-pair")
    with pytest.raises(ValueError, match="2 different supernets"):
        read_accuracy_csv(_rows_csv(tmp_path / "mixed.csv", ["ab" * 32] * 11 + ["cd" * 32]))


def test_fit_records_the_supernet_and_target_of_its_rows(tmp_path: Path) -> None:
    from easnet_search.search.predictor import fit

    predictor, _ = fit(_rows_csv(tmp_path / "ok.csv", ["ab" * 32] * 20), models=["ridge"])
    assert (predictor.supernet_sha256, predictor.target) == ("ab" * 32, "real-pair")


def test_a_conditioned_target_fits_a_predictor_that_ranks_per_run_resolution(tmp_path: Path) -> None:
    """Refinement that pays only at 540x960: the fitted predictor, asked at each run resolution, says so."""
    import numpy as np

    from easnet_search.arch import Arch
    from easnet_search.search.predictor import fit

    predictor, report = fit(_rows_csv(tmp_path / "ok.csv", ["ab" * 32] * 120, refine=1.5), models=["gradient_boosting"])
    assert predictor.resolutions == ((270, 480), (540, 960))
    assert set(report.per_resolution) == {"270x480", "540x960"}
    archs = [Arch.preset("M").with_refinement(r) for r in (0, 2)]
    at270, at540 = predictor.at((270, 480)).predict(archs), predictor.at((540, 960)).predict(archs)
    assert at270[0] < at270[1] and at540[1] < at540[0]
    assert "270x480" in predictor.at((270, 480)).unit
    # between or beyond the measured resolutions, the nearest (in pixels) answers, and says so
    assert predictor.at((360, 640)) is predictor.at((270, 480)) is predictor.at((96, 192))
    assert predictor.at((720, 1280)) is predictor.at((540, 960))
    assert "540x960" in predictor.at((720, 1280)).unit
    back = P.AccuracyPredictor.from_json(predictor.to_json())
    assert back.resolutions == predictor.resolutions
    assert np.array_equal(back.at((540, 960)).predict(archs), at540)


def test_rows_measured_at_an_extra_run_resolution_teach_the_predictor_that_resolution(tmp_path: Path) -> None:
    """``--add-resolution``: a third of the rows also at 360x640; the predictor answers there with its own level."""
    import numpy as np

    from easnet_search.arch import Arch
    from easnet_search.search.predictor import fit

    path = _rows_csv(tmp_path / "ok.csv", ["ab" * 32] * 120, refine=1.5, extra=40)
    predictor, report = fit(path, models=["gradient_boosting"])
    assert predictor.resolutions == ((270, 480), (360, 640), (540, 960))
    assert set(report.per_resolution) == {"270x480", "360x640", "540x960"}
    mid = predictor.at((360, 640))
    assert mid.resolution == (360, 640) and "360x640" in mid.unit
    archs = [Arch.preset(p) for p in "LMS"]
    assert np.all(mid.predict(archs) > predictor.at((540, 960)).predict(archs) + 0.5)  # learned: 1 px worse
