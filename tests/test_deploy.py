"""Out of the box, every documented way to get a sub-network gives the same, correctly calibrated network."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from shared_data import needs

from easnet_search import Arch, EASNet, load_subnet
from easnet_search.cli import main
from easnet_search.data.datasets import default_sample_path
from easnet_search.deploy import recalibration_batches
from easnet_search.evaluate import evaluate
from easnet_search.service.builder import WEIGHTS_FILE, SubnetBuilder

ARCHS = {"S": Arch.preset("S"), "random0": Arch.sample(np.random.default_rng(0))}


@pytest.fixture(scope="module")
def shipped() -> EASNet:
    return EASNet.from_pretrained()


@pytest.fixture(scope="module")
def recalibrated(shipped: EASNet) -> dict[str, torch.nn.Module]:
    """``shipped.extract(arch)`` of each arch, made once (each is a BN recalibration of 8 batches)."""
    return {name: shipped.extract(arch) for name, arch in ARCHS.items()}


def _same_state(a: torch.nn.Module, b: torch.nn.Module) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert set(sa) == set(sb)
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def test_extract_recalibrates_by_default_and_opts_out_with_none(shipped: EASNet, recalibrated: dict):
    arch = ARCHS["S"]
    default = recalibrated["S"]
    explicit = shipped.extract(arch, recalibrate=recalibration_batches(8))
    raw = shipped.extract(arch, recalibrate=None)
    _same_state(default, explicit)
    bn = "features.units.0.0.expand.bn.running_var"
    assert not torch.equal(default.state_dict()[bn], raw.state_dict()[bn])
    _same_state(raw, shipped.extract(arch, recalibrate=0))


@pytest.mark.parametrize("bad", [-1, True, 2.5])
def test_extract_refuses_a_bad_recalibrate_argument(shipped: EASNet, bad: object):
    with pytest.raises((ValueError, TypeError), match="recalibrate"):
        shipped.extract(ARCHS["S"], recalibrate=bad)  # type: ignore[arg-type]


# a preset and a sampled arch: the code path is one for every arch (L, M and another sampled one added 125 s of CI
# on the 2-core VM, most of it recalibrating L twice)
@pytest.mark.parametrize("name", ["S", "random0"])
def test_export_cli_and_service_give_the_python_api_network(shipped: EASNet, recalibrated: dict, name: str, tmp_path):
    """README's ``EASNet.from_pretrained().extract(arch)``, ``easnet export`` and the service's build agree."""
    arch = ARCHS[name]
    api = recalibrated[name]
    out = tmp_path / "cli.safetensors"
    assert main(["export", "--arch", json.dumps(arch.to_json()), "-o", str(out)]) == 0
    _same_state(load_subnet(out), api)
    (tmp_path / "svc").mkdir()
    SubnetBuilder(shipped, 8)(arch, (96, 192), tmp_path / "svc")
    _same_state(load_subnet(tmp_path / "svc" / WEIGHTS_FILE), api)


@needs(default_sample_path(), "the real Scene Flow pair")
# one arch: it runs the real pair three times (L alone was 127 s of CI on the 2-core VM, a sampled one 33 s);
# every arch takes this code path
@pytest.mark.parametrize("name", ["S"])
def test_out_of_the_box_epe_is_the_recalibrated_one_on_the_real_pair(
    shipped: EASNet, recalibrated: dict, name: str, capsys
):
    """On the real pair at 270x480, ``from_pretrained().extract(arch)`` scores what ``easnet eval`` (which
    recalibrates) scores, and far better than the supernet's stored (EASNet-L) statistics, which were 13 px worse
    for EASNet-S at full resolution. (How far other batch sets move it: BENCHMARKS.md, "BN recalibration noise".)"""
    from easnet_search.data import SceneFlowSample

    arch = ARCHS[name]
    pair = SceneFlowSample()
    default = evaluate(recalibrated[name], pair, resolution=(270, 480)).metrics["epe"]
    argv = ["eval", "--arch", json.dumps(arch.to_json()), "--data", "sceneflow-sample", "--resolution", "270x480"]
    assert main([*argv, "--json"]) == 0
    assert abs(json.loads(capsys.readouterr().out)["epe"] - default) <= 0.2
    # the stored statistics are EASNet-L's own: for every other sub-network they are wrong
    raw = evaluate(shipped.extract(arch, recalibrate=None).eval(), pair, resolution=(270, 480)).metrics["epe"]
    assert raw > default + 1.0, (raw, default)
