"""Triangle-mesh walls: geometry, validation, files, generated shapes and prescribed motion.

A :class:`Mesh` is a rigid surface of triangles (hoppers, chutes, drums) that
particles collide with (physics in :mod:`grainsim.physics.triangles`).  It is
built from arrays, read from any surface file :mod:`meshio` reads (STL ASCII
and binary, OBJ, PLY, VTK, ...) with :meth:`Mesh.from_file`, or generated
(:func:`cylinder`, :func:`funnel`, :func:`plate_with_hole`).

Validation (``ValueError`` naming the triangle or vertex): an empty mesh,
non-finite vertices, indices out of range, and degenerate triangles (a
repeated vertex, or area below ``1e-12`` times the squared longest edge: a
needle or a collinear triple).

Duplicate vertices are merged so that neighbouring triangles share edges
(STL stores every triangle's corners separately): vertices whose coordinates
all differ by at most ``merge_tolerance`` are one vertex (default ``1e-9``
times the diagonal of the mesh's bounding box, far above the rounding of
float32 STL coordinates of one point and far below any real feature).  The
first of them (in input order) is kept.

Motion, as LIGGGHTS ``fix move/mesh`` (``src/mesh_mover_linear.cpp``,
``src/mesh_mover_rotation.cpp``): :meth:`Mesh.translating` (constant
velocity) and :meth:`Mesh.rotating` (constant angular velocity about an axis
through a point, right-hand rule), combinable once each.  The vertices at
time ``t`` are::

    x(t) = p + v t + R(axis, omega t) (x0 - p)

evaluated in closed form from ``t`` (no accumulated increments, so a resumed
run sees the same bits), and the wall velocity at a point ``q`` of the mesh is
``v + omega axis x (q - p - v t)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..physics.materials import Material

__all__ = ["Mesh", "Motion", "cylinder", "funnel", "plate_with_hole"]

#: Default merge tolerance, relative to the bounding-box diagonal.
MERGE_TOLERANCE = 1e-9
#: A triangle is degenerate when twice its area is at most this times its longest edge squared.
DEGENERATE = 1e-12


@dataclass(frozen=True)
class Motion:
    """Prescribed rigid motion of a mesh: translation plus rotation about a moving point.

    Attributes
    ----------
    velocity : (3,) float64
        Translation velocity (m/s).
    point : (3,) float64
        A point of the rotation axis at ``t = 0`` (m); it moves with ``velocity``.
    axis : (3,) float64
        Unit rotation axis.
    angular_velocity : float
        Rotation rate (rad/s) about ``axis``, right-hand rule; 0: no rotation.
    """

    velocity: np.ndarray
    point: np.ndarray
    axis: np.ndarray
    angular_velocity: float

    @property
    def rotates(self) -> bool:
        return self.angular_velocity != 0.0

    def rotation(self, t: float) -> np.ndarray:
        """Rotation matrix at time ``t`` (Rodrigues' formula), (3, 3)."""
        theta = self.angular_velocity * t
        k = self.axis
        c, s = math.cos(theta), math.sin(theta)
        kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        return c * np.eye(3) + s * kx + (1.0 - c) * np.outer(k, k)

    def center(self, t: float) -> np.ndarray:
        """The axis point at time ``t`` (m), (3,): the point torques are taken about."""
        return self.point + self.velocity * t

    def config(self) -> dict[str, Any]:
        return {"velocity": self.velocity.tolist(), "point": self.point.tolist(),
                "axis": self.axis.tolist(), "angular_velocity": self.angular_velocity}


def _vector(name: str, value: Any) -> np.ndarray:
    try:
        v = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3-vector, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite 3-vector, got {value!r}")
    return v


def merge_vertices(vertices: np.ndarray, triangles: np.ndarray, tolerance: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices within ``tolerance`` (every coordinate) merged; triangles renumbered.

    Exact duplicates go first (``np.unique``), then the distinct points are
    bucketed in cells of size ``tolerance`` and each is compared with those
    already kept in the 27 neighbouring cells, so no pair closer than
    ``tolerance`` is missed whatever the cell boundaries.
    """
    uniq, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # Keep input order: the distinct points sorted by first appearance.
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    pts = uniq[order]
    target = np.arange(pts.shape[0])
    if tolerance > 0.0 and pts.shape[0] > 1:
        keys = np.floor(pts / tolerance).astype(np.int64)
        cells: dict[tuple[int, int, int], list[int]] = {}
        for k in range(pts.shape[0]):
            kx, ky, kz = (int(c) for c in keys[k])
            hit = -1
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for dz in (-1, 0, 1):
                        for j in cells.get((kx + dx, ky + dy, kz + dz), ()):
                            if np.max(np.abs(pts[j] - pts[k])) <= tolerance and \
                                    (hit < 0 or j < hit):
                                hit = j
            if hit >= 0:
                target[k] = hit
            else:
                cells.setdefault((kx, ky, kz), []).append(k)
    kept = np.flatnonzero(target == np.arange(target.size))
    new_index = np.full(target.size, -1, np.int64)
    new_index[kept] = np.arange(kept.size)
    mapping = new_index[target][rank[inverse]]
    return np.ascontiguousarray(pts[kept]), mapping[triangles]


class Mesh:
    """A rigid triangle-mesh wall, possibly moving.

    Parameters
    ----------
    vertices : array_like, shape (V, 3)
        Vertex coordinates (m) at ``t = 0``.
    triangles : array_like of int, shape (T, 3)
        Vertex indices of each triangle.  The winding does not matter: both
        sides of a triangle repel particles.
    material : Material, optional
        The wall's material; default: the simulation's ``wall_material``.
    name : str, optional
        Used in log columns, VTK file names and errors; default ``mesh<k>``.
    merge_tolerance : float, optional
        Vertices closer than this (m, every coordinate) are merged.  Default:
        :data:`MERGE_TOLERANCE` times the bounding-box diagonal.

    Raises
    ------
    ValueError
        Empty mesh, non-finite vertex, out-of-range index, degenerate
        triangle (naming it), bad material or name.
    """

    def __init__(self, vertices: Any, triangles: Any, *, material: Material | None = None,
                 name: str | None = None, merge_tolerance: float | None = None,
                 motion: Motion | None = None) -> None:
        try:
            v = np.array(vertices, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("mesh vertices must be a numeric (V, 3) array") from None
        try:
            t = np.array(triangles)
        except (TypeError, ValueError):
            raise ValueError("mesh triangles must be an integer (T, 3) array") from None
        label = f"mesh {name!r}" if name else "mesh"
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"{label}: vertices must have shape (V, 3), got {v.shape}")
        if t.size == 0:
            raise ValueError(f"{label} is empty: it has no triangles")
        if t.ndim != 2 or t.shape[1] != 3:
            raise ValueError(f"{label}: triangles must have shape (T, 3), got {t.shape}")
        if t.dtype.kind not in "iu":
            if t.dtype.kind == "f" and np.all(np.isfinite(t)) and np.all(t == np.round(t)):
                t = t.astype(np.int64)
            else:
                raise ValueError(f"{label}: triangles must hold integer vertex indices, "
                                 f"got dtype {t.dtype}")
        t = t.astype(np.int64)
        bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
        if bad.size:
            raise ValueError(f"{label}: vertex {bad[0]} is not finite: {v[bad[0]].tolist()}")
        out = np.flatnonzero(((t < 0) | (t >= v.shape[0])).any(axis=1))
        if out.size:
            raise ValueError(f"{label}: triangle {out[0]} has a vertex index outside "
                             f"[0, {v.shape[0]}): {t[out[0]].tolist()}")
        if material is not None and not isinstance(material, Material):
            raise ValueError(f"{label}: material must be a Material, got "
                             f"{type(material).__name__}")
        if name is not None and (not isinstance(name, str) or not name.isidentifier()):
            raise ValueError(f"mesh name must be an identifier (letters, digits, _), got "
                             f"{name!r}")
        used = v[np.unique(t)]
        diagonal = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
        if merge_tolerance is None:
            merge_tolerance = MERGE_TOLERANCE * diagonal
        merge_tolerance = float(merge_tolerance)
        if not (math.isfinite(merge_tolerance) and merge_tolerance >= 0.0):
            raise ValueError(f"{label}: merge_tolerance must be finite and >= 0, got "
                             f"{merge_tolerance!r}")
        v, t = merge_vertices(v, t, merge_tolerance)
        self._check_degenerate(v, t, label)
        self.vertices = v
        self.vertices.flags.writeable = False
        self.triangles = np.ascontiguousarray(t)
        self.triangles.flags.writeable = False
        self.material = material
        self.name = name
        self.merge_tolerance = merge_tolerance
        self.motion = motion

    @staticmethod
    def _check_degenerate(v: np.ndarray, t: np.ndarray, label: str) -> None:
        repeated = np.flatnonzero((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2])
                                  | (t[:, 0] == t[:, 2]))
        if repeated.size:
            k = repeated[0]
            raise ValueError(f"{label}: triangle {k} is degenerate (zero area): it uses a "
                             f"vertex twice after merging duplicates, {t[k].tolist()}")
        a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
        cross = np.linalg.norm(np.cross(b - a, c - a), axis=1)
        longest = np.max(np.stack([np.sum((b - a) ** 2, axis=1), np.sum((c - b) ** 2, axis=1),
                                   np.sum((a - c) ** 2, axis=1)]), axis=0)
        flat = np.flatnonzero(cross <= DEGENERATE * longest)
        if flat.size:
            k = flat[0]
            raise ValueError(f"{label}: triangle {k} is degenerate (zero area), corners "
                             f"{v[t[k]].tolist()}")

    # ---- files --------------------------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | Path, *, scale: float = 1.0, name: str | None = None,
                  material: Material | None = None, merge_tolerance: float | None = None
                  ) -> Mesh:
        """Read a surface mesh with :mod:`meshio` (STL ASCII/binary, OBJ, PLY, VTK, ...).

        Parameters
        ----------
        path : str or Path
        scale : float
            Factor applied to the coordinates (e.g. 1e-3 for an STL in mm).
        name, material, merge_tolerance
            As :class:`Mesh`.

        Raises
        ------
        ValueError
            Naming the file: unreadable, no triangles, or bad geometry.
        """
        import meshio

        path = Path(path)
        scale = float(scale)
        if not (math.isfinite(scale) and scale > 0.0):
            raise ValueError(f"scale must be positive and finite, got {scale!r}")
        if not path.is_file():
            raise ValueError(f"mesh file {str(path)!r} does not exist")
        try:
            data = meshio.read(path)
        except Exception as error:  # meshio raises many types for a bad file
            raise ValueError(f"mesh file {str(path)!r} could not be read: {error}") from None
        blocks = [c.data for c in data.cells if c.type == "triangle"]
        if not blocks:
            raise ValueError(f"mesh file {str(path)!r} holds no triangles")
        try:
            return cls(np.asarray(data.points, dtype=np.float64)[:, :3] * scale,
                       np.concatenate(blocks), material=material,
                       name=name if name is not None else _name_of(path),
                       merge_tolerance=merge_tolerance)
        except ValueError as error:
            raise ValueError(f"mesh file {str(path)!r}: {error}") from None

    def to_file(self, path: str | Path, *, binary: bool = True, t: float = 0.0) -> Path:
        """Write the mesh (its position at time ``t``) as an STL file; returns the path."""
        import meshio

        path = Path(path)
        mesh = meshio.Mesh(self.vertices_at(t), [("triangle", self.triangles)])
        meshio.write(path, mesh, file_format="stl", binary=binary)
        return path

    # ---- motion -------------------------------------------------------------------------
    def _moved(self, motion: Motion) -> Mesh:
        new = object.__new__(Mesh)
        new.__dict__.update(self.__dict__)
        new.motion = motion
        return new

    def translating(self, velocity: Sequence[float]) -> Mesh:
        """This mesh moving at constant ``velocity`` (m/s) (LIGGGHTS ``move/mesh linear``)."""
        v = _vector("velocity", velocity)
        m = self.motion
        if m is not None and np.any(m.velocity != 0.0):
            raise ValueError("this mesh already translates; give one translating()")
        if m is None:
            return self._moved(Motion(v, np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.0))
        return self._moved(Motion(v, m.point, m.axis, m.angular_velocity))

    def rotating(self, point: Sequence[float], axis: Sequence[float],
                 angular_velocity: float) -> Mesh:
        """This mesh rotating about ``axis`` through ``point`` at ``angular_velocity`` (rad/s).

        Right-hand rule about ``axis`` (normalised here); LIGGGHTS ``move/mesh
        rotate origin ... axis ... period 2 pi / angular_velocity``.
        """
        p = _vector("point", point)
        a = _vector("axis", axis)
        norm = float(np.linalg.norm(a))
        if norm == 0.0:
            raise ValueError("rotation axis must not be zero")
        omega = float(angular_velocity)
        if not math.isfinite(omega):
            raise ValueError(f"angular_velocity must be finite, got {angular_velocity!r}")
        m = self.motion
        if m is not None and m.rotates:
            raise ValueError("this mesh already rotates; give one rotating()")
        v = np.zeros(3) if m is None else m.velocity
        return self._moved(Motion(v, p, a / norm, omega))

    @property
    def moves(self) -> bool:
        m = self.motion
        return m is not None and (m.rotates or bool(np.any(m.velocity != 0.0)))

    def vertices_at(self, t: float) -> np.ndarray:
        """Vertex positions (m) at time ``t`` (s), shape (V, 3)."""
        out = np.empty_like(self.vertices)
        self.vertices_into(t, out)
        return out

    def vertices_into(self, t: float, out: np.ndarray) -> None:
        """:meth:`vertices_at` written into ``out`` (V, 3), one kernel pass."""
        if not self.moves:
            out[:] = self.vertices
            return
        from ..physics.triangles import rigid_motion

        m = self.motion
        rotation = m.rotation(t) if m.rotates else np.eye(3)
        rigid_motion(self.vertices, rotation, m.point, m.velocity * t, out)

    def center_at(self, t: float) -> np.ndarray:
        """The point :meth:`grainsim.Simulation.mesh_forces` takes torques about at ``t``.

        The rotation point (moving with the translation) for a rotating mesh;
        otherwise the origin (0, 0, 0) moved with the translation.
        """
        if self.motion is None:
            return np.zeros(3)
        return self.motion.center(t) if self.motion.rotates else self.motion.velocity * t

    def to_dict(self) -> dict[str, Any]:
        """Plain (JSON-ready) description; :meth:`from_dict` rebuilds the same mesh."""
        from dataclasses import asdict

        return {"vertices": self.vertices.tolist(), "triangles": self.triangles.tolist(),
                "material": asdict(self.material) if self.material is not None else None,
                "name": self.name, "merge_tolerance": self.merge_tolerance,
                "motion": self.motion.config() if self.motion is not None else None}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Mesh:
        """The mesh :meth:`to_dict` described."""
        material = Material(**data["material"]) if data.get("material") else None
        mesh = cls(data["vertices"], data["triangles"], material=material, name=data["name"],
                   merge_tolerance=data["merge_tolerance"])
        motion = data.get("motion")
        if motion is not None:
            mesh.motion = Motion(_vector("velocity", motion["velocity"]),
                                 _vector("point", motion["point"]),
                                 _vector("axis", motion["axis"]),
                                 float(motion["angular_velocity"]))
        return mesh

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners of the vertices at ``t = 0``."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def __len__(self) -> int:
        return len(self.triangles)

    def __repr__(self) -> str:
        moving = ", moving" if self.moves else ""
        return (f"Mesh(name={self.name!r}, triangles={len(self.triangles)}, "
                f"vertices={len(self.vertices)}{moving})")


def _name_of(path: Path) -> str:
    stem = "".join(c if (c.isalnum() or c == "_") else "_" for c in path.stem)
    return stem if stem.isidentifier() else f"mesh_{stem}"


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


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return value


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
        ``material``, ``name`` of :class:`Mesh`.
    """
    r, h = _positive("radius", radius), _positive("length", length)
    n = _segments(segments)
    if isinstance(rings, bool) or not isinstance(rings, (int, np.integer)) or rings < 1:
        raise ValueError(f"rings must be an integer >= 1, got {rings!r}")
    u, w, a = _frame(axis)
    c = _vector("center", center)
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
    places the axis.
    """
    rt, ro, h = (_positive("top_radius", top_radius), _positive("orifice_radius", orifice_radius),
                 _positive("height", height))
    if ro >= rt:
        raise ValueError(f"orifice_radius {ro} must be smaller than top_radius {rt}")
    n = _segments(segments)
    if isinstance(rings, bool) or not isinstance(rings, (int, np.integer)) or rings < 1:
        raise ValueError(f"rings must be an integer >= 1, got {rings!r}")
    wall_height = float(wall_height)
    if not (math.isfinite(wall_height) and wall_height >= 0.0):
        raise ValueError(f"wall_height must be >= 0, got {wall_height!r}")
    cx, cy = (float(c) for c in center)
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
    """
    sx, sy = (_positive("size", s) for s in size)
    hx, hy = (_positive("hole", s) for s in hole)
    ox, oy = (float(c) for c in hole_center)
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
