"""The ``easnet`` / ``easnet-search`` command line, run in-process through ``main`` and once as subprocesses."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from easnet_search import Arch, EASNet, __version__, load_subnet
from easnet_search.cli import COMMANDS, main, register, search_main
from easnet_search.cli import core as cli_core
from easnet_search.cli.options import resolve_format

RES = "96x96"


def _run_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    """``main(argv)`` must succeed and print exactly one JSON object on stdout."""
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    return json.loads(out)


def test_info_json(capsys: pytest.CaptureFixture[str]) -> None:
    """``info --json`` gives arch, params, flops and resolution, with params of the extracted sub-network."""
    info = _run_json(capsys, ["info", "--arch", "s", "--resolution", RES, "--json"])
    assert set(info) == {"arch", "params", "flops", "resolution"}
    arch = Arch.preset("S")
    assert info["arch"] == arch.to_json()
    assert info["params"] == EASNet().extract(arch, recalibrate=None).num_params()
    assert isinstance(info["flops"], int) and info["flops"] > 0
    assert info["resolution"] == [96, 96]


def test_info_json_arch_from_file_and_string(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--arch`` also takes a JSON string and a JSON file, and FLOPs grow with the resolution."""
    arch = Arch.sample(np.random.default_rng(0))
    path = tmp_path / "arch.json"
    path.write_text(json.dumps(arch.to_json()))
    from_file = _run_json(capsys, ["info", "--arch", str(path), "--resolution", RES, "--json"])
    from_text = _run_json(capsys, ["info", "--arch", json.dumps(arch.to_json()), "--resolution", RES, "--json"])
    assert from_file == from_text
    assert Arch.from_json(from_file["arch"]) == arch
    bigger = _run_json(capsys, ["info", "--arch", str(path), "--resolution", "96x192", "--json"])
    assert bigger["params"] == from_file["params"] and bigger["flops"] > from_file["flops"]
    assert bigger["resolution"] == [96, 192]


@pytest.mark.parametrize("r", [0, 1])
def test_info_takes_the_refinement_depth(capsys: pytest.CaptureFixture[str], r: int) -> None:
    """``--arch`` JSON with ``r``: fewer FLOPs and parameters than the same arch with both refinements."""
    arch = Arch.preset("S").with_refinement(r)
    got = _run_json(capsys, ["info", "--arch", json.dumps(arch.to_json()), "--resolution", RES, "--json"])
    full = _run_json(capsys, ["info", "--arch", "S", "--resolution", RES, "--json"])
    assert Arch.from_json(got["arch"]) == arch and got["arch"]["r"] == r
    assert got["flops"] < full["flops"] and got["params"] < full["params"]
    assert main(["info", "--arch", json.dumps(arch.to_json()), "--resolution", RES]) == 0
    assert f"R{r}" in capsys.readouterr().out


def test_info_human(capsys: pytest.CaptureFixture[str]) -> None:
    """Without ``--json``: a short table with the summary, params in M and GFLOPs."""
    assert main(["info", "--arch", "S", "--resolution", RES]) == 0
    out = capsys.readouterr().out
    assert Arch.preset("S").summary() in out
    assert " M\n" in out and "GFLOPs" in out and "96x96" in out


def test_resolve_format() -> None:
    """The format comes from ``--format`` or the suffix; disagreeing or unknown ones are ValueErrors."""
    assert resolve_format("a/s.onnx", None) == "onnx"
    assert resolve_format("s.SAFETENSORS", None) == "safetensors"
    assert resolve_format("s.onnx", "onnx") == "onnx"
    assert resolve_format("model", "safetensors") == "safetensors"  # no suffix: the explicit format wins
    with pytest.raises(ValueError, match="disagrees"):
        resolve_format("s.safetensors", "onnx")
    assert resolve_format("a/s.xml", None) == "openvino"
    with pytest.raises(ValueError, match=r"\.onnx, \.safetensors, \.xml"):
        resolve_format("s.pt", None)
    with pytest.raises(ValueError, match="sidecar"):
        resolve_format("s.json", "safetensors")


