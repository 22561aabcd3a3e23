"""Curved and slanted surfaces for the synthetic object world: quadric disparity patches with exact inverses.

A :class:`Quadric` is a disparity ``d(x, y) = c + gx u + gy v + a u^2 + b u v + e v^2`` with ``u = x - x0`` and
``v = y - y0`` in left-view pixels: a plane with any normal (``a = b = e = 0``), a dome, a cylinder or a saddle.
It offers what :func:`~easnet_search.data.synth_scene.render_scene` asks of a layer's surface (``at``,
``left_x``, ``range_over``), so the object world renders through the same exact z-buffers as the planar one:
the right view's column ``xr`` shows the surface point ``xl`` with ``xl - d(xl, y) = xr``, a quadratic in ``xl``
solved in closed form. :class:`Clipped` cuts a shape with a half-plane, for the faces of folded objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from easnet_search.data.synth_geometry import MIN_DISP, Shape

__all__ = ["MAX_SLOPE", "Clipped", "Quadric"]

#: the steepest ``dd/dx`` a surface may have: below 1 a surface never folds over itself in the right view
MAX_SLOPE = 0.8

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class Quadric:
    """Disparity ``c + gx u + gy v + a u^2 + b u v + e v^2`` with ``(u, v) = (x - x0, y - y0)``."""

    x0: float
    y0: float
    c: float
    gx: float = 0.0
    gy: float = 0.0
    a: float = 0.0
    b: float = 0.0
    e: float = 0.0

    @staticmethod
    def fit(
        d0: float,
        terms: tuple[float, float, float, float, float],
        box: Box,
        max_disp: float,
        max_slope: float = MAX_SLOPE,
    ) -> Quadric:
        """The patch through ``d0`` at the box centre with ``terms`` (gx, gy, a, b, e), all scaled by one factor
        so that ``d`` stays in ``[MIN_DISP, max_disp]`` and ``dd/dx <= max_slope`` over the box."""
        if not MIN_DISP <= d0 <= max_disp:
            raise ValueError(f"Quadric.fit: d0 {d0} outside [{MIN_DISP}, {max_disp}]")
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        shape = Quadric(cx, cy, 0.0, *terms)
        lo, hi = shape.range_over(box)
        slope = shape.slope_range(box)[1]
        s = 1.0
        if hi > 0:
            s = min(s, (max_disp - d0) / hi)
        if lo < 0:
            s = min(s, (d0 - MIN_DISP) / -lo)
        if slope > 0:
            s = min(s, max_slope / slope)
        s = max(s, 0.0) * (1.0 - 1e-6)  # float32 evaluation must not step past the bounds
        gx, gy, a, b, e = (float(t) * s for t in terms)
        return Quadric(cx, cy, float(d0), gx, gy, a, b, e)

    def at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The disparity at left-view points ``(x, y)`` (float32, broadcast)."""
        u = x - np.float32(self.x0)
        v = y - np.float32(self.y0)
        f = np.float32
        return f(self.c) + u * (f(self.gx) + f(self.a) * u + f(self.b) * v) + v * (f(self.gy) + f(self.e) * v)

    def left_x(self, xr: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The left-view column whose point lands on right-view column ``xr`` (NaN where none does).

        Solves ``-a u^2 + beta u + gamma = 0`` (``beta = 1 - gx - b v``, ``gamma = x0 - xr - c - gy v - e v^2``)
        for the root where ``x - d`` increases, in the cancellation-free form ``u = -2 gamma / (beta + sqrt D)``.
        """
        f = np.float32
        v = y - f(self.y0)
        beta = f(1.0 - self.gx) - f(self.b) * v
        gamma = f(self.x0 - self.c) - xr - v * (f(self.gy) + f(self.e) * v)
        if self.a == 0.0:
            return f(self.x0) - gamma / beta
        disc = beta * beta + f(4.0 * self.a) * gamma
        root = np.sqrt(np.maximum(disc, f(0.0)))
        with np.errstate(divide="ignore", invalid="ignore"):
            u = f(-2.0) * gamma / (beta + root)
        return np.where((disc >= 0) & (beta + root > 0), f(self.x0) + u, f(np.nan)).astype(np.float32)

    def _value(self, u: float, v: float) -> float:
        return self.c + self.gx * u + self.gy * v + self.a * u * u + self.b * u * v + self.e * v * v

    def range_over(self, box: Box) -> tuple[float, float]:
        """Exact (min, max) of the disparity over ``box`` = (x0, y0, x1, y1): corners, edge and interior extrema."""
        u0, u1 = box[0] - self.x0, box[2] - self.x0
        v0, v1 = box[1] - self.y0, box[3] - self.y0
        points = [(u, v) for u in (u0, u1) for v in (v0, v1)]
        for v in (v0, v1):  # edges of constant v: d/du = gx + 2 a u + b v = 0
            if self.a:
                points.append((min(max(-(self.gx + self.b * v) / (2 * self.a), u0), u1), v))
        for u in (u0, u1):  # edges of constant u: d/dv = gy + b u + 2 e v = 0
            if self.e:
                points.append((u, min(max(-(self.gy + self.b * u) / (2 * self.e), v0), v1)))
        det = 4 * self.a * self.e - self.b * self.b
        if det:  # the interior stationary point
            u = (-2 * self.e * self.gx + self.b * self.gy) / det
            v = (-2 * self.a * self.gy + self.b * self.gx) / det
            if u0 <= u <= u1 and v0 <= v <= v1:
                points.append((u, v))
        values = [self._value(u, v) for u, v in points]
        return min(values), max(values)

    def slope_range(self, box: Box) -> tuple[float, float]:
        """(min, max) of ``dd/dx = gx + 2 a u + b v`` over ``box`` (affine, so at the corners)."""
        corners = [
            self.gx + 2 * self.a * (x - self.x0) + self.b * (y - self.y0)
            for x in (box[0], box[2])
            for y in (box[1], box[3])
        ]
        return min(corners), max(corners)


@dataclass(frozen=True)
class Clipped:
    """``shape`` cut by the half-plane ``nx (x - px) + ny (y - py) >= 0`` (``side`` -1: the other half)."""

    shape: Shape
    px: float
    py: float
    nx: float
    ny: float
    side: float = 1.0

    @property
    def bbox(self) -> Box:
        """The shape's bounding box (the half-plane only ever removes points)."""
        return self.shape.bbox

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point ``(x, y)`` (broadcast) lies inside the shape and on this side of the cut."""
        f = np.float32
        s = (x - f(self.px)) * f(self.nx * self.side) + (y - f(self.py)) * f(self.ny * self.side)
        return self.shape.contains(x, y) & (s >= 0)


def fold(
    d0: float, slant: tuple[float, float], crease: float, theta: float, box: Box, max_disp: float
) -> tuple[Quadric, Quadric]:
    """Two planar faces meeting along a line through the box centre at angle ``theta`` (a ridge or a valley):
    the first face has slope ``slant``, the second that plus ``crease`` across the line; both agree on it."""
    nx, ny = -math.sin(theta), math.cos(theta)
    first = Quadric.fit(d0, (slant[0], slant[1], 0.0, 0.0, 0.0), box, max_disp)
    second = Quadric.fit(d0, (slant[0] + crease * nx, slant[1] + crease * ny, 0.0, 0.0, 0.0), box, max_disp)
    # one scale for both faces, so that their planes still meet on the crease
    s1 = math.hypot(first.gx, first.gy) / max(math.hypot(*slant), 1e-12) if any(slant) else 1.0
    s2_den = math.hypot(slant[0] + crease * nx, slant[1] + crease * ny)
    s2 = math.hypot(second.gx, second.gy) / max(s2_den, 1e-12) if s2_den > 0 else 1.0
    s = min(s1, s2)
    g1 = (slant[0] * s, slant[1] * s)
    g2 = ((slant[0] + crease * nx) * s, (slant[1] + crease * ny) * s)
    return (Quadric(first.x0, first.y0, d0, *g1), Quadric(first.x0, first.y0, d0, *g2))
