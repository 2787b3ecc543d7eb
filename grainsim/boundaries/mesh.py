"""Triangle-mesh walls: geometry, validation, files, generated shapes and prescribed motion.

A :class:`Mesh` is a rigid surface of triangles (hoppers, chutes, drums) that
particles collide with (physics in :mod:`grainsim.physics.triangles`).  It is
built from arrays, read from any surface file :mod:`meshio` reads (STL ASCII
and binary, OBJ, PLY, VTK, ...) with :meth:`Mesh.from_file` (polygons split
into triangles by a fan from their first vertex), written in the format a
suffix names with :meth:`Mesh.to_file`, or generated (:func:`cylinder`,
:func:`funnel`, :func:`plate_with_hole`).

Validation (``ValueError`` naming the triangle or vertex): an empty mesh,
non-finite vertices, indices out of range, degenerate triangles (a
repeated vertex, or area below ``1e-12`` times the squared longest edge: a
needle or a collinear triple), and coordinates spanning more than
:data:`MAX_EXTENT` (the geometry's fourth powers of lengths would overflow).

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
#: Largest bounding-box diagonal (m) of a mesh: the triangle geometry forms lengths to the
#: fourth power (the barycentric determinant), which must stay finite in float64.
MAX_EXTENT = 1e76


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
        # Cells of size ``tolerance``; where the coordinates are so large (or the tolerance
        # so small) that the cell numbers would not fit an int64, larger cells (any size
        # >= tolerance finds the same pairs).
        cell = max(tolerance, float(np.max(np.abs(pts))) * 2.0 ** -50)
        keys = np.floor(pts / cell).astype(np.int64)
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
        triangle (naming it), coordinates too large (spanning more than
        :data:`MAX_EXTENT`), bad ``merge_tolerance``, material or name.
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
        with np.errstate(over="ignore", invalid="ignore"):
            diagonal = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
        if not diagonal <= MAX_EXTENT:
            raise ValueError(
                f"{label}: coordinates too large for float64 geometry: the vertices span "
                f"{float(np.max(used.max(axis=0) - used.min(axis=0))):.3g} m (largest "
                f"|coordinate| {float(np.max(np.abs(used))):.3g} m) and the triangle "
                f"geometry needs lengths to the fourth power, which overflow above "
                f"{MAX_EXTENT:.3g} m; give the coordinates in metres (scale=1e-3 for a file "
                f"in mm)")
        if merge_tolerance is None:
            merge_tolerance = MERGE_TOLERANCE * diagonal
        try:
            merge_tolerance = float(merge_tolerance)
        except (TypeError, ValueError):
            raise ValueError(f"{label}: merge_tolerance must be a number, got "
                             f"{merge_tolerance!r}") from None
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

        The surface is the file's 2-D cells: triangles as they are, quads and
        other polygons split into triangles by a fan from each polygon's first
        vertex, ``(p0, p1, p2), (p0, p2, p3), ...`` (exact for a convex polygon;
        a non-convex one is refused).  Points, lines and volume cells (the
        vertex, line and tetra cells a Gmsh file holds besides its surface)
        are not walls and are skipped; higher-order surface cells
        (``triangle6``, ``quad8``, ...) are refused.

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
            Naming the file: missing, a directory, unreadable (with meshio's
            reason), a truncated binary STL, no surface cells, a cell type it
            cannot use, a non-convex polygon, or bad geometry.
        """
        path = Path(path)
        scale = _positive("scale", scale)
        where = f"mesh file {str(path)!r}"
        if path.is_dir():
            raise ValueError(f"{where} is a directory, not a mesh file")
        if not path.exists():
            raise ValueError(f"{where} does not exist")
        if not path.is_file():
            raise ValueError(f"{where} is not a regular file")
        data = _read_meshio(path, where)
        try:
            triangles = _surface_triangles(data, where)
            return cls(np.asarray(data.points, dtype=np.float64)[:, :3] * scale, triangles,
                       material=material, name=name if name is not None else _name_of(path),
                       merge_tolerance=merge_tolerance)
        except ValueError as error:
            text = str(error)
            raise ValueError(text if text.startswith(where) else f"{where}: {text}") from None

    def to_file(self, path: str | Path, *, binary: bool = True, t: float = 0.0) -> Path:
        """Write the mesh (its position at time ``t``) in the format its suffix names.

        Parameters
        ----------
        path : str or Path
            ``.stl``, ``.ply``, ``.vtu``, ``.vtk`` (binary or ASCII), ``.obj`` or
            ``.off`` (ASCII only: ``binary`` does not apply), written by
            :mod:`meshio`; :meth:`from_file` reads each back.
        binary : bool
            Binary or ASCII, for the formats that have both.
        t : float
            Time (s) of the position written, for a moving mesh.

        Returns
        -------
        Path

        Raises
        ------
        ValueError
            Another suffix (or none), before anything is written.
        """
        import meshio

        path = Path(path)
        fmt = WRITE_FORMATS.get(path.suffix.lower())
        if fmt is None:
            raise ValueError(f"cannot write mesh file {str(path)!r}: the suffix "
                             f"{path.suffix!r} names no format Mesh.to_file writes; give "
                             f"one of {', '.join(WRITE_FORMATS)}")
        mesh = meshio.Mesh(self.vertices_at(t), [("triangle", self.triangles)])
        options = {"binary": bool(binary)} if fmt in ("stl", "ply", "vtk", "vtu") else {}
        meshio.write(path, mesh, file_format=fmt, **options)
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
        omega = _number("angular_velocity", angular_velocity)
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


