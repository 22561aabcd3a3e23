"""The cost of running a sub-network below the camera's resolution: resizing the pair down and the disparity up.

A table's entries hold the latency of sub-networks at its own (run) resolution. A deployed network that takes a
camera's larger pair (``EASNetSubnet.run_resolution``) also resizes both images down and the disparity back up,
inside its graph; that cost depends on the camera's resolution and the backend, so each table stores it as
measured on its own backend (``easnet profile-resize``), per camera resolution, with an end-to-end validation of
whole camera-size graphs against ``table.predict(arch) + resize``.

A camera resolution that was not measured is estimated from the measured ones in proportion to its pixel count
(the resizes read the camera's pixels and write the disparity's, so their cost is close to linear in them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from easnet_search.stereo import format_resolution, parse_resolution


class ResizeNotMeasured(ValueError):
    """A table has no resize cost measured, so it answers only for cameras of its own resolution."""


@dataclass(frozen=True)
class ResizeCost:
    """Measured resize milliseconds of one table per camera resolution, and their end-to-end validation."""

    #: camera ``"HxW"`` -> median milliseconds of the resizes (the pair down to the run resolution, the disparity up)
    measured: Mapping[str, float] = field(default_factory=dict)
    #: whole camera-size graphs measured against ``predict + resize``: n, within_10pct, mape, camera, samples
    validation: Mapping[str, Any] | None = None
    #: where and how the figures were measured (device model, backend, dtype, date)
    source: Mapping[str, Any] | None = None

    def __bool__(self) -> bool:
        return bool(self.measured)

    def ms(self, camera: Sequence[int], run: Sequence[int]) -> float:
        """Milliseconds added by running at ``run`` for a ``camera`` pair: 0 at the run resolution itself, the
        measured figure, or an estimate in proportion to the camera's pixels; ``ResizeNotMeasured`` without data."""
        cam = (int(camera[0]), int(camera[1]))
        if cam == (int(run[0]), int(run[1])):
            return 0.0
        key = format_resolution(cam)
        if key in self.measured:
            return float(self.measured[key])
        if not self.measured:
            raise ResizeNotMeasured(
                f"no resize cost is measured for running at {format_resolution(run)} with a {key} camera "
                "(`easnet profile-resize` measures it)"
            )
        # least squares through the origin: ms ~ k * camera pixels
        points = [(_pixels(parse_resolution(k)), float(v)) for k, v in self.measured.items()]
        k = sum(p * v for p, v in points) / sum(p * p for p, _ in points)
        return k * _pixels(cam)

    def with_measured(
        self,
        measured: Mapping[str, float],
        validation: Mapping[str, Any] | None,
        source: Mapping[str, Any] | None = None,
    ) -> ResizeCost:
        """These costs with ``measured`` added (replacing cameras measured again), the new validation and source."""
        merged = {**self.measured, **{k: float(v) for k, v in measured.items()}}
        return ResizeCost(merged, validation, source if source is not None else self.source)

    def to_json(self) -> dict[str, Any]:
        """``{"measured": {"HxW": ms}, "validation": ..., "source": ...}``."""
        return {"measured": dict(sorted(self.measured.items())), "validation": self.validation, "source": self.source}

    @classmethod
    def from_json(cls, data: Any, source: str) -> ResizeCost:
        """Parsed and checked; ``ValueError`` naming ``source`` and the problem."""
        if data is None:
            return cls()
        if not isinstance(data, dict) or not isinstance(data.get("measured", {}), dict):
            raise ValueError(f"{source}: resize must be an object with a 'measured' object of 'HxW': ms")
        measured: dict[str, float] = {}
        for key, value in data.get("measured", {}).items():
            try:
                res = parse_resolution(key)
            except ValueError as exc:
                raise ValueError(f"{source}: resize.measured: {exc}") from None
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < 1e7:
                raise ValueError(f"{source}: resize.measured[{key!r}] must be milliseconds >= 0, got {value!r}")
            measured[format_resolution(res)] = float(value)
        validation, where = data.get("validation"), data.get("source")
        for name, value in (("validation", validation), ("source", where)):
            if value is not None and not isinstance(value, dict):
                raise ValueError(f"{source}: resize.{name} must be an object or null")
        return cls(measured, validation, where)


def _pixels(resolution: Sequence[int]) -> int:
    return int(resolution[0]) * int(resolution[1])
