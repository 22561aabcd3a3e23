"""Fixed-length numeric encodings of ``Arch`` for the accuracy predictor, and exact analytic cost counts.

Three views of a sub-network are used by the search:

- *genes*: 38 choice indices (16 kernel, 16 expand, 4 depth, 1 scale, 1 refinement depth), what evolution mutates;
- ``encode``: one-hot per block choice for the blocks the sub-network runs (skipped blocks are all zero), one-hot
  depth per unit it runs (zero for units beyond S), one-hot scale count and one-hot refinement depth, so
  canonical-equivalent archs encode equally and distinct canonical archs differently;
- ``derived_features``: parameters and FLOPs of the feature pyramid, computed analytically per block.

``arch_params`` and ``arch_flops`` give the exact counts of the whole sub-network (what ``EASNetSubnet.num_params``
and ``easnet_search.flops.count_flops`` report) in microseconds: the feature pyramid analytically, the head
(aggregation, refinement, correlation) as a per-(S, R) constant measured once with ``count_flops``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import numpy as np

from easnet_search.arch import (
    BLOCKS_PER_UNIT,
    DEPTH_CHOICES,
    EXPAND_CHOICES,
    KERNEL_CHOICES,
    NUM_BLOCKS,
    NUM_UNITS,
    REFINE_CHOICES,
    SCALE_CHOICES,
    Arch,
)
from easnet_search.layers.mbconv import middle_channels, se_channels
from easnet_search.modules.features import UNIT_STRIDES, block_io
from easnet_search.search.head_costs import HEAD_FLOPS_PER_CELL, HEAD_PARAMS
from easnet_search.stereo import PAD_MULTIPLE, check_resolution, padded_size

#: number of choices of each of the 38 genes: 16 kernels, 16 expand ratios, 4 depths, 1 scale count, 1 refinement
GENE_SIZES: np.ndarray = np.array(
    [len(KERNEL_CHOICES)] * NUM_BLOCKS
    + [len(EXPAND_CHOICES)] * NUM_BLOCKS
    + [len(DEPTH_CHOICES)] * NUM_UNITS
    + [len(SCALE_CHOICES), len(REFINE_CHOICES)],
    dtype=np.int64,
)
NUM_GENES = int(GENE_SIZES.size)
_K0, _E0, _D0, _S0 = 0, NUM_BLOCKS, 2 * NUM_BLOCKS, 2 * NUM_BLOCKS + NUM_UNITS
_R0 = _S0 + 1
_KERNELS = np.array(KERNEL_CHOICES)
_EXPANDS = np.array(EXPAND_CHOICES)
_DEPTHS = np.array(DEPTH_CHOICES)
_SCALES = np.array(SCALE_CHOICES)
#: position of every block inside its unit, and its unit
_BLOCK_POS = np.arange(NUM_BLOCKS) % BLOCKS_PER_UNIT
_BLOCK_UNIT = np.arange(NUM_BLOCKS) // BLOCKS_PER_UNIT

#: the resolution the derived FLOPs features refer to: that of the synthetic validation set the accuracy
#: dataset is scored on (``easnet_search.evaluate.VALIDATION_SIZE``)
REFERENCE_RESOLUTION: tuple[int, int] = (288, 576)
#: bump when the meaning or order of the features changes (saved predictors check it); 2: refinement depth r
FEATURE_VERSION = 2

ONE_HOT_NAMES: tuple[str, ...] = (
    tuple(f"k{i}={k}" for i in range(NUM_BLOCKS) for k in KERNEL_CHOICES)
    + tuple(f"e{i}={e}" for i in range(NUM_BLOCKS) for e in EXPAND_CHOICES)
    + tuple(f"d{u}={d}" for u in range(NUM_UNITS) for d in DEPTH_CHOICES)
    + tuple(f"s={s}" for s in SCALE_CHOICES)
    + tuple(f"r={r}" for r in REFINE_CHOICES)
)
DERIVED_NAMES: tuple[str, ...] = (
    "active_blocks",
    "feature_mparams",
    "feature_gflops",
    *(f"unit{u}_gflops" for u in range(NUM_UNITS)),
)
#: the predictor's input columns: ``encode`` then ``derived_features``
FEATURE_NAMES: tuple[str, ...] = ONE_HOT_NAMES + DERIVED_NAMES
ENCODING_SIZE = len(ONE_HOT_NAMES)


# genes --------------------------------------------------------------------------------------------
def genes(arch: Arch) -> np.ndarray:
    """The 38 choice indices of ``arch`` (not canonicalised)."""
    if not isinstance(arch, Arch):
        raise ValueError(f"expected an Arch, got {type(arch).__name__}")
    out = np.empty(NUM_GENES, dtype=np.int64)
    out[_K0:_E0] = [KERNEL_CHOICES.index(k) for k in arch.ks]
    out[_E0:_D0] = [EXPAND_CHOICES.index(e) for e in arch.e]
    out[_D0:_S0] = [DEPTH_CHOICES.index(d) for d in arch.d]
    out[_S0] = SCALE_CHOICES.index(arch.s)
    out[_R0] = REFINE_CHOICES.index(arch.r)
    return out


def genes_batch(archs: Sequence[Arch]) -> np.ndarray:
    """``[N, 38]`` choice indices of ``archs``."""
    if len(archs) == 0:
        return np.zeros((0, NUM_GENES), dtype=np.int64)
    return np.stack([genes(a) for a in archs])


def _check_genes(g: np.ndarray) -> np.ndarray:
    g = np.asarray(g)
    if g.ndim != 2 or g.shape[1] != NUM_GENES or not np.issubdtype(g.dtype, np.integer):
        raise ValueError(f"genes must be an integer array [N, {NUM_GENES}], got {g.dtype} {list(g.shape)}")
    if g.size and ((g < 0).any() or (g >= GENE_SIZES).any()):
        raise ValueError(f"gene values must lie in [0, {GENE_SIZES.tolist()}) per column")
    return g


def _active(g: np.ndarray) -> np.ndarray:
    depth = _DEPTHS[g[:, _D0:_S0]]  # [N, 4]
    scales = _SCALES[g[:, _S0]]  # [N]
    return (_BLOCK_UNIT[None, :] < scales[:, None]) & (_BLOCK_POS[None, :] < depth[:, _BLOCK_UNIT])


def _units_on(g: np.ndarray) -> np.ndarray:
    return np.arange(NUM_UNITS)[None, :] < _SCALES[g[:, _S0]][:, None]


def _canonical(g: np.ndarray) -> np.ndarray:
    out = g.copy()
    active = _active(g)
    out[:, _K0:_E0][~active] = 0
    out[:, _E0:_D0][~active] = 0
    out[:, _D0:_S0][~_units_on(g)] = 0
    return out


def active_mask(g: np.ndarray) -> np.ndarray:
    """``[N, 16]`` bool: which blocks each gene row runs (unit < S and position < depth of the unit)."""
    return _active(_check_genes(g))


def canonical_genes(g: np.ndarray) -> np.ndarray:
    """Gene rows with the choices of skipped blocks and units fixed to index 0, as ``Arch.canonical`` does."""
    return _canonical(_check_genes(g))


_ARCH_FIELDS = tuple(f.name for f in dataclasses.fields(Arch))


def _arch_unchecked(row: Sequence[int]) -> Arch:
    """The ``Arch`` of a gene row known to be valid, without re-validating its 38 values (search hot path)."""
    ks = tuple(KERNEL_CHOICES[i] for i in row[_K0:_E0])
    e = tuple(EXPAND_CHOICES[i] for i in row[_E0:_D0])
    d = tuple(DEPTH_CHOICES[i] for i in row[_D0:_S0])
    s = SCALE_CHOICES[row[_S0]]
    r = REFINE_CHOICES[row[_R0]]
    if _ARCH_FIELDS != ("ks", "e", "d", "s", "r"):  # Arch grew a field: take the validating constructor
        return Arch(ks=ks, e=e, d=d, s=s, r=r)
    arch = object.__new__(Arch)
    for name, value in zip(_ARCH_FIELDS, (ks, e, d, s, r)):
        object.__setattr__(arch, name, value)
    return arch


def arch_from_genes(row: np.ndarray, validate: bool = True) -> Arch:
    """The ``Arch`` of one gene row; ``validate=False`` skips the range check for rows made by this module."""
    row = np.asarray(row).reshape(-1)
    if validate:
        _check_genes(row[None, :])
    return _arch_unchecked(row.tolist())


def random_genes(n: int, rng: np.random.Generator) -> np.ndarray:
    """``[n, 38]`` uniformly random gene rows (the distribution of ``Arch.sample``) drawn with ``rng``."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"random_genes needs a numpy.random.Generator, got {type(rng).__name__}")
    return rng.integers(0, GENE_SIZES, size=(n, NUM_GENES))