#: File suffixes :meth:`Mesh.to_file` writes and their meshio formats.
WRITE_FORMATS = {".stl": "stl", ".ply": "ply", ".vtu": "vtu", ".vtk": "vtk", ".obj": "obj",
                 ".off": "off"}


def _check_stl(path: Path, where: str) -> None:
    """Refuse a binary STL whose size disagrees with its triangle count (truncated).

    meshio takes a file whose size is not ``84 + 50 n`` (``n``: the count in
    bytes 80-84) for ASCII; a binary file cut short then fails as text.  Text
    here: the first 4 KiB hold no NUL byte and are valid UTF-8 (a solid's name
    may not be ASCII).
    """
    import codecs

    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(4096)
    try:
        codecs.getincrementaldecoder("utf-8")().decode(head, final=False)
        text = b"\0" not in head
    except UnicodeDecodeError:
        text = False
    if text:
        return  # ASCII STL: meshio's text reader says what is wrong with it
    if size < 84:
        raise ValueError(f"{where} is not an ASCII STL and is too short ({size} bytes) for a "
                         f"binary STL (an 80-byte header and a 4-byte triangle count)")
    count = int.from_bytes(head[80:84], "little")
    expected = 84 + 50 * count
    if size != expected:
        raise ValueError(f"{where} is a truncated or corrupt binary STL: its header gives "
                         f"{count} triangles, 84 + 50 x {count} = {expected} bytes, but the "
                         f"file has {size} bytes")


def _check_off(path: Path, where: str) -> None:
    """meshio (5.3) loops for ever on an OFF file that ends after its ``OFF`` line."""
    with open(path, "rb") as f:
        lines = f.read().decode("utf-8", "replace").splitlines()
    if lines and lines[0].strip() == "OFF" and not any(
            line.strip() and not line.strip().startswith("#") for line in lines[1:]):
        raise ValueError(f"{where} could not be read: it ends after its OFF header (no "
                         f"vertex and face counts)")


def _read_meshio(path: Path, where: str) -> Any:
    """``meshio.read(path)``, every failure a ``ValueError`` naming the file and the reason.

    meshio prints a reader's ``ReadError`` and its own "Couldn't read file" line,
    then calls ``sys.exit(1)``; other readers raise whatever the bad bytes
    caused.  Its output is captured (the reason goes into the error; on success
    it is passed on unchanged), as are Python warnings (re-issued on success).
    The overflow ``RuntimeWarning`` of meshio's STL reader (it multiplies the
    would-be binary triangle count of every ASCII file in uint32) is not
    raised: NumPy's overflow reports are off for STL reads.  Capturing swaps
    ``sys.stdout`` and ``sys.stderr`` for the read: not for threads printing
    meanwhile.
    """
    import contextlib
    import io
    import sys
    import warnings

    import meshio

    suffix = path.suffix.lower()
    if suffix == ".stl":
        _check_stl(path, where)
    elif suffix == ".off":
        _check_off(path, where)
    captured = io.StringIO()
    errstate = np.errstate(over="ignore") if suffix == ".stl" else contextlib.nullcontext()
    failure: str | None = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured), \
                    errstate:
                data = meshio.read(path)
        except (Exception, SystemExit) as error:  # noqa: BLE001 - meshio raises anything
            said = [line.strip() for line in captured.getvalue().splitlines()
                    if line.strip() and not line.strip().startswith("Error: Couldn't read")]
            if not isinstance(error, SystemExit) and str(error):
                said.append(str(error))
            elif not isinstance(error, SystemExit):
                said.append(type(error).__name__)
            formats = meshio.extension_to_filetypes.get(suffix, [])
            failure = "; ".join(said) or (f"meshio found no valid {' or '.join(formats)} data"
                                          if formats else "meshio gave no reason")
    if failure is not None:
        raise ValueError(f"{where} could not be read: {failure}")
    if captured.getvalue():
        sys.stderr.write(captured.getvalue())
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    return data


