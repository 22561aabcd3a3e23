"""``easnet-search`` and ``easnet accuracy-predictor fit`` against latency tables written in a temporary folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from search_fakes import linear_predictor, write_accuracy_csv, write_table
from shared_data import SHARED, needs

from easnet_search import Arch, EASNet, EASNetSubnet, load_subnet
from easnet_search.cli import main, search_main
from easnet_search.cli import search as search_cli
from easnet_search.search import evolution
from easnet_search.search import predictor as P
from easnet_search.search.encoding import arch_flops
from easnet_search.search.evolution import EvolutionConfig
from easnet_search.search.find import SubnetChoice, find_subnet

CHOICE_KEYS = {
    "objective",
    "max_disparity_px",
    "latency_source",
    "profiled_on",
    "run_resolution",
    "resize_ms",
    "arch",
    "predicted_epe",
    "predicted_epe_unit",
    "predicted_latency_ms",
    "params",
    "flops",
    "device",
    "resolution",
}


@pytest.fixture()
def tables(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Only our tables are visible: fakecpu at 96x192 and 144x288, a GPU table; a fitted predictor is the default."""
    folder = tmp_path / "tables"
    folder.mkdir()
    write_table(folder, "fakecpu-96x192", (96, 192))
    write_table(folder, "fakecpu-144x288", (144, 288))
    write_table(folder, "fakegpu-96x192", (96, 192), device="cuda:0", model="Fake GPU")
    import easnet_search.latency.catalog as catalog
    from easnet_search.latency.folders import TABLES_ENV

    monkeypatch.setattr(catalog, "shipped_dir", lambda: tmp_path / "no-shipped-tables")
    monkeypatch.setenv(TABLES_ENV, str(folder))
    pred = tmp_path / "predictor.json"
    linear_predictor().save(pred)
    monkeypatch.setattr(P, "DEFAULT_PATH", pred)
    # these tests are about the command, not the search's quality (tests/search/test_evolution.py): a small search
    monkeypatch.setattr(evolution, "DEFAULT_CONFIG", EvolutionConfig(population=24, generations=6))
    return folder