# one-hot encoding ---------------------------------------------------------------------------------
def encode_genes(g: np.ndarray) -> np.ndarray:
    """``[N, ENCODING_SIZE]`` float one-hot encodings of gene rows (see the module docstring)."""
    g = _canonical(_check_genes(g))
    n = g.shape[0]
    active = _active(g)
    nk, ne, nd, ns = len(KERNEL_CHOICES), len(EXPAND_CHOICES), len(DEPTH_CHOICES), len(SCALE_CHOICES)
    k_hot = np.zeros((n, NUM_BLOCKS, nk))
    e_hot = np.zeros((n, NUM_BLOCKS, ne))
    rows, blocks = np.nonzero(active)
    k_hot[rows, blocks, g[rows, _K0 + blocks]] = 1.0
    e_hot[rows, blocks, g[rows, _E0 + blocks]] = 1.0
    d_hot = np.zeros((n, NUM_UNITS, nd))
    rows, units = np.nonzero(_units_on(g))
    d_hot[rows, units, g[rows, _D0 + units]] = 1.0
    s_hot = np.zeros((n, ns))
    s_hot[np.arange(n), g[:, _S0]] = 1.0
    r_hot = np.zeros((n, len(REFINE_CHOICES)))
    r_hot[np.arange(n), g[:, _R0]] = 1.0
    parts = [k_hot.reshape(n, -1), e_hot.reshape(n, -1), d_hot.reshape(n, -1), s_hot, r_hot]
    return np.concatenate(parts, axis=1)