#: meshio cell types that are not surfaces (points, curves, volumes): skipped on reading.
_NOT_SURFACES = ("vertex", "line", "tetra", "hexahedron", "wedge", "pyramid", "polyhedron")


def _surface_triangles(data: Any, where: str) -> np.ndarray:
    """The (T, 3) triangles of a meshio mesh: triangles, and polygons split by a fan."""
    points = np.asarray(data.points, dtype=np.float64)[:, :3]
    blocks: list[np.ndarray] = []
    refused: list[str] = []
    skipped: list[str] = []
    for block in data.cells:
        kind = block.type
        if kind == "triangle":
            blocks.append(np.asarray(block.data).reshape(-1, 3))
        elif kind in ("quad", "polygon"):
            cells = block.data
            if isinstance(cells, np.ndarray) and cells.ndim == 2:
                groups = [np.asarray(cells)]
            else:  # ragged: one array per cell
                groups = [np.asarray(c).reshape(1, -1) for c in cells]
            for g in groups:
                blocks.append(_fan(points, g, kind, where))
        elif kind.startswith(_NOT_SURFACES):
            skipped.append(kind)
        else:
            refused.append(f"{kind} ({len(block.data)})")
    if refused:
        raise ValueError(f"{where} holds cells that are not flat triangles or polygons: "
                         f"{', '.join(refused)}; grainsim reads triangle, quad and polygon "
                         f"cells (give the surface as those)")
    if not blocks:
        kinds = sorted(set(skipped))
        raise ValueError(f"{where} holds no triangles" + (
            f" or polygons (only {', '.join(kinds)} cells)" if kinds else ""))
    return np.concatenate(blocks)


def _fan(points: np.ndarray, cells: np.ndarray, kind: str, where: str) -> np.ndarray:
    """Polygons (m, n) split into m (n - 2) triangles by a fan from each first vertex.

    Refuses a non-convex polygon (a reflex corner in the plane of its Newell
    normal), which a fan would cover wrongly.
    """
    cells = np.asarray(cells, dtype=np.int64)
    m, n = cells.shape
    if n < 3:
        raise ValueError(f"{where}: a {kind} cell has {n} vertices (fewer than 3)")
    if cells.min() < 0 or cells.max() >= len(points):
        bad = int(np.flatnonzero(((cells < 0) | (cells >= len(points))).any(axis=1))[0])
        raise ValueError(f"{where}: {kind} cell {bad} has a vertex index outside "
                         f"[0, {len(points)}): {cells[bad].tolist()}")
    if n > 3:
        p = points[cells]                                 # (m, n, 3)
        nxt = np.roll(p, -1, axis=1)
        normal = np.cross(p, nxt).sum(axis=1)             # Newell's normal, (m, 3)
        e = nxt - p                                       # edge i: p_i -> p_i+1
        turn = np.cross(e, np.roll(e, -1, axis=1))        # at corner i + 1
        dot = np.einsum("mij,mj->mi", turn, normal)
        size = np.linalg.norm(turn, axis=2) * np.linalg.norm(normal, axis=1)[:, None]
        reflex = (dot < -1e-9 * size).any(axis=1)
        if reflex.any():
            bad = int(np.flatnonzero(reflex)[0])
            raise ValueError(f"{where}: {kind} cell {bad} (vertices {cells[bad].tolist()}) is "
                             f"not convex; grainsim splits polygons by a fan from the first "
                             f"vertex, right for convex ones only: triangulate it first")
    k = np.arange(1, n - 1)
    tris = np.stack([np.repeat(cells[:, :1], n - 2, axis=1), cells[:, k], cells[:, k + 1]],
                    axis=2)
    return tris.reshape(-1, 3)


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


def _number(name: str, value: Any) -> float:
    """``value`` as a finite float, or a ``ValueError`` naming ``name``."""
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return number


def _positive(name: str, value: Any) -> float:
    """``value`` as a positive finite float, or a ``ValueError`` naming ``name``."""
    number = _number(name, value)
    if not number > 0.0:
        raise ValueError(f"{name} must be positive and finite, got {number!r}")
    return number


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
