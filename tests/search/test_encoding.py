"""Arch encodings for the predictor and the exact analytic parameter / FLOP counts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from easnet_search import Arch, EASNet, EASNetSubnet
from easnet_search.arch import REFINE_CHOICES, SCALE_CHOICES
from easnet_search.flops import count_flops
from easnet_search.search import encoding as enc


def _with_inactive_changed(arch: Arch, rng: np.random.Generator) -> Arch:
    """``arch`` with every choice it does not run redrawn."""
    other = Arch.sample(rng)
    active = set(arch.active_blocks())
    ks = tuple(k if i in active else other.ks[i] for i, k in enumerate(arch.ks))
    e = tuple(w if i in active else other.e[i] for i, w in enumerate(arch.e))
    d = tuple(dd if u < arch.s else other.d[u] for u, dd in enumerate(arch.d))
    return Arch(ks=ks, e=e, d=d, s=arch.s, r=arch.r)


def test_equivalent_archs_encode_equally() -> None:
    """Choices of skipped blocks and units do not change the encoding or the features."""
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = Arch.sample(rng)
        b = _with_inactive_changed(a, rng)
        assert a == b
        assert np.array_equal(enc.encode(a), enc.encode(b))
        assert np.array_equal(enc.features([a]), enc.features([b]))


def test_encode_is_injective_on_canonical_archs() -> None:
    """Distinct canonical archs (by id) have distinct encodings; decode inverts encode."""
    rng = np.random.default_rng(1)
    archs = [Arch.sample(rng) for _ in range(400)] + [Arch.uniform(3, 2, 2, s) for s in (2, 3, 4)]
    codes = {enc.encode(a).tobytes() for a in archs}
    assert len(codes) == len({a.id for a in archs})
    for a in archs[:50]:
        back = enc.decode(enc.encode(a))
        assert back == a and back.to_json() == a.canonical().to_json()


def test_encoding_layout() -> None:
    """One bit per active block choice, one depth bit per run unit, one scale bit, one refinement bit."""
    arch = Arch.preset("S")  # K3 W2 D2 S2: 4 active blocks in 2 units
    x = enc.encode(arch)
    assert x.shape == (enc.ENCODING_SIZE,) and set(np.unique(x)) == {0.0, 1.0}
    assert x.sum() == 4 + 4 + 2 + 1 + 1
    names = [n for n, v in zip(enc.ONE_HOT_NAMES, x) if v]
    assert "k0=3" in names and "e5=2" in names and "d1=2" in names and "s=2" in names and "d2=2" not in names
    assert "r=2" in names and "r=0" not in names
    assert "r=0" in [n for n, v in zip(enc.ONE_HOT_NAMES, enc.encode(arch.with_refinement(0))) if v]


@pytest.mark.parametrize("bad", [np.zeros(enc.ENCODING_SIZE), np.full(enc.ENCODING_SIZE, 0.5), np.zeros(5)])
def test_decode_rejects_non_encodings(bad: np.ndarray) -> None:
    """Garbage vectors are a ValueError."""
    with pytest.raises(ValueError, match="encoding"):
        enc.decode(bad)


def test_decode_rejects_bits_of_skipped_blocks() -> None:
    """A bit set for a block the arch does not run is not an encoding."""
    x = enc.encode(Arch.preset("S")).copy()
    x[enc.ONE_HOT_NAMES.index("k15=7")] = 1.0
    with pytest.raises(ValueError, match="skipped"):
        enc.decode(x)


def test_genes_round_trip_and_canonical() -> None:
    """genes / arch_from_genes invert each other; canonical_genes is Arch.canonical; the fast path is a plain Arch."""
    rng = np.random.default_rng(2)
    archs = [Arch.sample(rng) for _ in range(50)]
    g = enc.genes_batch(archs)
    canon = enc.canonical_genes(g)
    for a, row, crow in zip(archs, g, canon):
        assert enc.arch_from_genes(row).to_json() == a.to_json()
        fast = enc.arch_from_genes(crow, validate=False)
        assert dataclasses.asdict(fast) == dataclasses.asdict(a.canonical())
        assert fast == a and hash(fast) == hash(a) and fast.id == a.id
    with pytest.raises(ValueError, match="gene"):
        enc.arch_from_genes(np.full(enc.NUM_GENES, 9))
    assert enc.random_genes(5, np.random.default_rng(0)).shape == (5, enc.NUM_GENES)


def test_active_mask_matches_arch() -> None:
    """The vectorised active-block mask is Arch.active_blocks."""
    rng = np.random.default_rng(3)
    archs = [Arch.sample(rng) for _ in range(40)]
    mask = enc.active_mask(enc.genes_batch(archs))
    for a, m in zip(archs, mask):
        assert np.flatnonzero(m).tolist() == a.active_blocks()


def test_params_are_exact() -> None:
    """Analytic parameters equal the extracted sub-network's (presets and random archs)."""
    rng = np.random.default_rng(4)
    for arch in [Arch.preset("L"), Arch.preset("S"), *(Arch.sample(rng) for _ in range(4))]:
        assert enc.arch_params(arch) == EASNetSubnet(arch).num_params()
    arch = Arch.sample(rng)
    assert enc.arch_params(arch) == EASNet().extract(arch, recalibrate=None).num_params()


@pytest.mark.slow
def test_flops_are_exact() -> None:
    """Analytic FLOPs equal count_flops at a resolution that needs padding (head measured at 48x48)."""
    rng = np.random.default_rng(5)
    a = Arch.sample(rng)
    arch = Arch(ks=a.ks, e=a.e, d=(4, 3, 2, 4), s=4)
    assert enc.arch_flops(arch, (100, 150)) == count_flops(EASNetSubnet(arch), (100, 150))


@pytest.mark.parametrize("s", SCALE_CHOICES)
@pytest.mark.parametrize("r", REFINE_CHOICES)
def test_the_stored_head_costs_are_the_counted_ones(s: int, r: int) -> None:
    assert enc.HEAD_FLOPS_PER_CELL[(s, r)] == enc.measure_head_flops_per_cell(s, r)
    assert enc.HEAD_PARAMS[(s, r)] == enc.measure_head_params(s, r)


def test_feature_flops_scale_with_blocks() -> None:
    """Derived features: per-unit FLOPs add up, wider and larger kernels cost more, skipped blocks cost nothing."""
    small, big = Arch.uniform(3, 2, 2, 4), Arch.uniform(7, 8, 4, 4)
    f_small, f_big = enc.derived_features(small), enc.derived_features(big)
    names = list(enc.DERIVED_NAMES)
    for f in (f_small, f_big):
        total = f[names.index("feature_gflops")]
        units = f[[names.index(f"unit{u}_gflops") for u in range(4)]]
        assert total == pytest.approx(units.sum())
    assert (f_big > f_small).all()
    assert f_small[names.index("active_blocks")] == 8 and f_big[names.index("active_blocks")] == 16
    s2 = enc.derived_features(Arch.uniform(3, 2, 2, 2))
    assert s2[names.index("unit2_gflops")] == 0 and s2[names.index("unit3_gflops")] == 0
    assert enc.features([small, big]).shape == (2, len(enc.FEATURE_NAMES))


def test_resolution_checks() -> None:
    """Too small or malformed resolutions are rejected."""
    with pytest.raises(ValueError, match="at least"):
        enc.arch_flops(Arch.preset("S"), (20, 40))
    with pytest.raises(ValueError, match="resolution"):
        enc.arch_flops(Arch.preset("S"), "96x96")  # type: ignore[arg-type]
