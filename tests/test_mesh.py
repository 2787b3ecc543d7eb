"""grainsim.Mesh: validation, vertex merging, files, generated shapes, motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

import grainsim
from grainsim.boundaries.mesh import Mesh, cylinder, funnel, plate_with_hole
from grainsim.physics.triangles import feature_flags


def square_grid(n: int, size: float, z: float = 0.0) -> Mesh:
    """A flat n x n grid of squares, each split into two triangles (valence-6 vertices)."""
    xs = np.linspace(0.0, size, n + 1)
    v = np.array([[x, y, z] for y in xs for x in xs])
    t = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            t += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    return Mesh(v, np.array(t))


def test_validation_names_the_triangle():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]])
    with pytest.raises(ValueError, match="empty"):
        Mesh(v, np.empty((0, 3), np.int64))
    with pytest.raises(ValueError, match="triangle 1 has a vertex index outside"):
        Mesh(v, [[0, 1, 2], [0, 1, 4]])
    with pytest.raises(ValueError, match="triangle 1 has a vertex index outside"):
        Mesh(v, [[0, 1, 2], [-1, 1, 2]])
    bad = v.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="vertex 2 is not finite"):
        Mesh(bad, [[0, 1, 2]])
    with pytest.raises(ValueError, match="triangle 1 is degenerate"):
        Mesh(v, [[0, 1, 2], [0, 1, 3]])  # collinear corners
    with pytest.raises(ValueError, match="triangle 0 is degenerate"):
        Mesh(v, [[0, 0, 2]])
    with pytest.raises(ValueError, match="shape"):
        Mesh(v, [[0, 1]])
    with pytest.raises(ValueError, match="name"):
        Mesh(v, [[0, 1, 2]], name="has space")


def test_duplicate_vertices_are_merged_within_tolerance():
    # Two triangles sharing an edge, stored as STL does (six corners), one copy off by 1e-12.
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0],
                  [1, 0, 0], [1 + 1e-12, 1, 0], [0, 1 + 1e-12, 0]])
    m = Mesh(v, [[0, 1, 2], [3, 4, 5]])
    assert len(m.vertices) == 4
    assert m.triangles.tolist() == [[0, 1, 2], [1, 3, 2]]
    # A tolerance below the offset keeps them apart.
    kept = Mesh(v, [[0, 1, 2], [3, 4, 5]], merge_tolerance=1e-14)
    assert len(kept.vertices) == 5
    # Vertices merged into one make a degenerate triangle: named.
    with pytest.raises(ValueError, match="triangle 0 is degenerate"):
        Mesh([[0.0, 0, 0], [1e-3, 0, 0], [0, 1, 0]], [[0, 1, 2]], merge_tolerance=0.01)


def test_merge_is_independent_of_cell_boundaries():
    tol = 1e-6
    rng = np.random.default_rng(3)
    base = rng.random((200, 3))
    near = base + rng.uniform(-0.4, 0.4, base.shape) * tol
    v = np.concatenate([base, near])
    t = np.array([[k, (k + 1) % 200, (k + 2) % 200] for k in range(200)]
                 + [[200 + k, 200 + (k + 1) % 200, 200 + (k + 2) % 200] for k in range(200)])
    m = Mesh(v, t, merge_tolerance=tol)
    assert len(m.vertices) == 200
    np.testing.assert_array_equal(m.triangles[:200], m.triangles[200:])


@pytest.mark.parametrize("binary", [True, False])
def test_stl_round_trip(tmp_path, binary):
    drum = cylinder(0.05, 0.02, segments=24, name="drum")
    path = drum.to_file(tmp_path / "drum.stl", binary=binary)
    again = Mesh.from_file(path, scale=2.0)
    assert again.name == "drum"
    assert len(again.triangles) == len(drum.triangles)
    assert len(again.vertices) == len(drum.vertices)  # corners merged back to shared ones
    # STL stores float32 coordinates.
    np.testing.assert_allclose(np.sort(again.vertices, axis=0),
                               np.sort(2.0 * drum.vertices, axis=0), atol=1e-7)


def test_from_file_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        Mesh.from_file(tmp_path / "none.stl")
    bad = tmp_path / "bad.stl"
    bad.write_text("solid x\nfacet nonsense\n")
    with pytest.raises(ValueError, match="bad.stl"):
        Mesh.from_file(bad)


def test_generated_shapes_are_closed_or_open_as_documented():
    def boundary_edges(m):
        e = np.sort(np.concatenate([m.triangles[:, [0, 1]], m.triangles[:, [1, 2]],
                                    m.triangles[:, [2, 0]]]), axis=1)
        _, counts = np.unique(e, axis=0, return_counts=True)
        return int(np.sum(counts == 1))

    drum = cylinder(0.1, 0.05, segments=32, rings=2)
    assert boundary_edges(drum) == 0  # closed
    assert len(drum.triangles) == 2 * 32 * 2 + 2 * 32
    hopper = funnel(0.1, 0.02, 0.1, segments=32, wall_height=0.05)
    assert boundary_edges(hopper) == 64  # the orifice and the top rim
    lo, hi = hopper.bounds
    assert math.isclose(hi[2] - lo[2], 0.15)
    r_min = np.min(np.hypot(hopper.vertices[:, 0], hopper.vertices[:, 1]))
    assert math.isclose(r_min, 0.02)
    plate = plate_with_hole((1.0, 0.5), (0.2, 0.1))
    assert len(plate.triangles) == 16
    a, b, c = (plate.vertices[plate.triangles[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    assert math.isclose(area, 0.5 - 0.02)
    with pytest.raises(ValueError, match="strictly inside"):
        plate_with_hole((1.0, 0.5), (0.2, 0.1), hole_center=(0.45, 0.0))
    with pytest.raises(ValueError, match="orifice_radius"):
        funnel(0.02, 0.05, 0.1)


def test_motion_closed_form():
    m = square_grid(2, 1.0)
    assert not m.moves
    spin = m.rotating((0.5, 0.5, 0.0), (0, 0, 2.0), math.pi)  # half a turn per second
    assert spin.moves and not m.moves  # a new mesh; the original is unchanged
    x = spin.vertices_at(1.0)
    np.testing.assert_allclose(x, np.array([1.0, 1.0, 0.0]) - m.vertices, atol=1e-15)
    both = spin.translating((0.0, 0.0, 1.0))
    np.testing.assert_allclose(both.vertices_at(1.0)[:, 2], 1.0)
    np.testing.assert_allclose(both.center_at(1.0), [0.5, 0.5, 1.0])
    with pytest.raises(ValueError, match="already rotates"):
        spin.rotating((0, 0, 0), (1, 0, 0), 1.0)
    with pytest.raises(ValueError, match="axis"):
        m.rotating((0, 0, 0), (0, 0, 0), 1.0)
    # to_dict / from_dict keep everything.
    again = Mesh.from_dict(both.to_dict())
    np.testing.assert_array_equal(again.vertices_at(0.3), both.vertices_at(0.3))


def test_feature_flags_follow_liggghts():
    plane = square_grid(3, 1.0)
    edge, corner = feature_flags(plane.vertices, plane.triangles)
    # Coplanar shared edges are inactive on both sides; the boundary edges are active.
    tri = plane.triangles
    e = np.sort(np.stack([tri, np.roll(tri, -1, axis=1)], axis=2), axis=2).reshape(-1, 2)
    _, inv, counts = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    shared = (counts[inv.reshape(-1)] == 2).reshape(-1, 3)
    assert not edge[shared].any()
    assert edge[~shared].all()
    # In a plane every corner has colinear edges (or none active): all inactive but the
    # outer corners of the square, where two boundary edges meet at a right angle.
    assert corner.sum() == 4
    # A convex crease: the edge is active on one side only (the larger index).
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    edge, corner = feature_flags(v, np.array([[0, 1, 2], [0, 3, 1]]))
    assert edge[0].tolist() == [False, True, True] and edge[1].tolist() == [True, True, True]
    assert corner[0].tolist() == [False, False, True]
    assert corner[1].tolist() == [True, True, True]


def test_simulation_rejects_bad_meshes():
    mat = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                            restitution=0.5, friction=0.5)
    box = ([0, 0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="not inside the box"):
        grainsim.Simulation.from_arrays([[0.5, 0.5, 0.5]], [0.01], box=box, material=mat,
                                        meshes=[square_grid(2, 2.0)])
    with pytest.raises(ValueError, match="overlaps mesh 'mesh0'"):
        grainsim.Simulation.from_arrays([[0.5, 0.5, 0.001]], [0.01], box=box, material=mat,
                                        meshes=[square_grid(2, 1.0)])
    with pytest.raises(ValueError, match="meshes\\[0\\] must be a grainsim.Mesh"):
        grainsim.Simulation.from_arrays([[0.5, 0.5, 0.5]], [0.01], box=box, material=mat,
                                        meshes=["drum.stl"])
    with pytest.raises(ValueError, match="names must differ"):
        grainsim.Simulation.from_arrays([[0.5, 0.5, 0.5]], [0.01], box=box, material=mat,
                                        meshes=[Mesh(square_grid(2, 1.0).vertices,
                                                     square_grid(2, 1.0).triangles, name="a"),
                                                Mesh(square_grid(2, 1.0).vertices,
                                                     square_grid(2, 1.0).triangles, name="a")])
