"""The project's network against the authors' implementation, number for number (``../shared/reference``)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file
from shared_data import SHARED, missing_reason

from easnet_search import Arch, EASNet, StereoTrace

REF = SHARED / "reference"
WEIGHTS = REF / "reference-random-weights.safetensors"
OUTPUTS = REF / "reference-outputs.npz"
MANIFEST = REF / "reference-manifest.json"
NAMES = ["L", "M", "S", "mixed"]
DISPARITIES = (64, 32, 16, 8)

REL_TOL = 1e-4
DISP_ABS_TOL = 1e-3  # px

if not (WEIGHTS.is_file() and OUTPUTS.is_file() and MANIFEST.is_file()):
    pytest.skip(
        missing_reason(REF, "the reference test vectors (the authors' implementation as numbers)"),
        allow_module_level=True,
    )


# ---------------------------------------------------------------------------------------------- fixtures ------------


@pytest.fixture(scope="module")
def manifest() -> dict:
    return json.loads(MANIFEST.read_text())


@pytest.fixture(scope="module")
def ref() -> dict[str, torch.Tensor]:
    with np.load(OUTPUTS) as z:
        return {k: torch.from_numpy(z[k].copy()) for k in z.files}


@pytest.fixture(scope="module")
def authors_state() -> dict[str, torch.Tensor]:
    return load_file(str(WEIGHTS))


@pytest.fixture(scope="module")
def net() -> EASNet:
    return EASNet.from_reference_checkpoint(WEIGHTS)


@pytest.fixture(scope="module")
def traces(net: EASNet, ref: dict[str, torch.Tensor], manifest: dict) -> dict[str, StereoTrace]:
    """One supernet trace per reference sub-network, shared by the tests below."""
    out = {}
    with torch.no_grad():
        for name in NAMES:
            out[name] = net.trace(ref["left"], ref["right"], _arch(manifest, name))
    return out


def _arch(manifest: dict, name: str) -> Arch:
    return Arch.from_json(manifest["archs"][name]["arch"])


def _rel_l2(a: torch.Tensor, b: torch.Tensor) -> float:
    ref = b.double().norm().item()
    assert ref > 0
    return (a.double() - b.double()).norm().item() / ref


def _compare(trace: StereoTrace, ref: dict[str, torch.Tensor], name: str, arch: Arch) -> None:
    """Every reference tensor of ``name`` within tolerance; collects all failures into one message."""
    groups = {"feature": trace.features, "cost": trace.costs, "aggregated": trace.aggregated, "out": trace.outputs}
    expected_counts = {"feature": arch.s, "cost": arch.s, "aggregated": arch.s, "out": arch.s + 2}
    problems = []
    for kind, tensors in groups.items():
        keys = sorted(
            (k for k in ref if re.fullmatch(rf"{re.escape(name)}\.{kind}\d+", k)),
            key=lambda k: int(k[len(name) + len(kind) + 1 :]),
        )
        assert len(keys) == expected_counts[kind], (kind, keys)
        assert len(tensors) == len(keys), (kind, len(tensors), len(keys))
        for key, got in zip(keys, tensors, strict=True):
            want = ref[key]
            if tuple(got.shape) != tuple(want.shape):
                problems.append(f"{key}: shape {tuple(got.shape)} != {tuple(want.shape)}")
                continue
            err = _rel_l2(got, want)
            if not err < REL_TOL:
                problems.append(f"{key}: relative L2 {err:.3g}")
    last = ref[f"{name}.out{arch.s + 1}"]
    if trace.disparity.shape == last.shape:
        err = (trace.disparity - last).abs().max().item()
        if not err < DISP_ABS_TOL:
            problems.append(f"{name} disparity: max abs error {err:.3g} px")
    assert not problems, "\n".join(problems)


# ------------------------------------------------------------------------------------------------ tests -------------


def test_loaded_weights_are_float32(net: EASNet, authors_state: dict[str, torch.Tensor]) -> None:
    assert len(authors_state) == 1564
    for k, v in net.state_dict().items():
        if v.is_floating_point():
            assert v.dtype == torch.float32, k
    assert not net.training


def test_manifest_keys_match_file(manifest: dict, authors_state: dict[str, torch.Tensor]) -> None:
    keys = manifest["state_dict_keys"]
    assert set(keys) == set(authors_state)
    for k, info in keys.items():
        assert list(authors_state[k].shape) == info["shape"], k


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.slow
def test_supernet_reproduces_reference(traces: dict[str, StereoTrace], ref: dict, manifest: dict, name: str) -> None:
    _compare(traces[name], ref, name, _arch(manifest, name))


@pytest.mark.parametrize("name", NAMES)
def test_extracted_subnet_reproduces_reference(net: EASNet, ref: dict, manifest: dict, name: str) -> None:
    arch = _arch(manifest, name)
    sub = net.extract(arch, recalibrate=None)
    with torch.no_grad():
        trace = sub.trace(ref["left"], ref["right"])
    _compare(trace, ref, name, arch)


@pytest.mark.parametrize("name", NAMES)
def test_output_shapes_and_parameter_counts_match_manifest(
    traces: dict[str, StereoTrace], net: EASNet, manifest: dict, name: str
) -> None:
    info = manifest["archs"][name]
    arch = _arch(manifest, name)
    assert [list(o.shape) for o in traces[name].outputs] == info["outputs"]
    # The authors' extracted network keeps all four final 1x1 convs (with bias) of the aggregation even when S < 4;
    # ours holds only the S it uses. Everything else must count the same.
    unused_heads = sum(d * d + d for d in DISPARITIES[arch.s :])
    assert net.extract(arch, recalibrate=None).num_params() + unused_heads == info["params_extracted_reference"]


@pytest.mark.slow
def test_eval_forward_equals_trace_disparity(net: EASNet, ref: dict, traces: dict[str, StereoTrace]) -> None:
    arch = Arch.preset("S")
    with torch.no_grad():
        out = net(ref["left"], ref["right"], arch=arch)
    assert torch.equal(out, traces["S"].disparity)


# ------------------------------------------------------------------------------- the authors' older spellings ------


def _old_spelling(key: str) -> str:
    """``feature_extractor.{i}.conv.X.conv.conv.weight`` -> ``...{i}.mobile_inverted_conv.X.conv.weight``."""
    if not key.startswith("feature_extractor."):
        return key
    key = key.replace(".bn.bn.", ".bn.").replace(".conv.conv.", ".conv.").replace(".linear.linear.", ".linear.")
    return re.sub(r"^feature_extractor\.(\d+)\.conv\.", r"feature_extractor.\1.mobile_inverted_conv.", key)


def test_old_spelling_helper() -> None:
    assert (
        _old_spelling("feature_extractor.5.conv.depth_conv.conv.conv.weight")
        == "feature_extractor.5.mobile_inverted_conv.depth_conv.conv.weight"
    )
    assert (
        _old_spelling("feature_extractor.0.conv.inverted_bottleneck.bn.bn.running_var")
        == "feature_extractor.0.mobile_inverted_conv.inverted_bottleneck.bn.running_var"
    )
    assert (
        _old_spelling("feature_extractor.5.conv.depth_conv.conv.7to5_matrix")
        == "feature_extractor.5.mobile_inverted_conv.depth_conv.conv.7to5_matrix"
    )


@pytest.mark.parametrize(("mode", "wrapped"), [("all_old", True), ("mixed", False)])
def test_old_spelling_torch_checkpoint_loads_identically(
    net: EASNet,
    authors_state: dict,
    ref: dict,
    traces: dict[str, StereoTrace],
    tmp_path: Path,
    mode: str,
    wrapped: bool,
) -> None:
    """A ``torch.save`` checkpoint (their ``{"state_dict": ...}`` dict, or a bare state dict) in older spellings."""
    rng = np.random.default_rng(5)
    state = {}
    for k, v in authors_state.items():
        use_old = mode == "all_old" or bool(rng.integers(2))
        state[_old_spelling(k) if use_old else k] = v
    renamed = sum(1 for k in state if "mobile_inverted_conv" in k)
    n_feature = sum(1 for k in authors_state if k.startswith("feature_extractor."))
    if mode == "all_old":
        assert renamed == n_feature
    else:
        assert 0.3 * n_feature < renamed < 0.7 * n_feature
    assert len(state) == len(authors_state)
    path = tmp_path / "checkpoint.pth"
    torch.save({"state_dict": state, "epoch": 12, "best_epe": 0.75} if wrapped else state, path)
    loaded = EASNet.from_reference_checkpoint(path)
    own = net.state_dict()
    back = loaded.state_dict()
    assert own.keys() == back.keys()
    for k in own:
        assert torch.equal(back[k], own[k]), k
    if wrapped:
        with torch.no_grad():
            assert torch.equal(loaded(ref["left"], ref["right"], arch=Arch.preset("S")), traces["S"].disparity)


class _NotATensor:
    """An arbitrary pickled object: a weights-only load must refuse it."""


def test_checkpoint_with_arbitrary_objects_is_refused(authors_state: dict, tmp_path: Path) -> None:
    path = tmp_path / "evil.pth"
    torch.save({"state_dict": dict(authors_state), "extra": _NotATensor()}, path)
    with pytest.raises(ValueError):
        EASNet.from_reference_checkpoint(path)


# ------------------------------------------------------------------------------------- strict key checking ---------


def _write(state: dict[str, torch.Tensor], path: Path) -> Path:
    save_file({k: v.contiguous() for k, v in state.items()}, str(path))
    return path


@pytest.mark.parametrize(
    "key",
    [
        "feature_extractor.5.conv.depth_conv.se.fc.expand.bias",
        "feature_extractor.15.conv.depth_conv.conv.5to3_matrix",
        "aggregation.fusions.4.branches.0.0.conv2.offset_conv.weight",
        "refinement.1.final_conv.bias",
    ],
)
def test_missing_key_raises_naming_it(authors_state: dict, tmp_path: Path, key: str) -> None:
    from easnet_search.reference import translate_key

    state = dict(authors_state)
    del state[key]
    path = _write(state, tmp_path / "missing.safetensors")
    with pytest.raises(ValueError) as info:
        EASNet.from_reference_checkpoint(path)
    msg = str(info.value)
    assert "missing" in msg.lower()
    assert key in msg or translate_key(key) in msg, msg


@pytest.mark.parametrize(
    "key",
    [
        "feature_extractor.16.conv.point_linear.conv.conv.weight",  # a 17th block
        "aggregation.final_conv.4.weight",  # a fifth scale
        "refinement.0.something_else.weight",  # unrecognised name
        "classifier.weight",
    ],
)
def test_unexpected_key_raises_naming_it(authors_state: dict, tmp_path: Path, key: str) -> None:
    from easnet_search.reference import translate_key

    state = dict(authors_state)
    state[key] = torch.zeros(4, 4, dtype=torch.float16)
    path = _write(state, tmp_path / "unexpected.safetensors")
    with pytest.raises(ValueError) as info:
        EASNet.from_reference_checkpoint(path)
    msg = str(info.value)
    try:
        ours = translate_key(key)
    except ValueError:
        ours = key
    assert key in msg or ours in msg, msg


def test_wrong_shape_raises(authors_state: dict, tmp_path: Path) -> None:
    key = "aggregation.final_conv.0.weight"
    state = dict(authors_state)
    state[key] = torch.zeros(1, 1, 1, 1, dtype=torch.float16)
    path = _write(state, tmp_path / "shape.safetensors")
    with pytest.raises(ValueError, match="shape"):
        EASNet.from_reference_checkpoint(path)


def test_missing_file_and_garbage_raise(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        EASNet.from_reference_checkpoint(tmp_path / "nope.pth")
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(ValueError):
        EASNet.from_reference_checkpoint(bad)