def encode(arch: Arch) -> np.ndarray:
    """The one-hot encoding of ``arch`` (length ``ENCODING_SIZE``; equal for canonical-equivalent archs)."""
    return encode_genes(genes(arch)[None, :])[0]


def decode(x: np.ndarray) -> Arch:
    """The canonical ``Arch`` whose ``encode`` is ``x``; ``ValueError`` if ``x`` is not such an encoding."""
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.size != ENCODING_SIZE:
        raise ValueError(f"an arch encoding has {ENCODING_SIZE} entries, got {x.size}")
    if not np.isin(x, (0.0, 1.0)).all():
        raise ValueError("an arch encoding holds only 0 and 1")
    nk, ne, nd = len(KERNEL_CHOICES), len(EXPAND_CHOICES), len(DEPTH_CHOICES)
    k_hot = x[: NUM_BLOCKS * nk].reshape(NUM_BLOCKS, nk)
    e_hot = x[NUM_BLOCKS * nk : NUM_BLOCKS * (nk + ne)].reshape(NUM_BLOCKS, ne)
    d_hot = x[NUM_BLOCKS * (nk + ne) : NUM_BLOCKS * (nk + ne) + NUM_UNITS * nd].reshape(NUM_UNITS, nd)
    s_start = NUM_BLOCKS * (nk + ne) + NUM_UNITS * nd
    s_hot = x[s_start : s_start + len(SCALE_CHOICES)]
    r_hot = x[s_start + len(SCALE_CHOICES) :]
    if s_hot.sum() != 1 or r_hot.sum() != 1:
        raise ValueError("an arch encoding has exactly one scale-count bit and one refinement-depth bit set")
    row = np.zeros(NUM_GENES, dtype=np.int64)
    row[_S0] = int(np.argmax(s_hot))
    row[_R0] = int(np.argmax(r_hot))
    for u in range(NUM_UNITS):
        if d_hot[u].sum() > 1:
            raise ValueError(f"unit {u} has more than one depth bit set")
        row[_D0 + u] = int(np.argmax(d_hot[u]))
    for i in range(NUM_BLOCKS):
        if k_hot[i].sum() > 1 or e_hot[i].sum() > 1:
            raise ValueError(f"block {i} has more than one kernel or expand bit set")
        row[_K0 + i] = int(np.argmax(k_hot[i]))
        row[_E0 + i] = int(np.argmax(e_hot[i]))
    arch = arch_from_genes(row)
    if not np.array_equal(encode(arch), x):
        raise ValueError("not a valid arch encoding (bits set for skipped blocks or units, or missing bits)")
    return arch


