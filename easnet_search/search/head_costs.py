"""The costs of the part of a sub-network outside its feature pyramid (aggregation and refinement), stored per
scale count and refinement depth: counting them builds or traces a network (about 6 s of imports and tracing in a
fresh process, and ~0.1 s per (s, r) after), which a service's or a CLI's first searches would pay.
``tests/search/test_encoding.py`` keeps them equal to ``encoding.measure_head_params`` and
``encoding.measure_head_flops_per_cell``."""

from __future__ import annotations

#: ``measure_head_flops_per_cell(s, r)``: FLOPs per 48x48 cell of padded input
HEAD_FLOPS_PER_CELL: dict[tuple[int, int], int] = {
    (2, 0): 192811008, (2, 1): 321705984, (2, 2): 837285888,
    (3, 0): 225026560, (3, 1): 353921536, (3, 2): 869501440,
    (4, 0): 262704704, (4, 1): 391599680, (4, 2): 907179584,
}  # fmt: skip

#: ``measure_head_params(s, r)``: parameters
HEAD_PARAMS: dict[tuple[int, int], int] = {
    (2, 0): 540932, (2, 1): 653653, (2, 2): 766374,
    (3, 0): 886150, (3, 1): 998871, (3, 2): 1111592,
    (4, 0): 1451704, (4, 1): 1564425, (4, 2): 1677146,
}  # fmt: skip