def _search_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert search_main([*argv, "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    return json.loads(out)


def test_json_output(tables: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--json prints exactly the SubnetChoice keys; the choice fits the budget and its counts are exact."""
    from easnet_search.latency import resolve_table

    out = _search_json(capsys, ["--budget", "4ms", "--device", "fakecpu-96x192"])
    assert set(out) == CHOICE_KEYS
    arch = Arch.from_json(out["arch"])
    table = resolve_table("fakecpu-96x192")
    assert out["predicted_latency_ms"] == pytest.approx(table.predict(arch)) and out["predicted_latency_ms"] <= 4.0
    assert out["device"] == "fakecpu-96x192" and out["resolution"] == "96x192"
    assert out["params"] == EASNetSubnet(arch).num_params()
    assert out["flops"] == arch_flops(arch, (96, 192))
    assert out["predicted_epe"] == pytest.approx(float(P.AccuracyPredictor.default().predict([arch])[0]))
    # the same as the library call with the same seed
    choice, _ = find_subnet(table, 4.0, P.AccuracyPredictor.default(), seed=0)
    assert choice.to_json() == out
    assert set(SubnetChoice.to_json(choice)) == CHOICE_KEYS


@pytest.mark.parametrize("min_r", [1, 2])
def test_min_refinement_rules_out_fewer_stages(tables: Path, capsys: pytest.CaptureFixture[str], min_r: int) -> None:
    """``--min-refinement`` (``find_subnet(min_refinement=)``): every answer runs at least that many stages, and a
    budget under the fastest such sub-network names that latency."""
    from easnet_search.latency import resolve_table
    from easnet_search.search.budget import NoFeasibleArch

    table = resolve_table("fakecpu-96x192")
    for budget in (table.fastest()[1] * 1.5, table.slowest()[1]):
        out = _search_json(
            capsys, ["--budget", f"{budget}ms", "--device", "fakecpu-96x192", "--min-refinement", str(min_r)]
        )
        assert Arch.from_json(out["arch"]).r >= min_r and out["predicted_latency_ms"] <= budget
    fastest_allowed = table.predict(table.fastest()[0].with_refinement(min_r))
    assert fastest_allowed > table.fastest()[1]
    with pytest.raises(NoFeasibleArch) as info:
        find_subnet(table, fastest_allowed * 0.999, P.AccuracyPredictor.default(), min_refinement=min_r)
    assert info.value.fastest_ms == pytest.approx(fastest_allowed)
    with pytest.raises(ValueError, match="min_refinement"):
        find_subnet(table, 10.0, P.AccuracyPredictor.default(), min_refinement=3)
    assert search_main(["--budget", "4ms", "--device", "fakecpu-96x192", "--min-refinement", "5"]) == 2


def test_budget_forms_agree(tables: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """4ms, 0.004s and 4 are the same budget; a larger budget does not give a worse predicted EPE."""
    a = _search_json(capsys, ["--budget", "4ms", "--device", "fakecpu-96x192"])
    b = _search_json(capsys, ["--budget", "0.004s", "--device", "fakecpu-96x192"])
    assert a == b
    c = _search_json(capsys, ["--budget", "8", "--device", "fakecpu-96x192"])
    assert c["predicted_epe"] <= a["predicted_epe"]


def test_human_output(tables: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Without --json: summary, arch JSON, predicted EPE and latency, params, FLOPs."""
    assert search_main(["--budget", "5ms", "--device", "fakecpu-96x192"]) == 0
    out = capsys.readouterr().out
    for word in ("arch JSON", "predicted EPE", "predicted latency", "params", "GFLOPs", "fakecpu-96x192", "K["):
        assert word in out
    line = next(x for x in out.splitlines() if x.startswith("arch JSON"))
    Arch.from_json(line.split("  ", 1)[1].strip())


def test_default_device_and_resolution_choice(tables: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """No --device: a CPU table; --resolution picks that device's table at it; a family name works too."""
    out = _search_json(capsys, ["--budget", "6ms"])
    assert out["device"].startswith("fakecpu-")
    out = _search_json(capsys, ["--budget", "6ms", "--device", "fakecpu-96x192", "--resolution", "144x288"])
    assert out["device"] == "fakecpu-144x288" and out["resolution"] == "144x288"
    out = _search_json(capsys, ["--budget", "6ms", "--device", "fakecpu", "--resolution", "96x192"])
    assert out["device"] == "fakecpu-96x192"
    out = _search_json(capsys, ["--budget", "6ms", "--resolution", "144x288"])
    assert out["device"] == "fakecpu-144x288"
    out = _search_json(capsys, ["--budget", "6ms", "--device", str(tables / "fakegpu-96x192.json")])
    assert out["device"] == "fakegpu-96x192"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--budget", "6ms", "--device", "fakecpu-96x192", "--resolution", "48x96"], "96x192"),
        (["--budget", "6ms", "--device", "fakecpu", "--resolution", "48x96"], "at least 96x192"),
        (["--budget", "6ms", "--device", "nosuch"], "known latency tables: fakecpu-144x288"),
        (["--budget", "6ms", "--resolution", "480x480"], "available: fakecpu-144x288 (144x288)"),
        (["--budget", "1min"], "0.1s"),
        (["--budget=-3ms"], "100ms"),
        (["--budget", "0"], "> 0"),
        (["--device", "fakecpu-96x192"], "--budget is required"),
        (["--budget", "5", "--device", "fakecpu-96x192", "--export", "x.pt"], ".onnx"),
        (["--budget", "5", "--device", "fakecpu-96x192", "--save-weights", "x.onnx"], ".safetensors"),
        (["--budget", "5", "--device", "fakecpu-96x192", "--weights", "x.safetensors"], "unrecognized arguments"),
        (["--budget", "5", "--device", "fakecpu-96x192", "--plot", "x.jpg"], ".png"),
        (["--budget", "5", "--seed", "-1"], "--seed"),
    ],
)
def test_usage_errors(tables: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    """Bad input exits with 2 and a message naming the problem and what is accepted."""
    assert search_main(argv) == 2
    captured = capsys.readouterr()
    assert message in captured.err and captured.out == ""


def test_infeasible_budget(tables: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A budget below the device's fastest sub-network: exit 2 naming the fastest predicted latency."""
    from easnet_search.latency import resolve_table

    fastest = resolve_table("fakecpu-96x192").fastest()[1]
    assert search_main(["--budget", f"{fastest * 0.5}ms", "--device", "fakecpu-96x192"]) == 2
    err = capsys.readouterr().err
    assert f"{fastest:.3f} ms" in err and "fakecpu-96x192" in err


def test_missing_predictor(tables: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Without a shipped predictor: exit 2 telling how to fit one."""
    monkeypatch.setattr(P, "DEFAULT_PATH", tables / "absent.json")
    assert search_main(["--budget", "5ms", "--device", "fakecpu-96x192"]) == 2
    assert "easnet accuracy-predictor fit" in capsys.readouterr().err


def test_list_devices(tables: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--list-devices names every table with its resolution and validation figures (and as JSON)."""
    assert search_main(["--list-devices"]) == 0
    out = capsys.readouterr().out
    for word in ("fakecpu-96x192", "fakecpu-144x288", "fakegpu-96x192", "144x288", "92% within 10%", "MAPE 4.5%"):
        assert word in out
    assert search_main(["--list-devices", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert sorted(d["name"] for d in doc["devices"]) == ["fakecpu-144x288", "fakecpu-96x192", "fakegpu-96x192"]


@pytest.mark.slow
def test_export_weights_and_plot(
    tables: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """--save-weights writes a loadable sub-network of the chosen arch, --export an ONNX model, --plot a PNG."""
    import onnx
    import torch

    torch.manual_seed(0)
    net = EASNet().eval()
    seen: list[str | None] = []
    monkeypatch.setattr(search_cli, "load_supernet", lambda path: seen.append(path) or net)
    weights, onnx_path, png = tmp_path / "sub.safetensors", tmp_path / "sub.onnx", tmp_path / "pareto.png"
    from easnet_search.io import sha256_file

    supernet, own = tmp_path / "super.safetensors", tmp_path / "own.json"
    supernet.write_bytes(b"the file the search checks the predictor against; load_supernet is faked")
    P.AccuracyPredictor(**{**vars(linear_predictor()), "supernet_sha256": sha256_file(supernet)}).save(own)
    argv = ["--budget", "3ms", "--device", "fakecpu-96x192", "--recalibrate", "0", "--supernet", str(supernet)]
    argv += ["--predictor", str(own)]
    out = _search_json(capsys, [*argv, "--save-weights", str(weights), "--export", str(onnx_path), "--plot", str(png)])
    assert seen == [str(supernet)]
    arch = Arch.from_json(out["arch"])
    sub = load_subnet(weights)
    assert sub.arch == arch and weights.with_suffix(".json").is_file()
    ref = net.extract(arch, recalibrate=None).eval()
    for (k, v), (k2, v2) in zip(sub.state_dict().items(), ref.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    model = onnx.load(str(onnx_path))
    dims = [d.dim_value for d in model.graph.input[0].type.tensor_type.shape.dim]
    assert dims[-2:] == [96, 192]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_accuracy_predictor_fit_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`easnet accuracy-predictor fit` writes a loadable predictor and prints its report."""
    csv = write_accuracy_csv(tmp_path / "acc.csv", 40)
    out_path = tmp_path / "pred.json"
    argv = ["accuracy-predictor", "fit", "--data", str(csv), "-o", str(out_path), "--models", "ridge", "--seed", "1"]
    assert main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["model"] == "ridge" and report["seed"] == 1 and report["output"] == str(out_path)
    assert {"rmse", "kendall_tau", "spearman_rho", "flops_kendall_tau", "meets_bar", "cv"} <= set(report)
    loaded = P.AccuracyPredictor.load(out_path)
    assert loaded.predict([Arch.preset("S")]).shape == (1,)
    assert main(argv) == 0
    assert "Kendall tau" in capsys.readouterr().out
    assert main(["accuracy-predictor", "fit", "--data", str(tmp_path / "none.csv"), "-o", str(out_path)]) == 2
    assert "easnet accuracy-dataset" in capsys.readouterr().err
    assert main(["accuracy-predictor", "fit", "--data", str(csv), "--models", "forest", "-o", str(out_path)]) == 2
    assert main(["accuracy-predictor"]) == 2
    assert np.isfinite(loaded.y_mean)


def test_adjust_to_machine_scales_the_predictions_by_the_measured_level(
    tables: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """--adjust-to-machine times EASNet-M and -S first; here they run twice as long as predicted, so every
    prediction doubles and a budget that fitted everything now fits only part of the space."""
    from easnet_search.latency import resolve_table

    table = resolve_table("fakecpu-96x192")
    monkeypatch.setattr(search_cli, "load_supernet", lambda path: EASNet().eval())
    monkeypatch.setattr(
        "easnet_search.latency.level.time_archs",
        lambda net, backend, archs, resolution, repetitions, clock: [2.0 * table.predict(a) for a in archs],
    )
    budget = table.slowest()[1]
    plain = _search_json(capsys, ["--budget", f"{budget}ms", "--device", "fakecpu-96x192", "--refine"])
    out = _search_json(
        capsys, ["--budget", f"{budget}ms", "--device", "fakecpu-96x192", "--refine", "--adjust-to-machine"]
    )
    arch = Arch.from_json(out["arch"])
    assert set(out) == CHOICE_KEYS | {"level"} and out["level"]["ratio"] == pytest.approx(2.0)
    assert out["predicted_latency_ms"] == pytest.approx(2.0 * table.predict(arch))
    assert out["predicted_latency_ms"] <= budget
    assert plain["predicted_epe"] < out["predicted_epe"] and "level" not in plain
    assert search_main(["--budget", f"{budget}ms", "--device", "fakecpu-96x192", "--adjust-to-machine"]) == 0
    assert "slower than fakecpu-96x192 predicts now" in capsys.readouterr().out
    # a budget only the unadjusted table meets: the error follows the note of how predictions were scaled
    fastest = table.fastest()[1]
    assert search_main(["--budget", f"{1.5 * fastest}ms", "--device", "fakecpu-96x192", "--adjust-to-machine"]) == 2
    err = capsys.readouterr().err
    assert (
        "predictions scaled by 2.00" in err
        and f"fastest predicted latency on fakecpu-96x192 is {2 * fastest:.3f}" in err
    )


def test_accuracy_dataset_defaults_are_the_measurement_protocol_of_the_shipped_dataset() -> None:
    """``easnet accuracy-dataset`` with no options measures as ``AccuracyConfig()`` does, which the shipped dataset
    used (8 BN batches, the real pair's halves at 270x480 and 540x960; BENCHMARKS.md), and as many rows as it
    holds."""
    import argparse
    import csv

    from easnet_search.evaluate import VALIDATION_SETS
    from easnet_search.search.accuracy_dataset import AccuracyConfig
    from easnet_search.search.predictor import DEFAULT_DATA

    parser = argparse.ArgumentParser()
    from easnet_search.cli import accuracy as accuracy_cli

    accuracy_cli._accuracy_dataset_arguments(parser)
    args = parser.parse_args([])
    shipped = AccuracyConfig()
    assert (args.val_pairs, args.recalibrate, args.threads, args.val_set, args.target, args.real_pair) == (
        shipped.val_pairs,
        shipped.recalibrate,
        shipped.threads,
        shipped.val_set,
        shipped.target,
        shipped.real_pair,
    )
    assert args.resolution == "{}x{}".format(*shipped.resolution)
    assert set(parser._option_string_actions["--val-set"].choices) == set(VALIDATION_SETS)
    with open(DEFAULT_DATA, newline="") as f:
        assert sum(1 for _ in csv.DictReader(f)) == args.n


def test_another_supernet_needs_its_own_predictor(
    tables: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The shipped (here: the default) predictor describes one supernet: searching another stops with how to make
    its predictor, and its own predictor (the file's sha256 recorded) answers."""
    from easnet_search.io import sha256_file

    other = tmp_path / "other.safetensors"
    other.write_bytes(b"a supernet the search never loads unless it exports")
    argv = ["--budget", "4ms", "--device", "fakecpu-96x192", "--supernet", str(other)]
    assert search_main(argv) == 2
    err = capsys.readouterr().err
    assert "easnet accuracy-dataset --supernet" in err and "--predictor" in err
    own = tmp_path / "own.json"
    P.AccuracyPredictor(**{**vars(linear_predictor()), "supernet_sha256": sha256_file(other)}).save(own)
    out = _search_json(capsys, [*argv, "--predictor", str(own)])
    assert out["predicted_latency_ms"] <= 4.0
    assert search_main([*argv, "--predictor", str(tmp_path / "absent.json")]) == 2
    assert "no such accuracy predictor" in capsys.readouterr().err


REFERENCE = SHARED / "reference" / "reference-random-weights.safetensors"


@pytest.mark.slow
@pytest.mark.timeout(600)
@needs(REFERENCE, "the authors' checkpoint with random weights")
def test_from_the_authors_checkpoint_to_answers(tables: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    """The README's path for a user holding the authors' checkpoint: import it, measure a (tiny) dataset on it, fit
    its predictor, search with both; the shipped predictor refuses it."""
    ref, rows, pred = tmp_path / "ref.safetensors", tmp_path / "rows.csv", tmp_path / "pred.json"
    assert main(["import-reference", str(REFERENCE), "-o", str(ref)]) == 0
    dataset = ["accuracy-dataset", "--supernet", str(ref), "--target", "synthetic-detail-4", "--val-pairs", "4"]
    dataset += ["--n", "10"]
    dataset += ["--resolution", "96x192", "--recalibrate", "1", "-o", str(rows), "--no-progress"]
    assert main(dataset) == 0
    assert main(["accuracy-predictor", "fit", "--data", str(rows), "-o", str(pred), "--models", "ridge"]) == 0
    capsys.readouterr()
    argv = ["--budget", "4ms", "--device", "fakecpu-96x192", "--supernet", str(ref)]
    out = _search_json(capsys, [*argv, "--predictor", str(pred), "--save-weights", str(tmp_path / "sub.safetensors")])
    assert "synthetic-detail" in out["predicted_epe_unit"]
    assert load_subnet(tmp_path / "sub.safetensors").arch == Arch.from_json(out["arch"])
    assert search_main(argv) == 2  # the fixture's default predictor records no supernet: refused for this one


def test_a_camera_above_a_table_runs_below_it_and_exports_the_camera_size_graph(
    tables: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """With resize figures, a budget the 144x288 table cannot meet is answered at 96x192 for a 144x288 camera,
    its latency includes the resizes, and --export writes a graph taking and giving 144x288."""
    from dataclasses import replace

    import onnx
    import torch

    from easnet_search.latency import LatencyTable, resolve_table
    from easnet_search.latency.resize import ResizeCost

    small = LatencyTable.load(tables / "fakecpu-96x192.json")
    half = {k: {**v, "mean_ms": v["mean_ms"] / 2, "median_ms": v["median_ms"] / 2} for k, v in small.entries.items()}
    replace(small, entries=half).with_resize(ResizeCost({"144x288": 0.25})).save(tables / "fakecpu-96x192.json")
    large = resolve_table("fakecpu-144x288")
    budget = large.fastest()[1] * 0.99
    out = _search_json(capsys, ["--budget", f"{budget}ms", "--device", "fakecpu", "--resolution", "144x288"])
    assert out["resolution"] == "144x288" and out["run_resolution"] == "96x192" and out["resize_ms"] == 0.25
    assert out["device"] == "fakecpu-96x192" and out["predicted_latency_ms"] <= budget
    arch = Arch.from_json(out["arch"])
    assert out["predicted_latency_ms"] == pytest.approx(resolve_table("fakecpu-96x192").predict(arch) + 0.25)
    # the table alone, asked for its own resolution, answers as before (no resize)
    assert _search_json(capsys, ["--budget", "6ms", "--device", "fakecpu-96x192"])["resize_ms"] == 0.0

    torch.manual_seed(0)
    net = EASNet().eval()
    monkeypatch.setattr(search_cli, "load_supernet", lambda path: net)
    onnx_path, weights = tmp_path / "sub.onnx", tmp_path / "sub.safetensors"
    argv = ["--budget", f"{budget}ms", "--device", "fakecpu", "--resolution", "144x288", "--recalibrate", "0"]
    _search_json(capsys, [*argv, "--export", str(onnx_path), "--save-weights", str(weights)])
    dims = [d.dim_value for d in onnx.load(str(onnx_path)).graph.input[0].type.tensor_type.shape.dim]
    assert dims == [1, 3, 144, 288]
    assert load_subnet(weights).run_resolution == (96, 192)
    # nothing serves a camera below every run resolution, and a budget below every run's fastest names it
    assert search_main(["--budget", "6ms", "--device", "fakecpu", "--resolution", "48x96"]) == 2
    fastest = min(resolve_table("fakecpu-96x192").fastest()[1] + 0.25, large.fastest()[1])
    assert search_main(["--budget", f"{fastest * 0.9}ms", "--device", "fakecpu", "--resolution", "144x288"]) == 2
    assert f"{fastest:.3f} ms" in capsys.readouterr().err


def test_an_objective_picks_its_own_shipped_predictor(tables: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--objective bad3 answers with accuracy_predictor_bad3.json beside the default one, and says so."""
    from easnet_search import lookup_subnet

    bad3 = linear_predictor(seed=1)
    bad3.save(Path(P.DEFAULT_PATH).with_name("accuracy_predictor_bad3.json"))
    out = _search_json(capsys, ["--budget", "4ms", "--device", "fakecpu-96x192", "--objective", "bad3"])
    arch = Arch.from_json(out["arch"])
    assert out["objective"] == "bad3"
    assert out["predicted_epe"] == pytest.approx(float(bad3.predict([arch])[0]))
    assert lookup_subnet("fakecpu-96x192", 4.0, objective="bad3").to_json() == out
    assert _search_json(capsys, ["--budget", "4ms", "--device", "fakecpu-96x192"])["objective"] == "epe"


def test_an_objective_without_its_predictor_or_beside_one_is_refused(
    tables: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert search_main(["--budget", "4ms", "--device", "fakecpu-96x192", "--objective", "d1"]) == 2
    assert "no d1 predictor shipped" in capsys.readouterr().err
    argv = ["--budget", "4ms", "--device", "fakecpu-96x192", "--objective", "d1", "--predictor", str(P.DEFAULT_PATH)]
    assert search_main(argv) == 2
    assert "not both" in capsys.readouterr().err
    with pytest.raises(ValueError, match="accepted: epe, bad3, d1"):
        P.AccuracyPredictor.for_objective("mse")


def test_a_camera_disparity_beyond_the_answer_is_warned_of(tables: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """192 px at the run resolution: the camera's disparities up to 192 x its width / the run's width."""
    argv = ["--budget", "4ms", "--device", "fakecpu-96x192", "--json"]
    assert search_main([*argv, "--max-disparity", "150"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["max_disparity_px"] == 192.0 and "resolves" not in err
    assert search_main([*argv, "--max-disparity", "250"]) == 0
    assert "beyond what this answer resolves (192 px at 96x192" in capsys.readouterr().err
    assert search_main([*argv, "--max-disparity", "-3"]) == 2
    assert "--max-disparity takes" in capsys.readouterr().err


def test_the_resolved_disparity_follows_the_camera_over_the_run_width() -> None:
    choice = SubnetChoice(Arch.preset("S"), 5.0, 10.0, 1, 1, "t", (540, 960), run_resolution=(270, 480))
    assert choice.max_disparity_px == 384.0 and choice.to_json()["max_disparity_px"] == 384.0