# analytic costs -----------------------------------------------------------------------------------
def padded(resolution: tuple[int, int]) -> tuple[int, int]:
    """``resolution`` checked and padded up to a multiple of ``PAD_MULTIPLE``, as the network pads its input."""
    try:
        pair = tuple(int(v) for v in resolution)  # numpy ints and lists from JSON too
    except (TypeError, ValueError) as exc:
        raise ValueError(f"resolution must be (H, W) ints, got {resolution!r}") from exc
    return padded_size(check_resolution(pair))


def _unit_input_stride(unit: int, position: int) -> int:
    """Total stride of the input of block ``position`` of ``unit`` relative to the image."""
    strides = UNIT_STRIDES[:unit] if position == 0 else UNIT_STRIDES[: unit + 1]
    return int(np.prod(strides)) if strides else 1


@functools.cache
def block_params(unit: int, position: int, kernel: int, expand: int) -> int:
    """Parameters of one static block (convs, BN affine, SE with biases)."""
    cin, cout, _stride, se = block_io(unit, position)
    mid = middle_channels(cin, expand)
    n = cin * mid + 2 * mid  # 1x1 expand + BN
    n += mid * kernel * kernel + 2 * mid  # depthwise + BN
    if se:
        sem = se_channels(mid)
        n += mid * sem + sem + sem * mid + mid  # SE reduce and expand, with biases
    n += mid * cout + 2 * cout  # 1x1 project + BN
    return n


