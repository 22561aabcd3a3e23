"""`easnet eval --data real-pairs` end to end on a tiny written folder: tables, --json, --baseline, --save-vis, and
the errors (a missing or damaged folder, a missing extra, options that need real pairs) as exit codes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from real_pairs_fakes import SIZE, make_real_pairs
from runner_fakes import const_onnx

from easnet_search import Arch
from easnet_search.cli import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, main
from easnet_search.data.real_pairs import ENV_VAR

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return make_real_pairs(tmp_path / "pairs")


@pytest.fixture
def graph(tmp_path: Path) -> Path:
    return const_onnx(tmp_path / "c.onnx", 8.0, SIZE)  # answers the tiny pairs' 8 px exactly


def test_a_preset_at_a_tiny_resolution(root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["eval", "--data", f"real-pairs:{root}", "--arch", "S", "--resolution", "48x96", "--recalibrate", "0"]
    assert main([*args, "--json"]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    assert out["model"] == "EASNet-S" and Arch.from_json(out["arch"]) == Arch.preset("S")
    assert out["resolution"] == [48, 96] and out["data"] == f"real-pairs:{root}"
    assert len(out["pairs"]) == 4 and {p["dataset"] for p in out["pairs"]} == {
        "ETH3D",
        "KITTI",
        "Middlebury",
        "FlyingThings3D",
    }
    for p in out["pairs"]:
        assert 0 <= p["all"]["bad3"] <= p["all"]["bad2"] <= p["all"]["bad1"] <= 100 and p["seconds"] > 0
    assert [s["group"] for s in out["summary"]][-2:] == ["real", "all"]
    assert main(args) == EXIT_OK
    text = capsys.readouterr().out
    assert text.startswith("EASNet-S on 4 real pairs") and "run at 48x96" in text
    assert "mean over pairs" in text and "bad-3 nocc" in text and "FlyingThings3D" in text


def test_an_onnx_graph_with_sgbm_and_pictures(
    root: Path, graph: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("cv2")
    vis = tmp_path / "vis"
    args = ["eval", "--data", f"real-pairs:{root}", "--arch", str(graph), "--baseline", "sgbm", "--save-vis", str(vis)]
    assert main([*args, "--json"]) == EXIT_OK
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["methods"] == ["c.onnx", "SGBM"] and out["kind"] == "onnx" and out["arch"] is None
    eth3d = next(s for s in out["summary"] if s["group"] == "ETH3D" and s["method"] == "c.onnx")
    assert eth3d["all"]["epe"] == pytest.approx(0.0, abs=1e-5)
    assert len(list(vis.glob("*.png"))) == 4 and "wrote 4 pictures" in captured.err


def test_the_default_folder_comes_from_the_environment(
    root: Path, graph: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv(ENV_VAR, str(root))
    assert main(["eval", "--data", "real-pairs", "--arch", str(graph), "--json", "--limit", "2"]) == EXIT_OK
    assert len(json.loads(capsys.readouterr().out)["pairs"]) == 2


def test_a_missing_folder_exits_1_naming_it(tmp_path: Path, graph: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "--data", f"real-pairs:{tmp_path / 'nope'}", "--arch", str(graph)]) == EXIT_FAILURE
    err = capsys.readouterr().err
    assert str(tmp_path / "nope") in err and "left.png, right.png, disp.pfm" in err and "Traceback" not in err


def test_a_damaged_file_exits_1_naming_it(root: Path, graph: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = root / "kitti2015-000000_10" / "disp.pfm"
    bad.write_bytes(bad.read_bytes()[:40])
    assert main(["eval", "--data", f"real-pairs:{root}", "--arch", str(graph)]) == EXIT_FAILURE
    err = capsys.readouterr().err
    assert f"damaged disparity (float32 PFM, inf = no ground truth) {bad}" in err and "truncated" in err


def test_without_opencv_the_error_names_the_extra(
    root: Path, graph: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)
    assert main(["eval", "--data", f"real-pairs:{root}", "--arch", str(graph), "--baseline", "sgbm"]) == EXIT_FAILURE
    assert "pip install 'easnet-search[sgbm]'" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra",
    [
        ["--baseline", "census"],
        ["--resolution", "24x24"],
        ["--limit", "0"],
        ["--recalibrate", "-1"],
        ["--resolution", "96x192"],  # the graph's input is fixed at 48x96
    ],
)
def test_bad_options_exit_2(root: Path, graph: Path, extra: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "--data", f"real-pairs:{root}", "--arch", str(graph), *extra]) == EXIT_USAGE
    assert "error:" in capsys.readouterr().err


@pytest.mark.parametrize("option", [["--baseline", "sgbm"], ["--save-vis", "vis"]])
def test_real_pair_options_need_real_pairs(option: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "--data", "synthetic", *option]) == EXIT_USAGE
    assert "--data real-pairs" in capsys.readouterr().err
