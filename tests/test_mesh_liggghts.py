"""Triangle-mesh walls against the real peer, LIGGGHTS 3.8 (``fix mesh/surface`` + ``wall/gran``).

Oblique frictional impacts of spheres on a triangle's face, on a convex edge
(a roof ridge), on a vertex (a pyramid's apex), and on a plate rotating in its
own plane (``fix move/mesh ... rotate``: the wall velocity at the contact point
enters the contact), some spheres spinning before impact.  The test writes the
meshes as ASCII STL (exact doubles), runs all impacts at once in one LIGGGHTS
run and one grainsim run reading the same files, and compares final velocities
and spins: within 1e-6 of the impact speed (``speed / R`` for spins), far inside
the issue's 1 %; the observed difference is ~3e-15 (the digits LIGGGHTS prints).
The test also checks that the edge and vertex shots first touch an edge and a
corner (the feature LIGGGHTS' activity flags leave active there).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from peers import (
    LIGGGHTS,
    NEEDS_LIGGGHTS,
    deck_header,
    final_state,
    liggghts_hertz_materials,
    print_final_state,
    run_deck,
    write_spheres,
)

import grainsim
from grainsim.boundaries.mesh import Mesh

pytestmark = NEEDS_LIGGGHTS

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)
R = 1e-3
SPEED = 1.0
DT = 5e-7
STEPS = 2400
OMEGA = 100.0  # rad/s, the rotating plate
GAP = 0.005 * R


def static_mesh() -> tuple[Mesh, list]:
    """A floor piece (faces), a roof ridge along y (edges) and a pyramid (vertex), apart."""
    v, t = [], []

    def add(points, tris):
        base = len(v)
        v.extend(points)
        t.extend([[base + a, base + b, base + c] for a, b, c in tris])

    # Face: one large triangle in z = 0 around x in [0, 0.03].
    add([[-0.005, -0.01, 0.0], [0.035, -0.01, 0.0], [0.015, 0.02, 0.0]], [(0, 1, 2)])
    # Edge: ridge from (x0, -0.01, h) to (x0, 0.01, h), slopes of 45 degrees down to z = 0.
    x0, h = 0.05, 0.004
    add([[x0, -0.01, h], [x0, 0.01, h], [x0 - h, -0.01, 0.0], [x0 - h, 0.01, 0.0],
         [x0 + h, -0.01, 0.0], [x0 + h, 0.01, 0.0]], [(0, 2, 3), (0, 3, 1), (0, 1, 5), (0, 5, 4)])
    # Vertex: pyramid apex at (x1, 0, h) over a square base of half-width h.
    x1 = 0.07
    add([[x1, 0.0, h], [x1 - h, -h, 0.0], [x1 + h, -h, 0.0], [x1 + h, h, 0.0], [x1 - h, h, 0.0]],
        [(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 1)])
    return Mesh(np.array(v), np.array(t), name="cad"), [x0, h, x1]


def plate_mesh() -> tuple[Mesh, np.ndarray]:
    c = np.array([0.1, 0.0, 0.0])
    a = 0.008
    v = c + np.array([[-a, -a, 0.0], [a, -a, 0.0], [a, a, 0.0], [-a, a, 0.0]])
    return Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), name="plate"), c


def scene():
    """Sphere centres, velocities and spins; each hits one feature."""
    _, (x0, h, x1) = static_mesh()
    _, centre = plate_mesh()
    x, v, w = [], [], []

    def shot(point, normal, angle, spin, along=(1.0, 0.0, 0.0)):
        n = np.asarray(normal, float) / np.linalg.norm(normal)
        a = math.radians(angle)
        tang = np.asarray(along, float)
        tang = tang - (tang @ n) * n
        tang /= np.linalg.norm(tang)
        x.append(np.asarray(point, float) + (R + GAP) * n)
        v.append(SPEED * (-math.cos(a) * n + math.sin(a) * tang))
        w.append(np.array([0.0, spin * SPEED / R, 0.0]))

    for k, (angle, spin) in enumerate([(0.0, 0.0), (20.0, 0.0), (45.0, 0.0), (60.0, -0.5)]):
        shot([0.002 + 0.007 * k, -0.002, 0.0], [0, 0, 1], angle, spin)           # face
    for k, (angle, spin) in enumerate([(10.0, 0.0), (25.0, -0.5)]):
        shot([x0, -0.005 + 0.008 * k, h], [0, 0, 1], angle, spin, along=(0.3, 1.0, 0.0))  # edge
    shot([x1, 0.0, h], [0, 0, 1], 15.0, 0.0, along=(1.0, 0.4, 0.0))               # vertex
    for offset, angle, spin in (([0.004, -0.002, 0.0], 0.0, 0.0),
                                ([-0.003, 0.004, 0.0], 30.0, 0.5)):
        shot(centre + offset, [0, 0, 1], angle, spin)                              # rotating
    return np.array(x), np.array(v), np.array(w)


def run_liggghts(workdir: Path, x, v, w, lo, hi):
    n = len(x)
    write_spheres(workdir / "data.in", x, v, w, R, MAT.density, lo, hi)
    _, centre = plate_mesh()
    head = deck_header(0.2 * R) + liggghts_hertz_materials(MAT)
    deck = f"""{head}pair_style gran model hertz tangential history
