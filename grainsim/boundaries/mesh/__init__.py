"""Triangle-mesh walls: geometry, validation, files, generated shapes and prescribed motion.

Three modules, one concept each: :mod:`~grainsim.boundaries.mesh.surface` (the
:class:`Mesh`, its checks, vertex merging and motion),
:mod:`~grainsim.boundaries.mesh.files` (meshio reading and writing) and
:mod:`~grainsim.boundaries.mesh.shapes` (the generated shapes); every name is
here too.  ``grainsim.mesh`` is this package's public name.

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

from .files import WRITE_FORMATS
from .shapes import cylinder, funnel, plate_with_hole
from .surface import DEGENERATE, MAX_EXTENT, MERGE_TOLERANCE, Mesh, Motion, merge_vertices

__all__ = ["DEGENERATE", "MAX_EXTENT", "MERGE_TOLERANCE", "Mesh", "Motion", "WRITE_FORMATS",
           "cylinder", "funnel", "merge_vertices", "plate_with_hole"]
