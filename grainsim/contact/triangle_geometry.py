"""Triangle geometry for contact detection: per-triangle arrays, closest points, distances.

Pure geometry (no forces), shared by the candidate search
(:mod:`grainsim.contact.triangles`) and the contact forces
(:mod:`grainsim.physics.triangles`), so both use the same distance to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["BARY_TOL", "FACE", "closest_point", "triangle_geometry", "true_distance_sq"]

#: Face band: barycentric coordinates above ``-BARY_TOL`` count as inside.
BARY_TOL = 1e-9
#: Feature codes of :func:`closest_point`: face, edge k = 1 + k, corner k = 4 + k.
FACE = 0


@njit(cache=True, parallel=True)
def triangle_geometry(vertices, tri_vertex, tri_x, tri_n, tri_bary, tri_lo, tri_hi, tri_slack,
                      start, stop):
    """Per-triangle data at the current vertex positions, for triangles ``start:stop``.

    Parameters
    ----------
    vertices : (V, 3) float64
        All meshes' vertices, concatenated (m).
    tri_vertex : (T, 3) int64
        Global vertex indices of each triangle.
    tri_x : (T, 3, 3) float64, out
        Corner positions.
    tri_n : (T, 3) float64, out
        Unit normal ``(b - a) x (c - a)`` normalised.
    tri_bary : (T, 4) float64, out
        ``e1.e1, e1.e2, e2.e2, 1 / det`` with ``e1 = b - a``, ``e2 = c - a``.
    tri_lo, tri_hi : (T, 3) float64, out
        Bounding box.
    tri_slack : (T,) float64, out
        ``BARY_TOL`` times twice the bounding radius: how much closer than the
        true distance the face band can report a centre.
    """
    for t in prange(start, stop):
        for k in range(3):
            for d in range(3):
                tri_x[t, k, d] = vertices[tri_vertex[t, k], d]
        e1x = tri_x[t, 1, 0] - tri_x[t, 0, 0]
        e1y = tri_x[t, 1, 1] - tri_x[t, 0, 1]
        e1z = tri_x[t, 1, 2] - tri_x[t, 0, 2]
        e2x = tri_x[t, 2, 0] - tri_x[t, 0, 0]
        e2y = tri_x[t, 2, 1] - tri_x[t, 0, 1]
        e2z = tri_x[t, 2, 2] - tri_x[t, 0, 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        inv = 1.0 / np.sqrt(nx * nx + ny * ny + nz * nz)
        tri_n[t, 0] = nx * inv
        tri_n[t, 1] = ny * inv
        tri_n[t, 2] = nz * inv
        d00 = e1x * e1x + e1y * e1y + e1z * e1z
        d01 = e1x * e2x + e1y * e2y + e1z * e2z
        d11 = e2x * e2x + e2y * e2y + e2z * e2z
        tri_bary[t, 0] = d00
        tri_bary[t, 1] = d01
        tri_bary[t, 2] = d11
        tri_bary[t, 3] = 1.0 / (d00 * d11 - d01 * d01)
        rb = 0.0
        for d in range(3):
            lo = min(tri_x[t, 0, d], min(tri_x[t, 1, d], tri_x[t, 2, d]))
            hi = max(tri_x[t, 0, d], max(tri_x[t, 1, d], tri_x[t, 2, d]))
            tri_lo[t, d] = lo
            tri_hi[t, d] = hi
        cx = (tri_x[t, 0, 0] + tri_x[t, 1, 0] + tri_x[t, 2, 0]) / 3.0
        cy = (tri_x[t, 0, 1] + tri_x[t, 1, 1] + tri_x[t, 2, 1]) / 3.0
        cz = (tri_x[t, 0, 2] + tri_x[t, 1, 2] + tri_x[t, 2, 2]) / 3.0
        for k in range(3):
            dx = tri_x[t, k, 0] - cx
            dy = tri_x[t, k, 1] - cy
            dz = tri_x[t, k, 2] - cz
            rb = max(rb, np.sqrt(dx * dx + dy * dy + dz * dz))
        tri_slack[t] = BARY_TOL * 2.0 * rb * 1.0000001


@njit(cache=True, inline="always")
def _segment(px, py, pz, ax, ay, az, bx, by, bz):
    """Closest point of segment ab to p: parameter s in [0, 1], point, squared distance."""
    ex = bx - ax
    ey = by - ay
    ez = bz - az
    ee = ex * ex + ey * ey + ez * ez
    s = ((px - ax) * ex + (py - ay) * ey + (pz - az) * ez) / ee
    s = min(max(s, 0.0), 1.0)
    qx = ax + s * ex
    qy = ay + s * ey
    qz = az + s * ez
    dx = px - qx
    dy = py - qy
    dz = pz - qz
    return s, qx, qy, qz, dx * dx + dy * dy + dz * dz


@njit(cache=True, inline="always")
def _edges_closest(t, px, py, pz, tri_x):
    best = np.inf
    feature = 1
    bx = 0.0
    by = 0.0
    bz = 0.0
    for k in range(3):
        k1 = (k + 1) % 3
        s, qx, qy, qz, d2 = _segment(px, py, pz, tri_x[t, k, 0], tri_x[t, k, 1],
                                     tri_x[t, k, 2], tri_x[t, k1, 0], tri_x[t, k1, 1],
                                     tri_x[t, k1, 2])
        if d2 < best:
            best = d2
            bx = qx
            by = qy
            bz = qz
            if s <= 0.0:
                feature = 4 + k
            elif s >= 1.0:
                feature = 4 + k1
            else:
                feature = 1 + k
    return feature, bx, by, bz, best


@njit(cache=True, inline="always")
def closest_point(t, px, py, pz, tri_x, tri_n, tri_bary):
    """Closest point of triangle ``t`` to ``p``, with the LIGGGHTS face band.

    Returns
    -------
    feature : int
        :data:`FACE`, ``1 + k`` for edge k, ``4 + k`` for corner k.
    qx, qy, qz : float
        The point.
    dist_sq : float
        ``|p - q|^2`` (in the face band, the squared distance to the plane).
    """
    ax = tri_x[t, 0, 0]
    ay = tri_x[t, 0, 1]
    az = tri_x[t, 0, 2]
    wx = px - ax
    wy = py - ay
    wz = pz - az
    e1x = tri_x[t, 1, 0] - ax
    e1y = tri_x[t, 1, 1] - ay
    e1z = tri_x[t, 1, 2] - az
    e2x = tri_x[t, 2, 0] - ax
    e2y = tri_x[t, 2, 1] - ay
    e2z = tri_x[t, 2, 2] - az
    d20 = wx * e1x + wy * e1y + wz * e1z
    d21 = wx * e2x + wy * e2y + wz * e2z
    inv = tri_bary[t, 3]
    b1 = (tri_bary[t, 2] * d20 - tri_bary[t, 1] * d21) * inv
    b2 = (tri_bary[t, 0] * d21 - tri_bary[t, 1] * d20) * inv
    b0 = 1.0 - b1 - b2
    if b0 > -BARY_TOL and b1 > -BARY_TOL and b2 > -BARY_TOL:
        dn = wx * tri_n[t, 0] + wy * tri_n[t, 1] + wz * tri_n[t, 2]
        qx = px - dn * tri_n[t, 0]
        qy = py - dn * tri_n[t, 1]
        qz = pz - dn * tri_n[t, 2]
        return FACE, qx, qy, qz, dn * dn
    return _edges_closest(t, px, py, pz, tri_x)


@njit(cache=True, inline="always")
def true_distance_sq(t, px, py, pz, tri_x, tri_n, tri_bary):
    """Exact squared distance from ``p`` to triangle ``t`` (no face band)."""
    ax = tri_x[t, 0, 0]
    ay = tri_x[t, 0, 1]
    az = tri_x[t, 0, 2]
    wx = px - ax
    wy = py - ay
    wz = pz - az
    d20 = wx * (tri_x[t, 1, 0] - ax) + wy * (tri_x[t, 1, 1] - ay) + wz * (tri_x[t, 1, 2] - az)
    d21 = wx * (tri_x[t, 2, 0] - ax) + wy * (tri_x[t, 2, 1] - ay) + wz * (tri_x[t, 2, 2] - az)
    inv = tri_bary[t, 3]
    b1 = (tri_bary[t, 2] * d20 - tri_bary[t, 1] * d21) * inv
    b2 = (tri_bary[t, 0] * d21 - tri_bary[t, 1] * d20) * inv
    if b1 >= 0.0 and b2 >= 0.0 and b1 + b2 <= 1.0:
        dn = wx * tri_n[t, 0] + wy * tri_n[t, 1] + wz * tri_n[t, 2]
        return dn * dn
    return _edges_closest(t, px, py, pz, tri_x)[4]
