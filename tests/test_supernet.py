"""The EASNet supernet and the static sub-networks extracted from it."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from net_helpers import randomise_
from torch import nn

from easnet_search import Arch, EASNet, EASNetSubnet, load_subnet, normalize_image
from easnet_search.arch import make_divisible
from easnet_search.flops import count_flops

H, W = 48, 96
ODD = (50, 101)
DISPARITIES = (64, 32, 16, 8)
UNIT_CHANNELS = (24, 32, 64, 128)
PRESETS = {name: Arch.preset(name) for name in "LMS"}
_rng = np.random.default_rng(20240601)
SAMPLED = [Arch.sample(_rng) for _ in range(6)]
ARCHS = list(PRESETS.values()) + SAMPLED
ARCH_IDS = [f"{n}" for n in PRESETS] + [f"sampled{i}-S{a.s}" for i, a in enumerate(SAMPLED)]


def images(h: int = H, w: int = W, b: int = 1, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """A normalised pair in which the right view is the left one shifted, plus noise."""
    g = torch.Generator().manual_seed(seed)
    base = torch.rand(b, 3, h, w + 8, generator=g)
    left = base[..., 8:]
    right = base[..., :-8] * 0.9 + 0.1 * torch.rand(b, 3, h, w, generator=g)
    return normalize_image(left.contiguous()), normalize_image(right.contiguous())


def rel_l2(a: torch.Tensor, b: torch.Tensor) -> float:
    assert a.shape == b.shape, (a.shape, b.shape)
    ref = b.double().norm().item()
    assert ref > 0, "reference output is all zero: the comparison would prove nothing"
    return (a.double() - b.double()).norm().item() / ref


@pytest.fixture(scope="module")
def net() -> EASNet:
    torch.manual_seed(0)
    return randomise_(EASNet()).eval()


def fresh(net: EASNet) -> EASNet:
    return copy.deepcopy(net)


# ------------------------------------------------- (a) supernet == extracted sub-network ------------------------------


@pytest.mark.parametrize("arch", ARCHS, ids=ARCH_IDS)
def test_extracted_equals_supernet(net: EASNet, arch: Arch) -> None:
    left, right = images(seed=1)
    sub = net.extract(arch, recalibrate=None)
    assert isinstance(sub, EASNetSubnet)
    assert not sub.training
    with torch.no_grad():
        ref = net(left, right, arch=arch)
        out = sub(left, right)
    assert ref.shape == out.shape == (1, H, W)
    assert torch.isfinite(ref).all()
    assert rel_l2(out, ref) < 1e-5


@pytest.mark.parametrize("arch", [PRESETS["S"], SAMPLED[0], SAMPLED[1]], ids=["S", "sampled0", "sampled1"])
def test_extracted_equals_supernet_odd_size_batch(net: EASNet, arch: Arch) -> None:
    left, right = images(*ODD, b=2, seed=2)
    with torch.no_grad():
        ref = net(left, right, arch=arch)
        out = net.extract(arch, recalibrate=None)(left, right)
    assert ref.shape == out.shape == (2, *ODD)
    assert rel_l2(out, ref) < 1e-5


def test_extracted_trace_equals_supernet_trace(net: EASNet) -> None:
    arch = SAMPLED[2]
    left, right = images(seed=3)
    with torch.no_grad():
        a = net.trace(left, right, arch)
        b = net.extract(arch, recalibrate=None).trace(left, right)
    for name in ("features", "costs", "aggregated", "outputs"):
        xs, ys = getattr(a, name), getattr(b, name)
        assert len(xs) == len(ys)
        for x, y in zip(xs, ys, strict=True):
            assert rel_l2(y, x) < 1e-5, name
    assert len(a.features) == len(a.costs) == len(a.aggregated) == arch.s
    assert len(a.outputs) == arch.s + arch.r
    assert torch.equal(a.disparity, a.outputs[-1])


def test_archs_give_different_outputs(net: EASNet) -> None:
    """Sanity check that the comparisons above can fail: different sub-networks disagree."""
    left, right = images(seed=1)
    with torch.no_grad():
        outs = [net(left, right, arch=a) for a in (PRESETS["L"], PRESETS["S"], SAMPLED[0])]
    assert rel_l2(outs[0], outs[1]) > 1e-3
    assert rel_l2(outs[0], outs[2]) > 1e-3


def test_eval_pads_and_crops_consistently(net: EASNet) -> None:
    """An odd-size input runs as its padded version: top rows and right columns of padding are cropped away."""
    arch = PRESETS["S"]
    left, right = images(*ODD, seed=4)
    ph, pw = (-ODD[0]) % 48, (-ODD[1]) % 48
    padded_l = torch.nn.functional.pad(left, (0, pw, ph, 0))
    padded_r = torch.nn.functional.pad(right, (0, pw, ph, 0))
    with torch.no_grad():
        out = net(left, right, arch=arch)
        full = net(padded_l, padded_r, arch=arch)
    assert out.shape == (1, *ODD)
    assert full.shape == (1, ODD[0] + ph, ODD[1] + pw)
    assert rel_l2(out, full[:, ph:, : ODD[1]]) < 1e-6


def test_default_arch_is_largest(net: EASNet) -> None:
    left, right = images(seed=5)
    with torch.no_grad():
        assert torch.equal(net(left, right), net(left, right, arch=Arch.largest()))


def test_arch_must_be_an_arch(net: EASNet) -> None:
    left, right = images()
    for bad in (PRESETS["S"].to_json(), "S", 3):
        with pytest.raises(ValueError):
            net(left, right, arch=bad)
        with pytest.raises(ValueError):
            net.extract(bad, recalibrate=None)


# ------------------------------------------------------------- (b) parameter counts -----------------------------------


@pytest.mark.parametrize(("name", "expected"), [("L", 5.067e6), ("M", 3.032e6), ("S", 0.782e6)])
def test_extracted_parameter_counts(net: EASNet, name: str, expected: float) -> None:
    sub = net.extract(PRESETS[name], recalibrate=None)
    n = sub.num_params()
    assert n == sum(p.numel() for p in sub.parameters())
    assert abs(n - expected) / expected < 0.01, n


def test_supernet_parameter_count(net: EASNet) -> None:
    n = sum(p.numel() for p in net.parameters())
    assert abs(n - 5.079e6) / 5.079e6 < 1e-3, n
    # the supernet holds exactly the largest sub-network plus the kernel-transform matrices (16 x (625 + 81))
    assert n == net.extract(Arch.largest(), recalibrate=None).num_params() + 16 * (25 * 25 + 9 * 9)


def test_sampled_parameter_counts_are_between_smallest_and_largest(net: EASNet) -> None:
    smallest = net.extract(Arch.uniform(3, 2, 2, 2, r=0), recalibrate=None).num_params()
    largest = net.extract(Arch.largest(), recalibrate=None).num_params()
    for arch in SAMPLED:
        assert smallest <= net.extract(arch, recalibrate=None).num_params() <= largest, arch.summary()


# ----------------------------------------------------------------- (c) train mode -------------------------------------


@pytest.mark.parametrize("arch", [PRESETS["S"], SAMPLED[1]], ids=["S", "sampled1"])
def test_train_mode_outputs(net: EASNet, arch: Arch) -> None:
    model = fresh(net).train()
    b = 2
    left, right = images(b=b, seed=6)
    outs = model(left, right, arch=arch)
    assert isinstance(outs, list)
    assert len(outs) == arch.s + 2
    for j in range(arch.s):
        f = 3 * 2 ** (arch.s - 1 - j)  # coarsest first
        assert outs[j].shape == (b, H // f, W // f), (j, outs[j].shape)
    assert outs[-2].shape == (b, H // 2, W // 2)
    assert outs[-1].shape == (b, H, W)
    loss = sum(o.mean() for o in outs)
    loss.backward()
    first = model.features.units[0][0].expand.conv.weight
    assert first.grad is not None and first.grad.abs().sum() > 0
    # the extracted sub-network of a training supernet trains too (it holds and runs its r refinements)
    sub = model.extract(arch, recalibrate=None)
    assert sub.training
    assert len(sub(left, right)) == arch.s + arch.r


@pytest.mark.parametrize("r", [0, 1, 2])
def test_refinement_depth_answers_with_the_stage_it_stops_at(net: EASNet, r: int) -> None:
    """r = 0 / 1 answer with the 1/3-scale regression / the 1/2 refinement upsampled (values rescaled); the
    extracted sub-network holds only the refinement stages it runs and equals the supernet."""
    from easnet_search.ops.disparity import upsample_disparity

    base = SAMPLED[3].with_refinement(2)
    arch = base.with_refinement(r)
    left, right = images(seed=11)
    with torch.no_grad():
        trace = net.trace(left, right, base)
        expected = upsample_disparity(trace.outputs[base.s - 1 + r].unsqueeze(1), (H, W)).squeeze(1)
        got = net(left, right, arch=arch)
        sub = net.extract(arch, recalibrate=None)
        assert len(sub.refinement) == r
        assert not any(k.startswith(f"refinement.{r}.") for k in sub.state_dict())
        out = sub(left, right)
        fused = sub.fuse()(left, right)
    assert got.shape == out.shape == (1, H, W)
    assert rel_l2(got, expected) < 1e-5 and rel_l2(out, got) < 1e-5 and rel_l2(fused, got) < 1e-4
    assert len(net.trace(left, right, arch).outputs) == base.s + r
    if r < 2:
        with torch.no_grad():
            assert rel_l2(got, net(left, right, arch=base)) > 1e-3  # a different answer, not the full network
    full_flops = count_flops(net.extract(base, recalibrate=None), (H, W))
    if r < 2:  # fewer refinement stages cost less; r = 2 is the base network itself
        assert count_flops(sub, (H, W)) < full_flops
    else:
        assert count_flops(sub, (H, W)) == full_flops


def test_supernet_train_mode_runs_both_refinements_for_any_r(net: EASNet) -> None:
    model = fresh(net).train()
    outs = model(*images(b=2, seed=3), arch=PRESETS["S"].with_refinement(0))
    assert len(outs) == PRESETS["S"].s + 2  # the loss supervises every answer; r only matters in eval


def test_train_mode_requires_multiple_of_48(train_net: EASNet) -> None:
    model = train_net
    for h, w in ((50, 96), (48, 100), ODD):
        left, right = images(h, w, b=2)
        with pytest.raises(ValueError, match="48"):
            model(left, right, arch=PRESETS["S"])
        with pytest.raises(ValueError, match="48"):
            model.extract(PRESETS["S"], recalibrate=None)(left, right)


def test_trace_requires_a_multiple_of_48_and_says_so(net: EASNet) -> None:
    """``trace`` runs unpadded, so another size is a ValueError naming the rule (``forward`` pads instead)."""
    left, right = images(*ODD)
    with torch.no_grad():
        for call in (
            lambda: net.trace(left, right, PRESETS["S"]),
            lambda: net.extract(PRESETS["S"], recalibrate=None).trace(left, right),
        ):
            with pytest.raises(ValueError, match="multiple of 48"):
                call()
        assert net.eval()(left, right, arch=PRESETS["S"]).shape == (1, *ODD)


# ---------------------------------------------------------------- (d) input errors ------------------------------------

_G = torch.Generator().manual_seed(0)
_OK = torch.randn(1, 3, H, W, generator=_G)
BAD_PAIRS = {
    "one_channel": (torch.randn(1, 1, H, W), torch.randn(1, 1, H, W)),
    "four_channels": (torch.randn(1, 4, H, W), torch.randn(1, 4, H, W)),
    "right_channels": (_OK, torch.randn(1, 1, H, W)),
    "size_mismatch": (_OK, torch.randn(1, 3, H, W + 48)),
    "batch_mismatch": (_OK, torch.randn(2, 3, H, W)),
    "too_small_h": (torch.randn(1, 3, 47, W), torch.randn(1, 3, 47, W)),
    "too_small_w": (torch.randn(1, 3, H, 40), torch.randn(1, 3, H, 40)),
    "tiny": (torch.randn(1, 3, 8, 8), torch.randn(1, 3, 8, 8)),
    "uint8": (torch.zeros(1, 3, H, W, dtype=torch.uint8), torch.zeros(1, 3, H, W, dtype=torch.uint8)),
    "int64": (torch.zeros(1, 3, H, W, dtype=torch.int64), torch.zeros(1, 3, H, W, dtype=torch.int64)),
    "bool": (torch.zeros(1, 3, H, W, dtype=torch.bool), torch.zeros(1, 3, H, W, dtype=torch.bool)),
    "right_int": (_OK, torch.zeros(1, 3, H, W, dtype=torch.int32)),
    "numpy": (_OK.numpy(), _OK.numpy()),
    "list": (_OK.tolist(), _OK),
    "none": (None, _OK),
    "three_d": (_OK[0], _OK[0]),
    "five_d": (_OK[None], _OK[None]),
}


@pytest.fixture(scope="module")
def small_sub(net: EASNet) -> EASNetSubnet:
    return net.extract(PRESETS["S"], recalibrate=None)


@pytest.fixture(scope="module")
def train_net(net: EASNet) -> EASNet:
    return fresh(net).train()


@pytest.mark.parametrize("case", sorted(BAD_PAIRS))
def test_input_errors(net: EASNet, small_sub: EASNetSubnet, train_net: EASNet, case: str) -> None:
    left, right = BAD_PAIRS[case]
    sub = small_sub
    calls = [
        lambda: net(left, right, arch=PRESETS["S"]),
        lambda: net.trace(left, right, PRESETS["S"]),
        lambda: sub(left, right),
        lambda: sub.trace(left, right),
    ]
    for call in calls:
        with pytest.raises(ValueError):
            with torch.no_grad():
                call()
    with pytest.raises(ValueError):
        train_net(left, right, arch=PRESETS["S"])


def test_input_error_messages_name_the_problem(net: EASNet) -> None:
    cases = {
        "one_channel": r"channel",
        "size_mismatch": r"same shape|shape",
        "too_small_h": r"48",
        "uint8": r"float",
        "numpy": r"Tensor",
    }
    for case, pattern in cases.items():
        left, right = BAD_PAIRS[case]
        with pytest.raises(ValueError, match=re.compile(pattern, re.I)):
            net(left, right, arch=PRESETS["S"])


def test_minimum_size_runs(net: EASNet) -> None:
    left, right = images(48, 48)
    with torch.no_grad():
        out = net(left, right, arch=PRESETS["S"])
    assert out.shape == (1, 48, 48)
    assert torch.isfinite(out).all()


# float32 -> dtype -> float32 is exact for float64; float16 and bfloat16 round the inputs (11 and 8 significant bits)
FLOAT_INPUT_TOL = {torch.float64: 1e-6, torch.float16: 1e-2, torch.bfloat16: 5e-2}


@pytest.mark.parametrize("dtype", sorted(FLOAT_INPUT_TOL, key=str), ids=str)
def test_other_float_inputs_run_as_float32(net: EASNet, small_sub: EASNetSubnet, dtype: torch.dtype) -> None:
    """``torch.from_numpy(img / 255.0)`` is float64, and half inputs are common: they are cast to float32 and run."""
    arch = PRESETS["S"]
    left, right = images()
    l_in, r_in = left.to(dtype), right.to(dtype)
    with torch.no_grad():
        ref = net(left, right, arch=arch)
        # exactly the float32 run of the (rounded) inputs
        as_f32 = net(l_in.float(), r_in.float(), arch=arch)
        outs = {
            "supernet": net(l_in, r_in, arch=arch),
            "subnet": small_sub(l_in, r_in),
            "trace": net.trace(l_in, r_in, arch).disparity,
        }
    for name, out in outs.items():
        assert out.dtype == torch.float32 and out.shape == (1, H, W), name
        torch.testing.assert_close(out, as_f32, rtol=1e-5, atol=1e-4, msg=name)
        assert rel_l2(out, ref) < FLOAT_INPUT_TOL[dtype], name


# -------------------------------------------------------------- (e) save and load -------------------------------------


def test_supernet_save_load_round_trip(net: EASNet, tmp_path: Path) -> None:
    path = tmp_path / "supernet.safetensors"
    net.save(path)
    assert path.is_file() and path.with_suffix(".json").is_file()
    loaded = EASNet.load(path)
    assert isinstance(loaded, EASNet) and not loaded.training
    own, back = net.state_dict(), loaded.state_dict()
    assert own.keys() == back.keys()
    for k in own:
        assert back[k].dtype == own[k].dtype, k
        assert torch.equal(back[k], own[k]), k
    left, right = images(seed=7)
    with torch.no_grad():
        for arch in (PRESETS["S"], SAMPLED[4]):
            assert torch.equal(loaded(left, right, arch=arch), net(left, right, arch=arch))


def test_supernet_save_float16(net: EASNet, tmp_path: Path) -> None:
    path = tmp_path / "supernet16.safetensors"
    net.save(path, dtype=torch.float16)
    assert path.stat().st_size < 0.6 * 4 * sum(t.numel() for t in net.state_dict().values())
    loaded = EASNet.load(path)
    rounded = fresh(net)
    with torch.no_grad():
        for t in list(rounded.parameters()) + list(rounded.buffers()):
            if t.is_floating_point():
                t.copy_(t.half().float())
    want = rounded.state_dict()
    for k, v in loaded.state_dict().items():
        if v.is_floating_point():
            assert v.dtype == torch.float32, k
        assert torch.equal(v, want[k]), k
    left, right = images(seed=8)
    arch = SAMPLED[5]
    with torch.no_grad():
        out = loaded(left, right, arch=arch)
        assert torch.equal(out, rounded(left, right, arch=arch))
        assert rel_l2(out, net(left, right, arch=arch)) < 1e-2


@pytest.mark.parametrize("arch", [PRESETS["S"], SAMPLED[1]], ids=["S", "sampled1"])
def test_subnet_save_load_round_trip(net: EASNet, arch: Arch, tmp_path: Path) -> None:
    sub = net.extract(arch, recalibrate=None)
    path = tmp_path / "sub.safetensors"
    sub.save(path)
    loaded = load_subnet(path)
    assert isinstance(loaded, EASNetSubnet) and not loaded.training
    assert loaded.arch.to_json() == arch.to_json()
    assert loaded.num_params() == sub.num_params()
    back = loaded.state_dict()
    assert back.keys() == sub.state_dict().keys()
    for k, v in sub.state_dict().items():
        assert torch.equal(back[k], v), k
    left, right = images(*ODD, seed=9)
    with torch.no_grad():
        assert torch.equal(loaded(left, right), sub(left, right))


def test_subnet_of_float16_supernet_file(net: EASNet, tmp_path: Path) -> None:
    path = tmp_path / "supernet16.safetensors"
    net.save(path, dtype=torch.float16)
    arch = SAMPLED[2]
    sub = EASNet.load(path).extract(arch, recalibrate=None)
    sub_path = tmp_path / "sub16.safetensors"
    sub.save(sub_path)
    loaded = load_subnet(sub_path)
    left, right = images(seed=10)
    with torch.no_grad():
        assert torch.equal(loaded(left, right), sub(left, right))


def test_loaders_reject_the_other_format(net: EASNet, tmp_path: Path) -> None:
    sup = tmp_path / "supernet.safetensors"
    net.save(sup)
    sub = tmp_path / "sub.safetensors"
    net.extract(PRESETS["S"], recalibrate=None).save(sub)
    with pytest.raises(ValueError):
        load_subnet(sup)
    with pytest.raises(ValueError):
        EASNet.load(sub)
    with pytest.raises(ValueError):
        EASNet.load(tmp_path / "missing.safetensors")
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"not a safetensors file at all")
    with pytest.raises(ValueError):
        EASNet.load(garbage)
    with pytest.raises(ValueError):
        load_subnet(garbage)


# ------------------------------------------------------------- (f) channel sorting ------------------------------------


def test_sort_channels_keeps_full_width_output(net: EASNet) -> None:
    model = fresh(net)
    left, right = images(seed=11)
    full_width = Arch.from_json({**SAMPLED[0].to_json(), "e": [8] * 16})
    narrow = Arch.uniform(7, 2, 4, 4)
    with torch.no_grad():
        before = {a: model.trace(left, right, a) for a in (Arch.largest(), full_width, narrow)}
        model.sort_channels_()
        after = {a: model.trace(left, right, a) for a in (Arch.largest(), full_width, narrow)}
    assert rel_l2(after[Arch.largest()].disparity, before[Arch.largest()].disparity) < 1e-5
    assert rel_l2(after[full_width].disparity, before[full_width].disparity) < 1e-5
    # a narrow sub-network keeps different (the most important) channels after sorting: its features change
    # a lot, and its disparity measurably (far above float round-off)
    assert rel_l2(after[narrow].features[0], before[narrow].features[0]) > 1e-2
    assert rel_l2(after[narrow].disparity, before[narrow].disparity) > 1e-5
    # and the sorted order is by importance: L1 norm of the projecting conv's input channels, non-increasing
    for unit in model.features.units:
        for block in unit:
            imp = block.project.conv.weight.abs().sum(dim=(0, 2, 3))
            assert torch.all(imp[:-1] >= imp[1:])


def test_sort_channels_is_idempotent(net: EASNet) -> None:
    model = fresh(net)
    model.sort_channels_()
    once = {k: v.clone() for k, v in model.state_dict().items()}
    model.sort_channels_()
    for k, v in model.state_dict().items():
        assert torch.equal(v, once[k]), k


# -------------------------------------------------------------------- (g) fuse ----------------------------------------


@pytest.mark.parametrize(
    "arch", [pytest.param(PRESETS["L"], marks=pytest.mark.slow), PRESETS["S"], SAMPLED[3]], ids=["L", "S", "sampled3"]
)
def test_fuse_equals_unfused(net: EASNet, arch: Arch) -> None:
    sub = net.extract(arch, recalibrate=None)
    fused = sub.fuse()
    assert fused is not sub
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fused.modules())
    assert any(isinstance(m, nn.BatchNorm2d) for m in sub.modules()), "fuse must not modify the original"
    left, right = images(*(ODD if arch.s < 4 else (H, W)), seed=12)
    with torch.no_grad():
        ref = sub(left, right)
        out = fused(left, right)
    assert rel_l2(out, ref) < 1e-5
    assert fused.num_params() < sub.num_params()


def test_fuse_of_training_subnet_uses_running_statistics(net: EASNet) -> None:
    sub = net.extract(PRESETS["S"], recalibrate=None).train()
    fused = sub.fuse()
    assert not fused.training
    left, right = images(seed=13)
    with torch.no_grad():
        assert rel_l2(fused(left, right), sub.eval()(left, right)) < 1e-5


# --------------------------------------------------------- (h) extracted module is static -----------------------------


def _expected_blocks(arch: Arch) -> list[tuple[int, int, int, int]]:
    """(unit, position, kernel, mid) of every block ``arch`` runs."""
    out = []
    for u in range(arch.s):
        for p in range(arch.d[u]):
            i = 4 * u + p
            cin = (3 if u == 0 else UNIT_CHANNELS[u - 1]) if p == 0 else UNIT_CHANNELS[u]
            out.append((u, p, arch.ks[i], make_divisible(round(cin * arch.e[i]), 8)))
    return out


@pytest.mark.parametrize("arch", ARCHS, ids=ARCH_IDS)
def test_extracted_module_holds_only_what_it_uses(net: EASNet, arch: Arch) -> None:
    sub = net.extract(arch, recalibrate=None)
    keys = list(sub.state_dict())
    assert not any("transform_" in k for k in keys)
    assert not any(type(m).__name__.startswith("Elastic") for m in sub.modules())
    assert len(sub.features.units) == arch.s
    assert [len(u) for u in sub.features.units] == list(arch.d[: arch.s])
    for u, p, kernel, mid in _expected_blocks(arch):
        block = sub.features.units[u][p]
        assert tuple(block.dw.conv.weight.shape) == (mid, 1, kernel, kernel)
        assert block.expand.conv.weight.shape[0] == mid
        assert block.project.conv.weight.shape[1] == mid
    for k in keys:
        m = re.search(r"branches\.(\d+)\.", k)
        if m:
            assert int(m.group(1)) < arch.s, k
        m = re.search(r"fuse\.(\d+)\.(\d+)\.", k)
        if m:
            assert int(m.group(1)) < arch.s and int(m.group(2)) < arch.s, k
        m = re.search(r"heads\.(\d+)\.", k)
        if m:
            assert int(m.group(1)) < arch.s, k


@pytest.mark.parametrize("arch", [PRESETS["S"], SAMPLED[0]], ids=["S", "sampled0"])
def test_every_extracted_parameter_is_used(net: EASNet, arch: Arch) -> None:
    # train mode: the loss reads every output (the coarse pyramid maps too), so every parameter must get a gradient
    sub = fresh(net).extract(arch, recalibrate=None).train()
    left, right = images(b=2, seed=14)
    sum(o.mean() for o in sub(left, right)).backward()
    unused = [n for n, p in sub.named_parameters() if p.grad is None]
    assert not unused, unused


@pytest.mark.parametrize("arch", [PRESETS["S"], SAMPLED[1]], ids=["S", "sampled1"])
def test_extracted_runs_under_no_grad(net: EASNet, arch: Arch) -> None:
    sub = net.extract(arch, recalibrate=None)
    for h, w, b in ((H, W, 2), (*ODD, 1)):
        left, right = images(h, w, b=b, seed=15)
        with torch.no_grad():
            out = sub(left, right)
        assert out.shape == (b, h, w)
        assert not out.requires_grad
        assert out.dtype == torch.float32
        assert torch.isfinite(out).all()
        assert (out >= 0).all()  # refinement ends with a ReLU


def test_extraction_does_not_share_storage_with_supernet(net: EASNet) -> None:
    model = fresh(net)
    arch = PRESETS["S"]
    sub = model.extract(arch, recalibrate=None)
    left, right = images(seed=16)
    with torch.no_grad():
        before = sub(left, right)
        for p in model.parameters():
            p.mul_(0.5)
        for b in model.buffers():
            if b.is_floating_point():
                b.add_(1.0)
        assert torch.equal(sub(left, right), before)


# --------------------------------------------------------------------- (i) FLOPs --------------------------------------


@pytest.mark.parametrize(
    ("name", "expected"),
    [pytest.param("L", 249e9, marks=pytest.mark.slow), pytest.param("M", 231e9, marks=pytest.mark.slow), ("S", 202e9)],
)
def test_flops_at_540x960(net: EASNet, name: str, expected: float) -> None:
    flops = count_flops(net.extract(PRESETS[name], recalibrate=None), (540, 960))
    assert abs(flops - expected) / expected < 0.01, flops / 1e9
    # 540 pads to 576: the same count as the padded size
    assert flops == count_flops(net.extract(PRESETS[name], recalibrate=None), (576, 960))
