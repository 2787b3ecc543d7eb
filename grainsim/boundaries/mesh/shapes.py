"""Generated mesh shapes: :func:`cylinder`, :func:`funnel`, :func:`plate_with_hole`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .surface import Mesh, _number, _positive, _vector

__all__ = ["cylinder", "funnel", "plate_with_hole"]

# ---- generated shapes ------------------------------------------------------------------
def _frame(axis: Sequence[float]) -> np.ndarray:
    """Orthonormal (3, 3) rows (u, w, a) with ``a`` along ``axis``."""
    a = _vector("axis", axis)
    norm = float(np.linalg.norm(a))
    if norm == 0.0:
        raise ValueError("axis must not be zero")
    a = a / norm
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(a, u), a])


def _pair(name: str, value: Any, positive: bool = False) -> tuple[float, float]:
    """Two finite numbers (positive ones when asked), or a ``ValueError`` naming ``name``."""
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"{name} must be 2 numbers (x, y), got {value!r}") from None
    if len(items) != 2:
        raise ValueError(f"{name} must be 2 numbers (x, y), got {len(items)}: {value!r}")
    check = _positive if positive else _number
    return check(name, items[0]), check(name, items[1])


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _segments(n: int, name: str = "segments") -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 3:
        raise ValueError(f"{name} must be an integer >= 3, got {n!r}")
    return int(n)


def _ring_strip(lower: int, upper: int, n: int) -> list[list[int]]:
    """Two triangles per quad between rings starting at vertex ``lower`` and ``upper``."""
    tris = []
    for k in range(n):
        a, b = lower + k, lower + (k + 1) % n
        c, d = upper + k, upper + (k + 1) % n
        tris += [[a, b, d], [a, d, c]]
    return tris


def cylinder(radius: float, length: float, *, segments: int = 48, rings: int = 1,
             center: Sequence[float] = (0.0, 0.0, 0.0), axis: Sequence[float] = (0.0, 0.0, 1.0),
             closed: bool = True, **options: Any) -> Mesh:
    """A cylinder (a drum when ``closed``: both ends capped by fans).

    Parameters
    ----------
    radius, length : float
        Radius and length (m) along ``axis``, centred at ``center``.
    segments : int
        Facets around (>= 3); the facets are inscribed in the circle.
    rings : int
        Facets along the length (>= 1).
    closed : bool
        Cap both ends (a fan of ``segments`` triangles about the axis).
    **options
        ``material``, ``name``, ``merge_tolerance`` of :class:`Mesh`.

    Raises
    ------
    ValueError
        Naming the argument: a size not positive and finite, ``segments`` or
        ``rings`` not an integer in range, ``center`` or ``axis`` not a finite
        3-vector (``axis`` not zero), ``closed`` not a bool.
    """
    r, h = _positive("radius", radius), _positive("length", length)
    n = _segments(segments)
    if isinstance(rings, bool) or not isinstance(rings, (int, np.integer)) or rings < 1:
        raise ValueError(f"rings must be an integer >= 1, got {rings!r}")
    u, w, a = _frame(axis)
    c = _vector("center", center)
    closed = _flag("closed", closed)
    phi = 2.0 * np.pi * np.arange(n) / n
    verts = []
    for j in range(rings + 1):
        z = -0.5 * h + h * j / rings
        for p in phi:
            verts.append(c + r * (math.cos(p) * u + math.sin(p) * w) + z * a)
    tris: list[list[int]] = []
    for j in range(rings):
        tris += _ring_strip(j * n, (j + 1) * n, n)
    if closed:
        for end, z, top in ((0, -0.5 * h, False), (rings * n, 0.5 * h, True)):
            hub = len(verts)
            verts.append(c + z * a)
            for k in range(n):
                i0, i1 = end + k, end + (k + 1) % n
                tris.append([hub, i0, i1] if top else [hub, i1, i0])
    return Mesh(np.array(verts), np.array(tris), **options)


def funnel(top_radius: float, orifice_radius: float, height: float, *, segments: int = 48,
           rings: int = 4, wall_height: float = 0.0, orifice_z: float = 0.0,
           center: Sequence[float] = (0.0, 0.0), **options: Any) -> Mesh:
    """A hopper: a cone from a circular orifice up to ``top_radius``, optionally a cylinder above.

    The axis is vertical (z); the orifice (radius ``orifice_radius``, open) is
    at height ``orifice_z``, the cone's top rim at ``orifice_z + height``, and
    a vertical wall of ``wall_height`` above it when > 0.  ``center`` (x, y)
    places the axis.  ``segments`` facets around, ``rings`` along the cone;
    ``**options``: ``material``, ``name``, ``merge_tolerance`` of :class:`Mesh`.

    Raises
    ------
    ValueError
        Naming the argument: a radius or ``height`` not positive and finite,
        ``orifice_radius >= top_radius``, ``wall_height`` negative or not
        finite, ``orifice_z`` not finite, ``center`` not 2 finite numbers,
        ``segments`` or ``rings`` not an integer in range.
    """
    rt, ro, h = (_positive("top_radius", top_radius), _positive("orifice_radius", orifice_radius),
                 _positive("height", height))
    if ro >= rt:
        raise ValueError(f"orifice_radius {ro} must be smaller than top_radius {rt}")
    n = _segments(segments)
    if isinstance(rings, bool) or not isinstance(rings, (int, np.integer)) or rings < 1:
        raise ValueError(f"rings must be an integer >= 1, got {rings!r}")
    wall_height = _number("wall_height", wall_height)
    if wall_height < 0.0:
        raise ValueError(f"wall_height must be >= 0, got {wall_height!r}")
    orifice_z = _number("orifice_z", orifice_z)
    cx, cy = _pair("center", center)
    phi = 2.0 * np.pi * np.arange(n) / n
    verts = []
    levels = [(ro + (rt - ro) * j / rings, orifice_z + h * j / rings) for j in range(rings + 1)]
    if wall_height > 0.0:
        levels.append((rt, orifice_z + h + wall_height))
    for rad, z in levels:
        for p in phi:
            verts.append([cx + rad * math.cos(p), cy + rad * math.sin(p), z])
    tris: list[list[int]] = []
    for j in range(len(levels) - 1):
        tris += _ring_strip(j * n, (j + 1) * n, n)
    return Mesh(np.array(verts), np.array(tris), **options)


def plate_with_hole(size: Sequence[float], hole: Sequence[float], *,
                    center: Sequence[float] = (0.0, 0.0, 0.0), hole_center: Sequence[float]
                    = (0.0, 0.0), **options: Any) -> Mesh:
    """A horizontal rectangle (normal z) with a rectangular hole: an outlet plate.

    Parameters
    ----------
    size : (2,) float
        Plate extent in x and y (m), centred at ``center``.
    hole : (2,) float
        Hole extent in x and y (m).
    hole_center : (2,) float
        Hole centre relative to the plate centre (x, y); the hole must lie
        strictly inside the plate.
    center : (3,) float
        Plate centre (m).
    **options
        ``material``, ``name``, ``merge_tolerance`` of :class:`Mesh`.

    Raises
    ------
    ValueError
        Naming the argument: ``size`` or ``hole`` not 2 positive finite
        numbers, ``hole_center`` not 2 finite numbers, ``center`` not a finite
        3-vector, or the hole not strictly inside the plate.
    """
    sx, sy = _pair("size", size, positive=True)
    hx, hy = _pair("hole", hole, positive=True)
    ox, oy = _pair("hole_center", hole_center)
    c = _vector("center", center)
    xs = [-0.5 * sx, ox - 0.5 * hx, ox + 0.5 * hx, 0.5 * sx]
    ys = [-0.5 * sy, oy - 0.5 * hy, oy + 0.5 * hy, 0.5 * sy]
    if not (xs[0] < xs[1] and xs[2] < xs[3] and ys[0] < ys[1] and ys[2] < ys[3]):
        raise ValueError(f"hole {list(hole)} at {list(hole_center)} must lie strictly inside "
                         f"the plate {list(size)}")
    verts = [[c[0] + x, c[1] + y, c[2]] for y in ys for x in xs]
    tris = []
    for j in range(3):
        for i in range(3):
            if i == 1 and j == 1:
                continue  # the hole
            a = 4 * j + i
            tris += [[a, a + 1, a + 5], [a, a + 5, a + 4]]
    return Mesh(np.array(verts), np.array(tris), **options)
