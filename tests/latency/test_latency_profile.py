"""Profiling: pieces, backends, timing, calibration fit, validation figures and a whole tiny profile."""

import numpy as np
import pytest
import torch

from easnet_search import Arch, EASNet
from easnet_search.latency import LatencyTable, OnnxRuntimeBackend, TorchBackend, make_backend, profile_table
from easnet_search.latency.backends import check_device
from easnet_search.latency.calibrate import fit_calibration, validation_figures
from easnet_search.latency.keys import all_keys
from easnet_search.latency.pieces import iter_pieces, num_pieces
from easnet_search.latency.timing import time_callable
from easnet_search.stereo import padded_size

TINY = (48, 96)


@pytest.fixture(scope="module")
def net() -> EASNet:
    torch.manual_seed(0)
    return EASNet().eval()


def test_pieces_are_every_key_and_run(net):
    pieces = list(iter_pieces(net, TINY))
    assert sorted(p.key for p in pieces) == sorted(all_keys()) and len(pieces) == num_pieces()
    with torch.no_grad():
        for p in pieces:
            out = p.module(*p.inputs)
            assert all(torch.isfinite(o).all() for o in (out if isinstance(out, tuple) else (out,)))
    assert torch.is_grad_enabled()  # iterating must not leave no_grad switched on


def test_pieces_chain_like_the_network(net):
    """Each block piece's output has the shape the next piece takes (so the shapes are the deployed ones)."""
    pieces = {p.key: p for p in iter_pieces(net, (96, 192))}
    x = pieces["block/u0/first/k3/e2"].inputs[0]
    with torch.no_grad():
        for u in range(4):
            first = pieces[f"block/u{u}/first/k5/e4"]
            assert first.inputs[0].shape == x.shape
            x = first.module(x)
            assert pieces[f"block/u{u}/rest/k5/e4"].inputs[0].shape == x.shape
            assert pieces[f"cost/s{u}"].inputs[0].shape[1:] == x.shape[1:]


def test_padded_size():
    assert padded_size((540, 960)) == (576, 960)
    assert padded_size((48, 96)) == (48, 96)
    assert padded_size((49, 95)) == (96, 96)
    assert padded_size((1, 47)) == (48, 48)


def test_time_callable_counts_calls():
    calls = []
    t = time_callable(lambda: calls.append(1), repetitions=4, warmup=2)
    assert len(calls) == 6 and t.count == 4 and t.median_ms >= 0 and t.std_ms >= 0
    with pytest.raises(ValueError):
        time_callable(lambda: None, repetitions=0, warmup=0)


def test_fit_calibration_recovers_a_line():
    raw = [10.0, 20.0, 30.0, 40.0]
    cal = fit_calibration(raw, [2 * r + 5 for r in raw])
    assert cal.slope == pytest.approx(2.0) and cal.intercept == pytest.approx(5.0) and cal.n == 4
    # a decreasing fit is not a latency model: fall back to the median ratio
    cal = fit_calibration([10.0, 20.0], [30.0, 25.0])
    assert cal.slope > 0 and cal.intercept == 0.0


def test_validation_figures():
    v = validation_figures([100, 200, 360, 400], [100, 210, 300, 400])
    assert v["n"] == 4
    assert v["within_10pct"] == pytest.approx(0.75)
    assert v["mape"] == pytest.approx(100 * (0 + 10 / 210 + 60 / 300 + 0) / 4)
    assert v["kendall_tau"] == pytest.approx(1.0)


def test_backend_errors():
    with pytest.raises(ValueError, match="unknown backend"):
        make_backend("tensorrt")
    with pytest.raises(ValueError, match="accepted: cpu"):
        check_device("tpu")
    with pytest.raises(ValueError, match="dtype"):
        TorchBackend(dtype="int8")
    with pytest.raises(ValueError, match="float32 graphs only"):
        OnnxRuntimeBackend(dtype="bfloat16")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            TorchBackend(device="cuda:0")


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_torch_backend_runs_a_block(net, dtype):
    piece = next(iter_pieces(net, TINY))
    with torch.no_grad():
        expected = piece.module(*piece.inputs)
    out = TorchBackend(dtype=dtype).prepare(piece.module, piece.inputs)()
    tol = 1e-4 if dtype == "float32" else 5e-2
    assert torch.allclose(out.float(), expected, atol=tol, rtol=tol)


