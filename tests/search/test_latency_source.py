"""Whose latency an answer is, at the three interfaces: ``easnet-search --json``, Python, ``POST /subnet``."""

from __future__ import annotations

import json

import pytest
from machine_keys import AMX_XEON, EPYC, as_env

from easnet_search.cli import search_main
from easnet_search.latency import TableCatalog, machine
from easnet_search.search.find import choose_subnet


def _search(capsys, argv: list[str]) -> tuple[dict, str]:
    assert search_main(argv) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err


@pytest.mark.parametrize("pin, source", [(AMX_XEON, "measured-here"), (EPYC, "other-machine")])
def test_the_cli_says_whose_latency_and_warns_off_its_machine(capsys, monkeypatch, pin, source) -> None:
    monkeypatch.setenv(machine.KEY_ENV, as_env(pin))
    out, err = _search(capsys, ["--budget", "300ms", "--json", "--no-machine-check"])
    assert out["device"].startswith("cpu-xeon-2c-openvino-bf16")  # the default float family either way
    assert out["latency_source"] == source and out["profiled_on"]["features"] == AMX_XEON["features"]
    if source == "other-machine":
        assert err.count("\n") == 1 and "easnet onboard" in err and "expect" in err
    else:
        assert "easnet onboard" not in err


def test_python_answers_carry_the_source_of_their_table(monkeypatch) -> None:
    monkeypatch.setenv(machine.KEY_ENV, as_env(EPYC))
    catalog = TableCatalog()
    choice, _ = choose_subnet(catalog.resolve_family(), 300.0)
    assert choice.latency_source == "other-machine" and choice.to_json()["latency_source"] == "other-machine"
    int8 = catalog.resolve_family("cpu-epyc-2c-openvino-int8-270x480")
    choice, _ = choose_subnet(int8, 300.0)
    assert choice.latency_source == "measured-here" and choice.profiled_on["vendor"] == "AuthenticAMD"


def test_the_cli_exports_an_int8_tables_answer_as_int8(tmp_path, monkeypatch) -> None:
    """The promised latency is the INT8 model's: the file handed out must be it (not an fp32 IR)."""
    seen = []
    monkeypatch.setattr(
        "easnet_search.artifacts.write_ir", lambda sub, res, path, variant: seen.append(variant) or [path]
    )
    monkeypatch.setattr("easnet_search.cli.search.load_supernet", lambda path: _TinyNet())
    argv = ["--budget", "400ms", "--device", "cpu-epyc-2c-openvino-int8-270x480", "--export-openvino",
            str(tmp_path / "sub.xml"), "--json"]  # fmt: skip
    assert search_main(argv) == 0
    assert seen == ["int8:deformconv:Add+GroupConvolution"]  # the table's recipe (backend_options.keep)


class _TinyNet:
    """Stands in for the supernet: extraction gives an object whose export is intercepted."""

    def extract(self, arch, recalibrate):  # noqa: ANN001, ANN201
        return _TinySub()


class _TinySub:
    def eval(self):  # noqa: ANN201
        return self

    def running_at(self, run):  # noqa: ANN001, ANN201
        return self
