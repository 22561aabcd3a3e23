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
