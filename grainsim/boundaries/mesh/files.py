"""Mesh files: surfaces read with :mod:`meshio` (polygons fanned into triangles) and
written in the format a suffix names.  Used by :meth:`Mesh.from_file` and
:meth:`Mesh.to_file` (:mod:`grainsim.boundaries.mesh.surface`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["WRITE_FORMATS", "name_of", "read_surface", "write_surface"]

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


def name_of(path: Path) -> str:
    """A mesh name from a file name: its stem as an identifier."""
    stem = "".join(c if (c.isalnum() or c == "_") else "_" for c in path.stem)
    return stem if stem.isidentifier() else f"mesh_{stem}"


def read_surface(path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The points (P, 3) float64 and surface triangles (T, 3) int64 of a file meshio reads.

    Raises
    ------
    ValueError
        Naming ``where``: unreadable (meshio's reason), a truncated binary STL, no
        surface cells, a cell type it cannot use, a non-convex polygon.
    """
    data = _read_meshio(path, where)
    return np.asarray(data.points, dtype=np.float64)[:, :3], _surface_triangles(data, where)


def write_surface(path: Path, vertices: np.ndarray, triangles: np.ndarray,
                  binary: bool = True) -> Path:
    """Write triangles in the format ``path``'s suffix names (:data:`WRITE_FORMATS`).

    Raises
    ------
    ValueError
        Another suffix (or none), before anything is written.
    """
    import meshio

    fmt = WRITE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ValueError(f"cannot write mesh file {str(path)!r}: the suffix "
                         f"{path.suffix!r} names no format Mesh.to_file writes; give "
                         f"one of {', '.join(WRITE_FORMATS)}")
    mesh = meshio.Mesh(vertices, [("triangle", triangles)])
    options = {"binary": bool(binary)} if fmt in ("stl", "ply", "vtk", "vtu") else {}
    meshio.write(path, mesh, file_format=fmt, **options)
    return path
