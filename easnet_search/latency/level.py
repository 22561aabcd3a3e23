"""This machine's level now: two real sub-networks timed end to end through a table's own backend, against the
table's predictions, and the table's predictions scaled by it (``easnet-search --adjust-to-machine``).

On a VM the level of every sub-network moves together: load, page reclaim and slow spells slow all of them by
about the same factor, while the table's ratios between sub-networks hold better (BENCHMARKS.md, "The level
check": within one measurement the 8 sub-networks' measured/predicted stay within 5-15 % of one another, while
their common factor moved from 0.85 to 3.7 between runs). A micro-benchmark of four operations (``fingerprint``)
did not follow that factor; two whole sub-networks through the same backend do, in 4-40 s. A calibration refits
slope and intercept on seven sub-networks and is kept in the file; a level is one factor, for one search, and is
not written anywhere.
"""

from __future__ import annotations

import datetime as dt
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from easnet_search.arch import Arch
from easnet_search.latency.backends import Backend, table_backend
from easnet_search.latency.timing import time_archs

if TYPE_CHECKING:
    from easnet_search.latency.table import LatencyTable
    from easnet_search.supernet import EASNet

#: the level is the geometric mean of measured / predicted over these (a mid-size and the smallest preset)
LEVEL_PRESETS = ("M", "S")
#: timed rounds of a level check (after ``calibrate.WARMUP_ROUNDS`` untimed ones)
LEVEL_REPETITIONS = 5
#: bounds on a level a table may be scaled by: outside them the measurement itself is suspect
LEVEL_RANGE = (0.05, 20.0)


def level_archs() -> list[Arch]:
    """The sub-networks a level check times: EASNet-M and EASNet-S."""
    return [Arch.preset(n) for n in LEVEL_PRESETS]


@dataclass(frozen=True)
class LevelCheck:
    """How fast this machine runs a table's sub-networks now, against the table's predictions."""

    table: str
    ratio: float  #: geometric mean of measured / predicted (> 1: slower than predicted)
    archs: tuple[Arch, ...]
    measured_ms: tuple[float, ...]
    predicted_ms: tuple[float, ...]
    seconds: float  #: how long the check took, warm-ups and network preparation included
    measured_at: str

    def apply(self, table: LatencyTable) -> LatencyTable:
        """``table`` with every prediction multiplied by ``ratio`` (see ``LatencyTable.scaled``)."""
        return table.scaled(self.ratio, level=self.to_json())

    def message(self) -> str:
        """One line for a user."""
        pct = 100 * (self.ratio - 1.0)
        timed = ", ".join(
            f"{_name(a)} {m:.1f} ms (predicted {p:.1f})"
            for a, m, p in zip(self.archs, self.measured_ms, self.predicted_ms)
        )
        return (
            f"this machine runs {abs(pct):.0f} % {'slower' if pct > 0 else 'faster'} than {self.table} predicts "
            f"now ({timed}; {self.seconds:.1f} s)"
        )

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "ratio": self.ratio,
            "archs": [a.to_json() for a in self.archs],
            "measured_ms": list(self.measured_ms),
            "predicted_ms": list(self.predicted_ms),
            "seconds": self.seconds,
            "measured_at": self.measured_at,
        }


def _name(arch: Arch) -> str:
    for name in ("L", "M", "S"):
        if Arch.preset(name).id == arch.id:
            return f"EASNet-{name}"
    return arch.summary()


def measure_level(
    table: LatencyTable,
    net: EASNet | None = None,
    backend: Backend | None = None,
    archs: Sequence[Arch] | None = None,
    repetitions: int = LEVEL_REPETITIONS,
    clock: Callable[[], float] = time.perf_counter,
) -> LevelCheck:
    """Time ``archs`` (default ``level_archs``) end to end on ``backend`` (default: the table's backend, device and
    dtype) in interleaved rounds, and return their measured / predicted as one factor (a few seconds at 270x480).

    The check measures the table's base predictions: a table already scaled by a level is measured as it was.
    """
    if repetitions < 1:
        raise ValueError(f"repetitions must be >= 1, got {repetitions}")
    started = clock()
    base = table.unscaled()
    if net is None:
        from easnet_search.supernet import EASNet

        net = EASNet.from_pretrained()
    meta = base.meta
    backend = backend if backend is not None else table_backend(meta)
    archs = list(archs) if archs is not None else level_archs()
    if not archs:
        raise ValueError("measure_level needs at least one sub-network to time")
    measured = time_archs(net, backend, archs, base.resolution, repetitions, clock)
    predicted = [base.predict(a) for a in archs]
    ratio = math.exp(sum(math.log(m / p) for m, p in zip(measured, predicted)) / len(archs))
    lo, hi = LEVEL_RANGE
    if not lo <= ratio <= hi:
        raise ValueError(
            f"{table.name}: this machine measured {ratio:.3g}x the table's predictions, outside {lo}-{hi}x: "
            "the table is not for this machine or backend; profile one with `easnet profile`"
        )
    return LevelCheck(
        table.name,
        ratio,
        tuple(archs),
        tuple(measured),
        tuple(predicted),
        clock() - started,
        dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    )