@pytest.mark.slow
def test_export_onnx(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """ONNX export writes a graph with inputs left/right that onnxruntime runs at the given resolution."""
    import onnxruntime as ort

    out = tmp_path / "sub" / "s.onnx"
    # one recalibration batch: the statistics do not matter to the format (tests/test_deploy.py covers them)
    assert main(["export", "--arch", "S", "--resolution", RES, "-o", str(out), "--recalibrate", "1"]) == 0
    assert str(out) in capsys.readouterr().out
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["left", "right"]
    x = np.zeros((1, 3, 96, 96), dtype=np.float32)
    (disp,) = session.run(None, {"left": x, "right": x})
    assert disp.shape == (1, 96, 96)


def test_export_safetensors_with_supernet(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--supernet`` picks the supernet; the safetensors export loads back with ``load_subnet`` and the same
    weights. ``--weights``, a spelling that meant the input here and the output in ``easnet-search``, is gone."""
    torch.manual_seed(0)
    net = EASNet().eval()
    weights = tmp_path / "supernet.safetensors"
    net.save(weights)
    out = tmp_path / "s.safetensors"
    assert main(["export", "--arch", "S", "-o", str(out), "--weights", str(weights)]) == 2
    assert "--weights" in capsys.readouterr().err and not out.exists()
    assert main(["export", "--arch", "S", "-o", str(out), "--supernet", str(weights), "--recalibrate", "1"]) == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert str(out) in printed and str(out.with_suffix(".json")) in printed
    sub = load_subnet(out)
    assert sub.arch == Arch.preset("S")
    expected = net.extract(Arch.preset("S"), 1).state_dict()  # the recipe (on one batch), as everywhere
    got = sub.state_dict()
    assert set(got) == set(expected)
    assert all(torch.equal(got[k], expected[k]) for k in expected)


def _no_shipped_supernet(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(cls: type) -> EASNet:
        raise ValueError("no shipped supernet in this installation (expected /nowhere/supernet.safetensors)")

    monkeypatch.setattr(EASNet, "from_pretrained", classmethod(refuse))


@pytest.mark.parametrize(
    "argv",
    [
        ["easnet", "export", "--arch", "S", "-o", "{tmp}/s.safetensors"],
        ["easnet", "eval", "--arch", "S", "--data", "synthetic", "--synthetic-pairs", "1", "--resolution", "96x192"],
        ["easnet", "predict", "--left", "{tmp}/l.png", "--right", "{tmp}/l.png", "-o", "{tmp}/d.png"],
        ["easnet", "profile", "-o", "{tmp}/t.json", "--resolution", "96x96"],
        ["easnet-search", "--budget", "600s", "--export", "{tmp}/s.onnx", "--json"],
    ],
    ids=["export", "eval", "predict", "profile", "easnet-search --export"],
)
def test_no_supernet_is_an_error_never_random_weights(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, argv: list[str]
) -> None:
    """When the shipped supernet cannot be loaded, every command that needs it exits 1 with the reason, in one
    line, and writes nothing (there is no fallback to random weights)."""
    from PIL import Image

    Image.fromarray(np.zeros((96, 96, 3), dtype=np.uint8)).save(tmp_path / "l.png")
    _no_shipped_supernet(monkeypatch)
    run = main if argv[0] == "easnet" else search_main
    args = [a.replace("{tmp}", str(tmp_path)) for a in argv[1:]]
    assert run(args) == 1
    captured = capsys.readouterr()
    assert "cannot load the shipped supernet" in captured.err and "/nowhere/" in captured.err
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err and captured.out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.png"]


@pytest.mark.parametrize(
    ("name", "flags", "needle"),
    [
        ("onnx_as_safetensors", ["--format", "safetensors"], "disagrees"),
        ("unknown_suffix", [], ".safetensors"),
    ],
)
def test_export_format_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, flags: list[str], needle: str
) -> None:
    """A format that disagrees with the suffix, or a suffix that names no format, is exit code 2 and nothing written."""
    out = tmp_path / ("s.onnx" if name == "onnx_as_safetensors" else "s.bin")
    assert main(["export", "--arch", "S", "--resolution", RES, "-o", str(out), *flags]) == 2
    captured = capsys.readouterr()
    assert needle in captured.err and "Traceback" not in captured.err
    assert captured.out == ""
    assert list(tmp_path.iterdir()) == []


def test_export_unknown_format_and_missing_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An unknown ``--format`` lists the accepted ones (exit 2); a missing ``--supernet`` file is named (exit 1)."""
    assert main(["export", "--arch", "S", "-o", str(tmp_path / "s.onnx"), "--format", "tflite"]) == 2
    err = capsys.readouterr().err
    assert "tflite" in err and "onnx" in err and "safetensors" in err
    missing = tmp_path / "nope.safetensors"
    assert main(["export", "--arch", "S", "-o", str(tmp_path / "s.onnx"), "--supernet", str(missing)]) == 1
    err = capsys.readouterr().err
    assert str(missing) in err and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize(
    ("arch", "needles"),
    [
        ("XL", ["'XL'", "'L'", "'M'", "'S'"]),
        (json.dumps({**Arch.preset("S").to_json(), "ks": [9] * 16}), ["ks[0]", "[3, 5, 7]"]),
        (json.dumps({**Arch.preset("S").to_json(), "d": [2, 2]}), ["'d'", "4 entries"]),
        ('{"ks": ', ["not valid JSON"]),
    ],
)
def test_bad_arch(capsys: pytest.CaptureFixture[str], arch: str, needles: list[str]) -> None:
    """A bad ``--arch`` is exit code 2 with the problem (field, accepted values) on stderr and no traceback."""
    assert main(["info", "--arch", arch, "--resolution", RES, "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("easnet info: error: --arch:")
    assert "Traceback" not in captured.err
    for needle in needles:
        assert needle in captured.err


@pytest.mark.parametrize(
    ("resolution", "accepted"),
    [("96", "HxW, e.g. 540x960"), ("96x", "HxW"), ("axb", "HxW"), ("10x10", "at least 48x48"), ("96x96x3", "HxW")],
)
def test_bad_resolution(capsys: pytest.CaptureFixture[str], resolution: str, accepted: str) -> None:
    """A bad ``--resolution`` is exit code 2 with what is accepted on stderr."""
    assert main(["info", "--arch", "S", "--resolution", resolution]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "--resolution" in captured.err and "Traceback" not in captured.err
    assert accepted in captured.err


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--synthetic-layers", "12-4"], "--synthetic-layers"),
        (["--synthetic-layers", "a-b"], "MIN-MAX"),
        (["--synthetic-size", "96x192"], "at least the crop"),
        (["--crop", "100x200"], "multiple of 48"),
        (["--synthetic-scales", "1,x"], "--synthetic-scales"),
        (["--synthetic-scales", "0.5"], "in [1, 8]"),
        (["--distill", "-1"], "--distill"),
        (["--subnets-per-step", "0"], "--subnets-per-step"),
    ],
)
def test_train_option_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], needle: str) -> None:
    """Bad training-data options are exit code 2 naming the option; nothing is written."""
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), "--crop", "144x288", *extra]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_version_help_and_usage_errors(capsys: pytest.CaptureFixture[str]) -> None:
    """``--version`` and ``--help`` return 0; a missing command or option returns argparse's 2."""
    assert main(["--version"]) == 0
    assert __version__ in capsys.readouterr().out
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in COMMANDS)
    assert main([]) == 2
    assert main(["info"]) == 2  # --arch is required
    assert "--arch" in capsys.readouterr().err
    assert main(["frobnicate"]) == 2