pair_coeff * *
timestep {DT!r}
fix cad all mesh/surface file cad.stl type 1
fix plate all mesh/surface file plate.stl type 1
fix walls all wall/gran model hertz tangential history mesh n_meshes 2 meshes cad plate
fix spin all move/mesh mesh plate rotate origin {float(centre[0])!r} {float(centre[1])!r} {float(centre[2])!r} axis 0 0 1 period {2 * math.pi / OMEGA!r}
fix integr all nve/sphere
run {STEPS}
"""  # noqa: E501
    data = final_state(run_deck(LIGGGHTS, workdir, deck + print_final_state(n)), n)
    return data[:, :3], data[:, 3:]

def test_mesh_impacts_match_liggghts(tmp_path):
    cad, _ = static_mesh()
    plate, centre = plate_mesh()
    cad.to_file(tmp_path / "cad.stl", binary=False)
    plate.to_file(tmp_path / "plate.stl", binary=False)
    x, v, w = scene()
    lo = np.array([-0.01, -0.02, -0.002])
    hi = np.array([0.12, 0.02, 0.01])
    v_ref, w_ref = run_liggghts(tmp_path, x, v, w, lo, hi)

    meshes = [Mesh.from_file(tmp_path / "cad.stl", name="cad"),
              Mesh.from_file(tmp_path / "plate.stl", name="plate").rotating(
                  centre, (0, 0, 1), OMEGA)]
    sim = grainsim.Simulation.from_arrays(x, np.full(len(x), R), v, w, box=(lo, hi), walls=(),
                                          material=MAT, model="hertz", dt=DT,
                                          gravity=(0.0, 0.0, 0.0), skin=0.2 * R,
                                          meshes=meshes)
    # The edge and vertex shots really touch an edge or a corner (status 2) first.
    features = np.zeros(len(x), np.int64)
    for _ in range(STEPS):
        sim.run(1)
        walls = sim.engine.meshes
        status = walls.result[:, 6] == 1.0
        owner = walls.candidate_owners()
        tri = walls.cand_tri
        for i in np.flatnonzero(features == 0):
            mine = status & (owner == i)
            if mine.any():
                feature = _feature_of(walls, sim, i, tri[mine][0])
                features[i] = feature
    np.testing.assert_array_equal(features, [1, 1, 1, 1, 2, 2, 3, 1, 1])
    assert sim.n_active == len(x)
    # Every impact is over and changed the motion; the rotating plate dragged its spheres.
    assert all(m["contacts"] == 0 for m in sim.mesh_forces().values())
    assert np.all(np.linalg.norm(v_ref - v, axis=1) > 0.1 * SPEED)
    assert np.all(np.abs(v_ref[-2:, :2] - v[-2:, :2]).max(axis=1) > 0.01 * SPEED)
    dv = np.abs(sim.velocities - v_ref).max(axis=1) / SPEED
    dw = np.abs(sim.angular_velocities - w_ref).max(axis=1) * R / SPEED
    print("largest differences: velocity", dv.max(), "spin", dw.max())
    assert dv.max() <= 1e-6, dv
    assert dw.max() <= 1e-6, dw


def _feature_of(walls, sim, i, t):
    """1 face, 2 edge, 3 corner: where particle ``i`` touches triangle ``t`` now."""
    from grainsim.physics.triangles import closest_point

    g = walls.geometry
    p = sim.positions[i]
    feature = closest_point.py_func(t, p[0], p[1], p[2], g.x, g.n, g.bary)[0]
    return 1 if feature == 0 else (2 if feature < 4 else 3)
