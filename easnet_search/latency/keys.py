"""Names of the operations a latency table times, and which of them a sub-network runs.

A sub-network's latency is the sum of its operations: the feature blocks it runs (blocks after the first
of a unit share their shapes, so one entry serves positions 1-3), a cost volume and a regression per scale,
the aggregation for its scale count, and the refinement stages it runs (``arch.r`` of the two; the final
upsampling of an ``r < 2`` answer is a bilinear resize of one channel, left to the calibration's intercept).
"""

from __future__ import annotations

from easnet_search.arch import EXPAND_CHOICES, KERNEL_CHOICES, NUM_UNITS, SCALE_CHOICES, Arch

REFINE_KEYS: tuple[str, ...] = ("refine/half", "refine/full")


def block_key(unit: int, position: int, kernel: int, expand: int) -> str:
    """Entry of feature block ``position`` of ``unit`` with this kernel and expand ratio."""
    return f"block/u{unit}/{'first' if position == 0 else 'rest'}/k{kernel}/e{expand}"


def cost_key(scale: int) -> str:
    """Entry of the cost volume at scale index ``scale`` (0 = 1/3)."""
    return f"cost/s{scale}"


def regress_key(scale: int) -> str:
    """Entry of the soft-argmax regression at scale index ``scale``."""
    return f"regress/s{scale}"


def aggregation_key(num_scales: int) -> str:
    """Entry of the whole aggregation (six AA modules and heads) over ``num_scales`` scales."""
    return f"aggregation/S{num_scales}"


def arch_keys(arch: Arch) -> list[str]:
    """The entries ``arch`` runs, one per operation (repeated block shapes repeat their key)."""
    keys = [block_key(u, p, arch.ks[i], arch.e[i]) for u, p, i in arch.blocks()]
    keys += [cost_key(s) for s in range(arch.s)]
    keys += [regress_key(s) for s in range(arch.s)]
    keys.append(aggregation_key(arch.s))
    keys += refine_keys(arch.r)
    return keys


def refine_keys(r: int) -> tuple[str, ...]:
    """The entries of the first ``r`` refinement stages (1/2 resolution, then full)."""
    return REFINE_KEYS[:r]


def all_keys() -> list[str]:
    """Every entry a complete table holds (independent of the resolution)."""
    keys = [
        block_key(u, p, k, e) for u in range(NUM_UNITS) for p in (0, 1) for k in KERNEL_CHOICES for e in EXPAND_CHOICES
    ]
    keys += [cost_key(s) for s in range(NUM_UNITS)]
    keys += [regress_key(s) for s in range(NUM_UNITS)]
    keys += [aggregation_key(n) for n in SCALE_CHOICES]
    keys += REFINE_KEYS
    return keys