@pytest.mark.slow
def test_onnxruntime_backend_matches_torch(net):
    pieces = {p.key: p for p in iter_pieces(net, TINY)}
    for key in ("block/u1/first/k7/e6", "aggregation/S2", "refine/half"):
        piece = pieces[key]
        with torch.no_grad():
            expected = piece.module(*piece.inputs)
        got = OnnxRuntimeBackend().prepare(piece.module, piece.inputs)()
        expected = expected if isinstance(expected, tuple) else (expected,)
        for e, g in zip(expected, got):
            np.testing.assert_allclose(g, e.numpy(), rtol=1e-3, atol=1e-3)


@pytest.mark.slow
def test_tiny_profile_gives_a_valid_calibrated_validated_table(net, tmp_path):
    phases = []
    table = profile_table(
        net,
        TINY,
        repetitions=3,
        warmup=0,
        calibrate=4,
        validate=2,
        e2e_repetitions=2,
        progress=lambda phase, done, total: phases.append((phase, done, total)),
    )
    assert phases[-1] == ("timing", 2 * (len(all_keys()) + 6), 2 * (len(all_keys()) + 6))
    # 3 repetitions over 2 rounds: each entry is timed twice per round
    assert {e["count"] for e in table.entries.values()} == {4} and table.meta["rounds"] == 2
    assert set(table.entries) == set(all_keys())
    assert table.meta["resolution"] == list(TINY) and table.meta["backend"] == "torch"
    assert table.meta["profile_seconds"] > 0 and table.meta["threads"] >= 1
    assert table.calibration.n == 4 and table.calibration.slope > 0
    assert table.validation["n"] == 2 and 0 <= table.validation["within_10pct"] <= 1
    assert len(table.validation["samples"]) == 2
    cal_ids = {Arch.from_json(s["arch"]).id for s in table.calibration.samples}
    val_ids = {Arch.from_json(s["arch"]).id for s in table.validation["samples"]}
    assert Arch.preset("L").id in cal_ids and not cal_ids & val_ids  # held out
    path = tmp_path / "tiny.json"
    table.save(path)
    loaded = LatencyTable.load(path)
    assert loaded.predict(Arch.preset("M")) == pytest.approx(table.predict(Arch.preset("M")))


def test_profile_rejects_bad_counts(net):
    with pytest.raises(ValueError, match="calibrate"):
        profile_table(net, TINY, calibrate=-1)


class _Live:
    """A prepared run that counts how many of its kind are alive (the stand-in for a compiled graph)."""

    alive = 0
    most = 0

    def __init__(self, module, inputs) -> None:
        self.module, self.inputs = module, inputs
        _Live.alive += 1
        _Live.most = max(_Live.most, _Live.alive)

    def __call__(self) -> object:
        with torch.no_grad():
            return self.module(*self.inputs)

    def __del__(self) -> None:
        _Live.alive -= 1


class _CountingBackend(TorchBackend):
    def prepare(self, module, inputs):  # noqa: ANN001, ANN201
        return _Live(module, inputs)


@pytest.mark.slow
@pytest.mark.parametrize("chunks", [1, 3])
def test_chunks_hold_only_their_share_of_prepared_graphs(net, monkeypatch, chunks):
    from easnet_search.latency import backends

    monkeypatch.setitem(backends.BACKENDS, "counting", _CountingBackend)
    _Live.alive = _Live.most = 0
    table = profile_table(
        net,
        TINY,
        backend="counting",
        repetitions=2,
        warmup=0,
        calibrate=4,
        validate=2,
        e2e_repetitions=2,
        chunks=chunks,
    )
    total = num_pieces() + 6
    assert _Live.most <= -(-total // chunks) + 1  # one chunk at a time (the supernet's pieces are shared)
    if chunks == 1:
        assert _Live.most == total
    assert set(table.entries) == set(all_keys()) and {e["count"] for e in table.entries.values()} == {2}
    assert table.calibration.n == 4 and table.validation["n"] == 2
    assert table.meta.get("chunks", 1) == chunks


def test_profile_rejects_bad_chunks(net):
    with pytest.raises(ValueError, match="chunks must be >= 1"):
        profile_table(net, TINY, chunks=0)
