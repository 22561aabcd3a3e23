"""The search space: one frozen ``Arch`` type shared by every part of the project.

A sub-network of EASNet is chosen by a kernel size and an expand ratio per feature block
(16 blocks, 4 per unit), a depth per feature unit (4 units), a scale count and a refinement depth.
The JSON encoding is the once-for-all one plus ``r``: ``{"ks": [16], "e": [16], "d": [4], "s": int, "r": int}``.
``r`` (how many of the two refinement stages run) is 2 in the paper's network; a JSON object without ``"r"``
means 2, and ``to_json`` leaves it out for ``r = 2`` so that every such arch keeps its JSON form and ``id``.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

NUM_UNITS = 4
BLOCKS_PER_UNIT = 4
NUM_BLOCKS = NUM_UNITS * BLOCKS_PER_UNIT
KERNEL_CHOICES: tuple[int, ...] = (3, 5, 7)
EXPAND_CHOICES: tuple[int, ...] = (2, 4, 6, 8)
DEPTH_CHOICES: tuple[int, ...] = (2, 3, 4)
SCALE_CHOICES: tuple[int, ...] = (2, 3, 4)
#: refinement stages run: 0 = the 1/3-scale regression upsampled, 1 = the 1/2-resolution refinement upsampled,
#: 2 = both (the paper's network)
REFINE_CHOICES: tuple[int, ...] = (0, 1, 2)
FULL_REFINEMENT = 2

_PRESETS: dict[str, tuple[int, int, int, int]] = {
    # name: (K, W, D, S), uniform over all blocks, as in the paper's Table 1
    "L": (7, 8, 4, 4),
    "M": (7, 8, 2, 4),
    "S": (3, 2, 2, 2),
}

#: ten uniform (K, W, D, S) settings spanning the space (every value of each dimension appears), used to
#: measure how progressive shrinking serves the whole space (the paper's Figure 3 compares ten such)
UNIFORM_SETTINGS: tuple[tuple[int, int, int, int], ...] = (
    (3, 2, 2, 3),
    (3, 4, 3, 2),
    (3, 6, 4, 4),
    (5, 2, 4, 3),
    (5, 4, 2, 4),
    (5, 6, 3, 2),
    (5, 8, 4, 3),
    (7, 2, 3, 4),
    (7, 4, 4, 2),
    (7, 6, 2, 3),
)


def make_divisible(v: float, divisor: int = 8) -> int:
    """Round ``v`` to a multiple of ``divisor``, never more than 10 % below ``v``."""
    new_v = max(divisor, int(v + divisor / 2) // divisor * divisor)
    if new_v < 0.9 * v:
        new_v += divisor
    return new_v


def _check_list(name: str, value: Any, length: int, allowed: tuple[int, ...]) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ValueError(f"Arch field {name!r} must be a list of {length} ints from {list(allowed)}, got {value!r}")
    items = list(value)
    if len(items) != length:
        per = "block" if length == NUM_BLOCKS else "unit"
        raise ValueError(
            f"Arch field {name!r} must have {length} entries (one per {per}) from {list(allowed)}, got {len(items)}"
        )
    out = []
    for i, v in enumerate(items):
        out.append(_check_int(f"{name}[{i}]", v, allowed))
    return tuple(out)


def _check_int(name: str, value: Any, allowed: tuple[int, ...]) -> int:
    # bool is an int subclass; 7.0 is not an int choice either
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(
            f"Arch field {name!r} must be an int from {list(allowed)}, got {value!r} ({type(value).__name__})"
        )
    if int(value) not in allowed:
        raise ValueError(f"Arch field {name!r} = {value} is not allowed; allowed values: {list(allowed)}")
    return int(value)


@dataclass(frozen=True)
class Arch:
    """One EASNet sub-network: kernel size and expand ratio per block, depth per unit, scale count, refinement depth."""

    ks: tuple[int, ...]
    e: tuple[int, ...]
    d: tuple[int, ...]
    s: int
    r: int = FULL_REFINEMENT

    def __post_init__(self) -> None:
        object.__setattr__(self, "ks", _check_list("ks", self.ks, NUM_BLOCKS, KERNEL_CHOICES))
        object.__setattr__(self, "e", _check_list("e", self.e, NUM_BLOCKS, EXPAND_CHOICES))
        object.__setattr__(self, "d", _check_list("d", self.d, NUM_UNITS, DEPTH_CHOICES))
        object.__setattr__(self, "s", _check_int("s", self.s, SCALE_CHOICES))
        object.__setattr__(self, "r", _check_int("r", self.r, REFINE_CHOICES))

    # construction -------------------------------------------------------------------------
    @classmethod
    def uniform(cls, k: int, w: int, d: int, s: int, r: int = FULL_REFINEMENT) -> Arch:
        """The sub-network with the same kernel, expand ratio and depth everywhere."""
        return cls(ks=(k,) * NUM_BLOCKS, e=(w,) * NUM_BLOCKS, d=(d,) * NUM_UNITS, s=s, r=r)

    @classmethod
    def preset(cls, name: str) -> Arch:
        """The paper's EASNet-L, -M or -S."""
        key = name.upper() if isinstance(name, str) else name
        if key not in _PRESETS:
            raise ValueError(f"unknown preset {name!r}; known presets: {sorted(_PRESETS)}")
        return cls.uniform(*_PRESETS[key])

    @classmethod
    def largest(cls) -> Arch:
        """The full supernet (K=7, W=8, D=4, S=4, R=2)."""
        return cls.uniform(max(KERNEL_CHOICES), max(EXPAND_CHOICES), max(DEPTH_CHOICES), max(SCALE_CHOICES))

    @classmethod
    def from_json(cls, data: dict[str, Any] | str) -> Arch:
        """Parse the ``{"ks", "e", "d", "s"[, "r"]}`` encoding from a dict or a JSON string (no ``r``: 2)."""
        if isinstance(data, (str, bytes)):
            try:
                data = json.loads(data)
            except json.JSONDecodeError as exc:
                raise ValueError(f"Arch JSON is not valid JSON: {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"Arch JSON must be an object with keys ks, e, d, s (and r); got {type(data).__name__}")
        missing = [k for k in ("ks", "e", "d", "s") if k not in data]
        extra = sorted(set(data) - {"ks", "e", "d", "s", "r"})
        if missing or extra:
            raise ValueError(
                f"Arch JSON must have the keys ks, e, d, s and optionally r; missing {missing}, unexpected {extra}"
            )
        return cls(ks=data["ks"], e=data["e"], d=data["d"], s=data["s"], r=data.get("r", FULL_REFINEMENT))

    @classmethod
    def parse(cls, text: str) -> Arch:
        """A preset name (L/M/S), a JSON string, or a path to a JSON file: the arch object itself, or a record
        holding it under ``"arch"`` (the ``.json`` beside saved weights, a search answer)."""
        if text.upper() in _PRESETS:
            return cls.preset(text)
        stripped = text.strip()
        if stripped.startswith("{"):
            return cls.from_json(stripped)
        from pathlib import Path

        path = Path(text)
        if path.is_file():
            try:
                data = json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"arch file {text!r} is not valid JSON: {exc}") from exc
            if isinstance(data, dict) and isinstance(data.get("arch"), dict):
                # a record that holds an arch: the .json beside saved weights, a search answer (--json)
                data = data["arch"]
            return cls.from_json(data)
        raise ValueError(f"arch {text!r} is neither a preset ({sorted(_PRESETS)}), a JSON object nor a JSON file")

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Arch:
        """A uniformly random sub-network drawn with ``rng`` (``r`` too; the other fields draw as before it)."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"Arch.sample needs a numpy.random.Generator, got {type(rng).__name__}")
        ks = tuple(int(x) for x in rng.choice(KERNEL_CHOICES, NUM_BLOCKS))
        e = tuple(int(x) for x in rng.choice(EXPAND_CHOICES, NUM_BLOCKS))
        d = tuple(int(x) for x in rng.choice(DEPTH_CHOICES, NUM_UNITS))
        s = int(rng.choice(SCALE_CHOICES))
        return cls(ks=ks, e=e, d=d, s=s, r=int(rng.choice(REFINE_CHOICES)))

    def with_refinement(self, r: int) -> Arch:
        """The same sub-network running ``r`` refinement stages."""
        return Arch(ks=self.ks, e=self.e, d=self.d, s=self.s, r=r)

    # views ---------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The ``{"ks", "e", "d", "s"[, "r"]}`` encoding as plain lists and ints (``r`` only when it is not 2)."""
        out: dict[str, Any] = {"ks": list(self.ks), "e": list(self.e), "d": list(self.d), "s": self.s}
        if self.r != FULL_REFINEMENT:
            out["r"] = self.r
        return out

    def blocks(self) -> Iterator[tuple[int, int, int]]:
        """``(unit, position in unit, block index 0..15)`` of every feature block this sub-network runs, in order."""
        for u in range(self.s):
            for p in range(self.d[u]):
                yield u, p, u * BLOCKS_PER_UNIT + p

    def active_blocks(self) -> list[int]:
        """Indices (0..15) of the feature blocks this sub-network runs."""
        return [i for _, _, i in self.blocks()]

    def canonical(self) -> Arch:
        """The same sub-network with the choices of skipped blocks and units set to fixed values."""
        active = set(self.active_blocks())
        ks = tuple(k if i in active else min(KERNEL_CHOICES) for i, k in enumerate(self.ks))
        e = tuple(w if i in active else min(EXPAND_CHOICES) for i, w in enumerate(self.e))
        d = tuple(dd if u < self.s else min(DEPTH_CHOICES) for u, dd in enumerate(self.d))
        return Arch(ks=ks, e=e, d=d, s=self.s, r=self.r)

    @functools.cached_property
    def id(self) -> str:  # cached: an Arch is immutable, and searches and the service ask for it per candidate
        """A stable 16-hex-digit id of the canonical form (equal for equivalent archs)."""
        payload = json.dumps(self.canonical().to_json(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(payload.encode()).hexdigest()[:16]

    def summary(self) -> str:
        """A short human form such as ``K[7,5,...] W[...] D[4,2,3,4] S3`` over the active blocks (`` R1`` if r < 2)."""
        blocks = self.active_blocks()
        ks = ",".join(str(self.ks[i]) for i in blocks)
        e = ",".join(str(self.e[i]) for i in blocks)
        d = ",".join(str(x) for x in self.d[: self.s])
        refine = "" if self.r == FULL_REFINEMENT else f" R{self.r}"
        return f"K[{ks}] W[{e}] D[{d}] S{self.s}{refine}"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Arch):
            return NotImplemented
        return self.canonical().to_json() == other.canonical().to_json()

    def __hash__(self) -> int:
        return hash(self.id)
