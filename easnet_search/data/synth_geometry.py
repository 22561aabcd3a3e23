"""Scene geometry for the synthetic generator: affine disparity planes and the shapes that bound each layer.

Coordinates are left-view pixel coordinates; rows are rectified, so a layer's right-view footprint follows from
inverting its plane along each row (:meth:`Plane.left_x`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "MIN_DISP",
    "Ellipse",
    "Plane",
    "Polygon",
    "Rectangle",
    "Shape",
    "Union",
    "random_shape",
    "random_thin_shape",
]

#: smallest disparity the generator produces: every pixel is valid and 0 means "invalid" elsewhere
MIN_DISP = 0.5


@dataclass(frozen=True)
class Plane:
    """Disparity ``d(x, y) = c + gx * x + gy * y`` over left-view pixel coordinates (``gx < 1``)."""

    c: float
    gx: float
    gy: float

    @staticmethod
    def fit(d0: float, gx: float, gy: float, box: tuple[float, float, float, float], max_disp: float) -> Plane:
        """The plane through ``d0`` at the box centre, its slant shrunk so ``d`` stays in range over the box."""
        x0, y0, x1, y1 = box
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        reach = abs(gx) * (x1 - x0) / 2 + abs(gy) * (y1 - y0) / 2
        room = min(d0 - MIN_DISP, max_disp - d0)
        if reach > room:
            s = max(room, 0.0) / reach
            gx, gy = gx * s, gy * s
        return Plane(d0 - gx * cx - gy * cy, gx, gy)

    def at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The disparity at left-view points ``(x, y)`` (float32, broadcast)."""
        return np.float32(self.c) + np.float32(self.gx) * x + np.float32(self.gy) * y

    def left_x(self, xr: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The left-view column whose point lands on right-view column ``xr``: solves ``xl - d(xl, y) = xr``."""
        return (xr + np.float32(self.c) + np.float32(self.gy) * y) * np.float32(1.0 / (1.0 - self.gx))

    def range_over(self, box: tuple[float, float, float, float]) -> tuple[float, float]:
        """(min, max) of the disparity over ``box`` = (x0, y0, x1, y1): an affine function peaks at a corner."""
        x0, y0, x1, y1 = box
        corners = [self.c + self.gx * x + self.gy * y for x in (x0, x1) for y in (y0, y1)]
        return min(corners), max(corners)


@dataclass(frozen=True)
class Ellipse:
    """An ellipse with semi-axes ``a`` / ``b`` rotated by ``theta`` about its centre."""

    cx: float
    cy: float
    a: float
    b: float
    theta: float

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        """The axis-aligned bounding box (x0, y0, x1, y1)."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        hw = math.hypot(self.a * c, self.b * s)
        hh = math.hypot(self.a * s, self.b * c)
        return self.cx - hw, self.cy - hh, self.cx + hw, self.cy + hh

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point ``(x, y)`` (broadcast) lies inside."""
        c, s = np.float32(math.cos(self.theta)), np.float32(math.sin(self.theta))
        dx = x - np.float32(self.cx)
        dy = y - np.float32(self.cy)
        u = (dx * c + dy * s) * np.float32(1.0 / self.a)
        v = (dy * c - dx * s) * np.float32(1.0 / self.b)
        return u * u + v * v <= 1.0


@dataclass(frozen=True)
class Rectangle:
    """A rectangle with half-sides ``a`` / ``b`` rotated by ``theta`` about its centre."""

    cx: float
    cy: float
    a: float
    b: float
    theta: float

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        """The axis-aligned bounding box (x0, y0, x1, y1)."""
        c, s = abs(math.cos(self.theta)), abs(math.sin(self.theta))
        hw = self.a * c + self.b * s
        hh = self.a * s + self.b * c
        return self.cx - hw, self.cy - hh, self.cx + hw, self.cy + hh

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point ``(x, y)`` (broadcast) lies inside."""
        c, s = np.float32(math.cos(self.theta)), np.float32(math.sin(self.theta))
        dx = x - np.float32(self.cx)
        dy = y - np.float32(self.cy)
        return (np.abs(dx * c + dy * s) <= self.a) & (np.abs(dy * c - dx * s) <= self.b)


@dataclass(frozen=True)
class Polygon:
    """A star-shaped (hence simple) polygon; inside test by crossing number, one pass per edge."""

    xs: tuple[float, ...]
    ys: tuple[float, ...]

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        """The axis-aligned bounding box (x0, y0, x1, y1)."""
        return min(self.xs), min(self.ys), max(self.xs), max(self.ys)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point ``(x, y)`` (broadcast) lies inside."""
        # y is a column [h, 1] here (rows are rectified), so the per-edge intercepts cost O(h), not O(h * w).
        inside = np.zeros(np.broadcast_shapes(x.shape, y.shape), dtype=bool)
        n = len(self.xs)
        for i in range(n):
            xa, ya, xb, yb = self.xs[i], self.ys[i], self.xs[i - 1], self.ys[i - 1]
            if ya == yb:
                continue
            crosses = (y > ya) != (y > yb)
            x_at = xa + (y - ya) * np.float32((xb - xa) / (yb - ya))
            inside ^= crosses & (x < x_at)
        return inside


@dataclass(frozen=True)
class Union:
    """Several shapes on one surface (a fence's pickets, a railing's bars): inside any of them."""

    parts: tuple[Ellipse | Rectangle | Polygon, ...]

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        """The axis-aligned bounding box (x0, y0, x1, y1)."""
        boxes = [p.bbox for p in self.parts]
        return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point ``(x, y)`` (broadcast) lies inside."""
        inside = self.parts[0].contains(x, y)
        for part in self.parts[1:]:
            inside = inside | part.contains(x, y)
        return inside


Shape = Ellipse | Rectangle | Polygon | Union


def random_shape(rng: np.random.Generator, height: int, width: int) -> Shape:
    """A random ellipse, rectangle or star polygon sized and placed for a ``height`` x ``width`` frame."""
    r = min(height, width) * math.exp(rng.uniform(math.log(0.05), math.log(0.4)))
    aspect = math.exp(rng.uniform(-1.0, 1.0))
    a, b = r * math.sqrt(aspect), r / math.sqrt(aspect)
    # Centres may sit a little outside the frame: objects cut by the image border are common in real data.
    cx = rng.uniform(-0.1, 1.1) * (width - 1)
    cy = rng.uniform(-0.1, 1.1) * (height - 1)
    theta = rng.uniform(0.0, math.pi)
    kind = int(rng.integers(3))
    if kind == 0:
        return Ellipse(cx, cy, a, b, theta)
    if kind == 1:
        return Rectangle(cx, cy, a, b, theta)
    n = int(rng.integers(3, 9))
    # Jittered but increasing angles around the centre make the polygon star-shaped, so never self-intersecting.
    angles = 2.0 * math.pi * (np.arange(n) + rng.uniform(-0.35, 0.35, n)) / n
    radii = rng.uniform(0.45, 1.0, n)
    px, py = a * radii * np.cos(angles), b * radii * np.sin(angles)
    c, s = math.cos(theta), math.sin(theta)
    xs = tuple(float(v) for v in cx + px * c - py * s)
    ys = tuple(float(v) for v in cy + px * s + py * c)
    return Polygon(xs, ys)


def random_thin_shape(rng: np.random.Generator, height: int, width: int) -> Shape:
    """A thin structure for a ``height`` x ``width`` frame: a pole, bar or wire (one long rectangle 1-7 px wide),
    or a fence or railing (3-12 parallel bars at a regular spacing, optionally with a cross bar).

    Real scenes (Scene Flow's among them) are full of these; layered blobs alone never teach a network them.
    """
    size = min(height, width)
    half_width = float(np.exp(rng.uniform(np.log(0.5), np.log(3.5)))) * size / 288.0
    # Mostly upright or level (poles, rails, wires), sometimes at any angle (branches, struts).
    u = rng.random()
    theta = math.pi / 2 if u < 0.45 else 0.0 if u < 0.7 else rng.uniform(0.0, math.pi)
    theta += rng.normal(0.0, 0.05)
    length = size * rng.uniform(0.25, 1.2)
    cx = rng.uniform(-0.05, 1.05) * (width - 1)
    cy = rng.uniform(-0.05, 1.05) * (height - 1)
    if rng.random() < 0.5:
        return Rectangle(cx, cy, length / 2, half_width, theta)
    n = int(rng.integers(3, 13))
    spacing = float(rng.uniform(4.0, 14.0)) * half_width + 3.0
    # Pickets stand side by side across the bar direction, centred on (cx, cy).
    nx, ny = -math.sin(theta), math.cos(theta)
    offsets = (np.arange(n) - (n - 1) / 2) * spacing
    parts: list[Ellipse | Rectangle | Polygon] = [
        Rectangle(cx + o * nx, cy + o * ny, length / 2, half_width, theta) for o in offsets
    ]
    if rng.random() < 0.5:
        # A rail across the pickets, at a random height along them.
        along = rng.uniform(-0.4, 0.4) * length
        parts.append(
            Rectangle(
                cx + along * math.cos(theta),
                cy + along * math.sin(theta),
                n * spacing / 2,
                half_width,
                theta + math.pi / 2,
            )
        )
    return Union(tuple(parts))
