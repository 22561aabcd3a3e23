"""Onboarding's sample as a user runs it: exported by worker processes, compiled, timed; INT8 in the deployed graph."""

from __future__ import annotations

import collections

import pytest

from easnet_search.arch import Arch
from easnet_search.latency import onboard_export as ox


@pytest.mark.slow
def test_the_sample_exported_by_worker_processes_compiles_and_runs(tmp_path) -> None:
    from easnet_search.supernet import EASNet

    net = EASNet.from_pretrained()
    jobs = [(Arch.preset("S"), (96, 160), "float32:deformconv"), (Arch.preset("M"), (64, 128), "float32:deformconv")]
    files = ox.export_all(net, jobs, tmp_path, workers=2)
    assert [f.name for f in files] == ["job0.xml", "job1.xml"] and all(f.with_suffix(".bin").is_file() for f in files)
    run = ox.compile_exported(net, *jobs[1], warmup=1, xml=files[1])
    assert run() > 0


@pytest.mark.slow
def test_the_int8_sample_has_the_deployed_graph_with_less_calibration(capfd) -> None:
    """The latency is the graph's: one calibration scene without bias correction must leave every node where the
    deployment recipe puts it (the same FakeQuantize nodes, the same types kept in float)."""
    from easnet_search import openvino_ir
    from easnet_search.quantize import KEEP
    from easnet_search.supernet import EASNet

    sub = EASNet.from_pretrained().extract(Arch.preset("S"), recalibrate=None).eval()

    def ops(model) -> collections.Counter:  # noqa: ANN001
        return collections.Counter(op.get_type_name() for op in model.get_ops())

    deployed = openvino_ir.subnet_model(sub, (64, 128), "int8", keep=KEEP)
    timing = openvino_ir.quantize_subnet(sub, (64, 128), ox.timing_recipe(KEEP)).model
    assert ops(timing) == ops(deployed) and ops(timing)["FakeQuantize"] > 0
    assert capfd.readouterr().out == ""  # NNCF's progress bars kept off stdout (the JSON of --json commands)
