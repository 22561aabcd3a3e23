"""A camera's choices on one device: the tables of a family (device, backend, precision) it can run at.

The resolution a user asks for is the camera's: that of the pair they have and of the disparity they get back.
The run resolution is the search's choice among the family's tables at or below it (the deployed network
resizes inside its graph; ``easnet_search.latency.resize`` prices that). ``TableCatalog.resolve_family`` is the
one way from a device name and a camera resolution to a ``TableFamily``:

- a table name (or file) fixes the run resolution to that table's; the camera defaults to it;
- a family, or a device (``cpu``, ``cuda``), offers every table of the family at or below the camera, which
  defaults to 540x960 (a family with no table at 540x960: its largest table's resolution); among several
  families of a device, a float one wins, then the one measured under this machine's key (else the closest key), then the one reaching the largest run
  resolution, then a validated one, then the fastest there, then the name.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from easnet_search.latency import machine
from easnet_search.latency.entry import (
    DEFAULT_RESOLUTION,
    ResolutionNotProfiled,
    Table,
    TableEntry,
    is_quantized,
    is_validated,
)
from easnet_search.latency.resize import ResizeNotMeasured
from easnet_search.stereo import format_resolution, parse_resolution


@dataclass(frozen=True)
class TableFamily:
    """The tables a camera resolution can run at on one device, smallest run resolution first."""

    name: str
    camera: tuple[int, int]
    entries: tuple[TableEntry, ...]

    @property
    def top(self) -> TableEntry:
        """The table at the largest run resolution."""
        return self.entries[-1]

    def mapped(self, change: Callable[[Table], Table]) -> TableFamily:
        """This family with ``change(table)`` in place of each table (e.g. scaled to this machine's level)."""
        entries = tuple(TableEntry.of(change(e.table), e.source, e.path) for e in self.entries)
        return replace(self, entries=entries)

    def resize_ms(self, entry: TableEntry) -> float:
        """What running at ``entry``'s resolution adds for this camera (ms)."""
        return run_cost(entry.table, self.camera)

    def fastest_ms(self) -> float:
        """The lowest predicted latency over every run resolution, resizes included."""
        return min(e.fastest_ms + self.resize_ms(e) for e in self.entries)

    def describe(self) -> dict:
        """``{"family", "camera", "runs": [{"table", "run_resolution", "resize_ms", "fastest_ms"}]}``."""
        return {
            "family": self.name,
            "camera": format_resolution(self.camera),
            "runs": [
                {
                    "table": e.name,
                    "run_resolution": format_resolution(e.resolution),
                    "resize_ms": self.resize_ms(e),
                    "fastest_ms": e.fastest_ms + self.resize_ms(e),
                }
                for e in self.entries
            ],
        }


def fits(run: Sequence[int], camera: Sequence[int]) -> bool:
    """Whether a network run at ``run`` can serve a ``camera`` pair (it only resizes down)."""
    return int(run[0]) <= int(camera[0]) and int(run[1]) <= int(camera[1])


def run_cost(table: Table, camera: Sequence[int]) -> float:
    """What a ``camera`` pair adds to ``table``'s predictions (ms): 0 at its own resolution, else its measured
    resize cost; ``ResizeNotMeasured`` for a table that has none."""
    if tuple(int(v) for v in table.resolution) == (int(camera[0]), int(camera[1])):
        return 0.0
    return float(table.resize_ms((int(camera[0]), int(camera[1]))))


def usable(entry: TableEntry, camera: tuple[int, int]) -> bool:
    """Whether ``entry``'s table can answer for ``camera``: at or below it, with its resize cost known."""
    if not fits(entry.resolution, camera):
        return False
    try:
        run_cost(entry.table, camera)
    except ResizeNotMeasured:
        return False
    return True


def default_camera(entries: Sequence[TableEntry]) -> tuple[int, int]:
    """540x960 when the family has a table there, else its largest table's resolution."""
    sizes = {e.resolution for e in entries}
    if DEFAULT_RESOLUTION in sizes:
        return DEFAULT_RESOLUTION
    return max(sizes, key=lambda r: (r[0] * r[1], r))


def single(device: str, entry: TableEntry, camera: tuple[int, int] | None) -> TableFamily:
    """The family of one named table: its run resolution fixed; ``camera`` defaults to it."""
    cam = entry.resolution if camera is None else camera
    if not usable(entry, cam):
        raise ResolutionNotProfiled(device, _why_not(device, [entry], cam))
    return TableFamily(entry.name, cam, (entry,))


def pick_family(device: str, candidates: Sequence[TableEntry], camera: tuple[int, int] | None) -> TableFamily:
    """The family of ``candidates`` (tables a device name can mean) that serves ``camera`` best."""
    groups: dict[str, list[TableEntry]] = {}
    for e in candidates:
        groups.setdefault(e.family, []).append(e)
    options = []
    for name, group in sorted(groups.items()):
        cam = default_camera(group) if camera is None else camera
        runs = sorted((e for e in group if usable(e, cam)), key=lambda e: (e.resolution[0] * e.resolution[1], e.name))
        if runs:
            options.append(TableFamily(name, cam, tuple(_best_per_resolution(runs))))
    if not options:
        cam = camera if camera is not None else DEFAULT_RESOLUTION
        raise ResolutionNotProfiled(device, _why_not(device, list(candidates), cam))
    return min(options, key=_family_rank)


def _best_per_resolution(runs: list[TableEntry]) -> list[TableEntry]:
    """One table per run resolution (a family holds one; duplicates by name: the fastest)."""
    best: dict[tuple[int, int], TableEntry] = {}
    for e in runs:
        if e.resolution not in best or (round(e.fastest_ms, 3), e.name) < (
            round(best[e.resolution].fastest_ms, 3),
            best[e.resolution].name,
        ):
            best[e.resolution] = e
    return [best[r] for r in sorted(best, key=lambda r: (r[0] * r[1], r))]


def _family_rank(family: TableFamily) -> tuple:
    top = family.top
    h, w = top.resolution
    return (
        is_quantized(top.table),  # as the catalog's default: INT8 only when named
        machine.key_distance(top.table.meta),  # this machine's key, else the closest
        -(h * w),
        not is_validated(top.table),
        round(top.fastest_ms, 3),
        family.name,
    )


def _why_not(device: str, entries: Sequence[TableEntry], camera: tuple[int, int]) -> str:
    """Why no table of ``entries`` serves ``camera``, naming what would."""
    cam = format_resolution(camera)
    smaller = [e for e in entries if fits(e.resolution, camera)]
    offered = ", ".join(f"{e.name} ({format_resolution(e.resolution)})" for e in entries)
    if not smaller:
        least = min(entries, key=lambda e: e.resolution[0] * e.resolution[1])
        return (
            f"camera resolution {cam} is below every run resolution of {device!r} (available: {offered}); a "
            f"camera of at least {format_resolution(least.resolution)} is accepted, or profile the device at {cam} "
            "with `easnet profile`"
        )
    names = ", ".join(e.name for e in smaller)
    return (
        f"no table of {device!r} can serve a {cam} camera: {names} run below it but have no resize cost measured "
        f"(`easnet profile-resize --device NAME --camera {cam}` measures one), and none is profiled at {cam} "
        f"(available: {offered})"
    )


def camera_offers(entries: Sequence[TableEntry]) -> list[dict[str, Any]]:
    """Per family and camera resolution (its tables' own, 540x960 and those with measured resize figures): the
    run resolutions that serve it and the lowest budget answered there (``--list-devices``, ``GET /devices``)."""
    groups: dict[str, list[TableEntry]] = {}
    for e in entries:
        groups.setdefault(e.family, []).append(e)
    offers = []
    for name, group in sorted(groups.items()):
        cameras = {e.resolution for e in group} | {DEFAULT_RESOLUTION}
        for e in group:
            measured = getattr(getattr(e.table, "resize", None), "measured", None) or {}
            cameras |= {parse_resolution(k) for k in measured}
        for cam in sorted(cameras, key=lambda r: (r[0] * r[1], r)):
            runs = [e for e in group if usable(e, cam)]
            if runs:
                family = TableFamily(name, cam, tuple(_best_per_resolution(runs)))
                offers.append({**family.describe(), "fastest_ms": family.fastest_ms()})
    return offers
