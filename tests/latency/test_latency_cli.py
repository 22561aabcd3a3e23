"""`easnet profile` and `easnet latency`."""

import json

import pytest
from table_fakes import write_fake_table

from easnet_search import Arch
from easnet_search.cli import main
from easnet_search.latency import LatencyTable


@pytest.fixture(autouse=True)
def random_supernet(monkeypatch):
    from easnet_search import EASNet

    monkeypatch.setattr("easnet_search.cli.latency.load_supernet", lambda path: EASNet().eval())


def test_latency_json(tmp_path, capsys):
    path = write_fake_table(tmp_path, "dev")
    assert main(["latency", "--arch", "S", "--device", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["table"] == "dev" and out["resolution"] == "96x192"
    assert out["predicted_ms"] == pytest.approx(LatencyTable.load(path).predict(Arch.preset("S")))


def test_latency_measure(tmp_path, capsys):
    path = write_fake_table(tmp_path, "dev", resolution=[48, 96])
    assert main(["latency", "--arch", "S", "--device", str(path), "--measure", "--repetitions", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["measured_ms"] > 0 and "error_pct" in out


def test_latency_unknown_table(capsys):
    assert main(["latency", "--arch", "S", "--device", "no-such-table"]) == 2
    assert "unknown device 'no-such-table'; known latency tables" in capsys.readouterr().err


@pytest.mark.slow
def test_profile_writes_a_table(tmp_path, capsys):
    out = tmp_path / "tiny.json"
    argv = ["profile", "--resolution", "48x96", "-o", str(out), "--repetitions", "1", "--warmup", "0"]
    argv += ["--calibrate", "3", "--validate", "1", "--e2e-repetitions", "1", "--no-progress"]
    assert main(argv) == 0
    assert "validation on 1 sub-networks" in capsys.readouterr().out
    assert LatencyTable.load(out).validation["n"] == 1


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["-o", "t.txt"], ".json"),
        (["-o", "t.json", "--backend", "tvm"], "unknown backend"),
        (["-o", "t.json", "--device", "tpu"], "unknown device"),
        (["-o", "t.json", "--resolution", "big"], "HxW"),
    ],
)
def test_profile_bad_options(tmp_path, monkeypatch, capsys, extra, message):
    monkeypatch.chdir(tmp_path)
    assert main(["profile", "--no-progress", *extra]) == 2
    assert message in capsys.readouterr().err