@functools.cache
def block_flops(unit: int, position: int, kernel: int, expand: int, resolution: tuple[int, int]) -> int:
    """FLOPs (2 x multiply-adds) of one block's convolutions at image ``resolution`` (padded to 48)."""
    h, w = padded(resolution)
    cin, cout, stride, se = block_io(unit, position)
    mid = middle_channels(cin, expand)
    s_in = _unit_input_stride(unit, position)
    in_px = (h // s_in) * (w // s_in)
    out_px = (h // (s_in * stride)) * (w // (s_in * stride))
    macs = in_px * cin * mid + out_px * mid * kernel * kernel + out_px * mid * cout
    if se:
        macs += 2 * mid * se_channels(mid)  # on the 1x1 pooled map
    return 2 * macs


@functools.lru_cache(maxsize=16)
def _block_tables(resolution: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``[16, nK, nE]`` parameter and FLOP tables of every block choice at ``resolution``."""
    params = np.zeros((NUM_BLOCKS, len(KERNEL_CHOICES), len(EXPAND_CHOICES)), dtype=np.int64)
    flops = np.zeros_like(params)
    for i in range(NUM_BLOCKS):
        u, p = divmod(i, BLOCKS_PER_UNIT)
        for a, k in enumerate(KERNEL_CHOICES):
            for b, e in enumerate(EXPAND_CHOICES):
                params[i, a, b] = block_params(u, p, k, e)
                flops[i, a, b] = block_flops(u, p, k, e, resolution)
    params.setflags(write=False)
    flops.setflags(write=False)
    return params, flops


def _per_block(g: np.ndarray, table: np.ndarray) -> np.ndarray:
    """``[N, 16]`` table entries of the blocks each (checked) row runs (0 for skipped blocks)."""
    vals = table[np.arange(NUM_BLOCKS)[None, :], g[:, _K0:_E0], g[:, _E0:_D0]]
    return np.where(_active(g), vals, 0)


def feature_params_genes(g: np.ndarray) -> np.ndarray:
    """``[N]`` int parameters of the feature pyramid of each gene row."""
    return _per_block(_check_genes(g), _block_tables(REFERENCE_RESOLUTION)[0]).sum(axis=1)


def feature_flops_genes(g: np.ndarray, resolution: tuple[int, int]) -> np.ndarray:
    """``[N]`` int FLOPs of the feature pyramid of each gene row at ``resolution`` (one image)."""
    return _per_block(_check_genes(g), _block_tables(padded(resolution))[1]).sum(axis=1)


def derived_features_genes(g: np.ndarray) -> np.ndarray:
    """``[N, len(DERIVED_NAMES)]`` cheap cost features (active blocks, feature Mparams, GFLOPs total and per unit)."""
    g = _check_genes(g)
    params_t, flops_t = _block_tables(REFERENCE_RESOLUTION)
    per_block_flops = _per_block(g, flops_t).astype(float) / 1e9
    per_unit = per_block_flops.reshape(-1, NUM_UNITS, BLOCKS_PER_UNIT).sum(axis=2)
    return np.column_stack(
        [
            _active(g).sum(axis=1).astype(float),
            _per_block(g, params_t).sum(axis=1) / 1e6,
            per_block_flops.sum(axis=1),
            per_unit,
        ]
    )


def derived_features(arch: Arch) -> np.ndarray:
    """The ``DERIVED_NAMES`` features of ``arch`` (feature FLOPs at ``REFERENCE_RESOLUTION``)."""
    return derived_features_genes(genes(arch)[None, :])[0]


def features_genes(g: np.ndarray) -> np.ndarray:
    """``[N, len(FEATURE_NAMES)]`` predictor inputs of gene rows: ``encode`` then ``derived_features``."""
    return np.concatenate([encode_genes(g), derived_features_genes(g)], axis=1)


def features(archs: Sequence[Arch]) -> np.ndarray:
    """``[N, len(FEATURE_NAMES)]`` predictor inputs of ``archs``."""
    return features_genes(genes_batch(archs))


def _smallest(s: int, r: int) -> Arch:
    return Arch.uniform(min(KERNEL_CHOICES), min(EXPAND_CHOICES), min(DEPTH_CHOICES), s, r)


def measure_head_params(s: int, r: int) -> int:
    """Parameters outside the feature pyramid (aggregation, refinement) with ``s`` scales and ``r`` refinements,
    counted on the smallest such sub-network."""
    from easnet_search.subnet import EASNetSubnet

    arch = _smallest(s, r)
    return int(EASNetSubnet(arch).num_params()) - int(feature_params_genes(genes(arch)[None, :])[0])


#: the head is measured at the smallest input (one 48x48 cell): every head layer's output then scales exactly
#: with the number of 48x48 cells of the padded input (checked against count_flops in the tests)
_CELL = (PAD_MULTIPLE, PAD_MULTIPLE)


def measure_head_flops_per_cell(s: int, r: int) -> int:
    """FLOPs outside the feature pyramid per 48x48 cell of input, for ``s`` scales and ``r`` refinements, counted by
    ``count_flops`` on the smallest such sub-network."""
    from easnet_search.flops import count_flops
    from easnet_search.subnet import EASNetSubnet

    arch = _smallest(s, r)
    total = int(count_flops(EASNetSubnet(arch), _CELL))
    return total - 2 * int(feature_flops_genes(genes(arch)[None, :], _CELL)[0])


def _head_flops_per_cell(s: int, r: int) -> int:
    return HEAD_FLOPS_PER_CELL[(s, r)]


def arch_params(arch: Arch) -> int:
    """Exact parameter count of the sub-network ``arch`` (equals ``EASNet().extract(arch).num_params()``)."""
    return int(feature_params_genes(genes(arch)[None, :])[0]) + HEAD_PARAMS[(arch.s, arch.r)]


def arch_flops(arch: Arch, resolution: tuple[int, int]) -> int:
    """Exact FLOPs of ``arch`` for one pair at ``resolution`` (equals ``count_flops(extract(arch), resolution)``)."""
    h, w = padded(resolution)
    cells = (h // PAD_MULTIPLE) * (w // PAD_MULTIPLE)
    # both views run the feature pyramid: count_flops traces left and right as one batch of 2
    features = 2 * int(feature_flops_genes(genes(arch)[None, :], (h, w))[0])
    return features + cells * _head_flops_per_cell(arch.s, arch.r)