def test_verbose_flag_on_either_side(capsys: pytest.CaptureFixture[str]) -> None:
    """``-v`` is accepted before and after the command."""
    for argv in (
        ["-v", "info", "--arch", "S", "--resolution", RES, "--json"],
        ["info", "-vv", "--arch", "S", "--resolution", RES, "--json"],
    ):
        assert main(argv) == 0
        json.loads(capsys.readouterr().out)


def test_registry_adds_commands(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """A command is added by registering an (add_arguments, run) pair; duplicates are refused."""
    monkeypatch.setattr(cli_core, "COMMANDS", dict(COMMANDS))

    def add_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--times", type=int, default=1)

    @register("echo-test", "print ok", add_arguments)
    def run(args: argparse.Namespace) -> int:
        print("ok " * args.times)
        return 3

    assert "echo-test" in cli_core.COMMANDS and "echo-test" not in COMMANDS
    assert main(["echo-test", "--times", "2"]) == 3
    assert capsys.readouterr().out.strip() == "ok ok"
    with pytest.raises(ValueError, match="twice"):
        register("info", "again")(run)


def test_a_missing_sample_pair_is_one_line_naming_what_to_do(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A fresh clone without ../shared: the real pair is missing; the error says where to point, no traceback."""
    monkeypatch.setenv("EASNET_SAMPLE_DIR", str(tmp_path / "absent"))
    assert main(["eval", "--arch", "S", "--data", "sceneflow-sample"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "absent" in err and "EASNET_SAMPLE_DIR" in err and "--data synthetic" in err


def test_an_unexpected_error_is_one_line_too(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A bug inside a command still gives one line and exit 1; ``-vv`` logs the traceback."""

    def broken(arch: Arch, resolution: tuple[int, int]) -> tuple[int, int]:
        raise KeyError("boom")

    monkeypatch.setattr("easnet_search.search.find.subnet_cost", broken)
    assert main(["info", "--arch", "S"]) == 1
    err = capsys.readouterr().err
    assert err == "easnet info: error: KeyError: 'boom' (run with -vv for the traceback)\n"


def test_search_version(capsys: pytest.CaptureFixture[str]) -> None:
    """``easnet-search --version`` prints the version and returns 0."""
    assert search_main(["--version"]) == 0
    assert "easnet-search" in capsys.readouterr().out


def _console_script(name: str) -> str | None:
    """The installed console script ``name``, preferring the one beside this interpreter."""
    return shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)


@pytest.mark.slow
def test_python_m_matches_console_script() -> None:
    """``python -m easnet_search`` and the ``easnet`` console script print identical output."""
    script = _console_script("easnet")
    assert script is not None, "the easnet console script is not installed: install the project (pip install -e .)"
    args = ["info", "--arch", "S", "--resolution", RES, "--json"]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    via_module = subprocess.run([sys.executable, "-m", "easnet_search", *args], capture_output=True, text=True, env=env)
    via_script = subprocess.run([script, *args], capture_output=True, text=True, env=env)
    assert via_module.returncode == 0, via_module.stderr
    assert via_script.returncode == 0, via_script.stderr
    assert via_module.stdout == via_script.stdout
    assert json.loads(via_module.stdout)["resolution"] == [96, 96]
