"""Sphere–triangle contacts in a Simulation: one contact on a triangulated plane, moving
meshes, springs carried across triangles and restarts, and the grid search against brute force.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import grainsim
from grainsim.boundaries.mesh import Mesh, cylinder
from grainsim.boundaries.mesh_walls import _Geometry
from grainsim.contact.triangles import TriangleGrid, brute_candidates

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)
R = 1e-3
L = 0.012
N_GRID = 6
CELL = L / N_GRID


def square_grid(n: int, size: float, z: float = 0.0, name: str | None = None) -> Mesh:
    """A flat n x n grid of squares, each split into two triangles (valence-6 vertices)."""
    xs = np.linspace(0.0, size, n + 1)
    v = np.array([[x, y, z] for y in xs for x in xs])
    t = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            t += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    return Mesh(v, np.array(t), name=name)


def on_plane(x, y, velocity=(0.0, 0.0, 0.0), spin=(0.0, 0.0, 0.0), walls=(), mesh=True,
             skin=None, material=MAT, model="hertz"):
    meshes = [square_grid(N_GRID, L, name="floor")] if mesh else []
    return grainsim.Simulation.from_arrays([[x, y, R]], [R], [velocity], [spin],
                                           box=([0, 0, 0], [L, L, L]), walls=walls,
                                           material=material, meshes=meshes, skin=skin,
                                           model=model)


@pytest.mark.parametrize("where", ["face", "edge", "diagonal edge", "vertex"])
def test_resting_sphere_loads_plane_with_its_weight(where):
    # Grid point (3, 3) is shared by 6 triangles; x = 3 CELL is an edge between squares,
    # x = y a diagonal edge inside a square.
    x, y = {"face": (3.37 * CELL, 3.11 * CELL), "edge": (3 * CELL, 3.4 * CELL),
            "diagonal edge": (3.4 * CELL, 3.4 * CELL), "vertex": (3 * CELL, 3 * CELL)}[where]
    sim = on_plane(x, y)
    sim.run(6000)  # restitution 0.5: settled
    weight = float(sim.masses[0]) * 9.81
    got = sim.mesh_forces()["floor"]
    assert got["contacts"] == 1
    assert abs(got["force"][2] + weight) <= 1e-3 * weight
    assert np.abs(got["force"][:2]).max() <= 1e-9 * weight
    assert abs(np.linalg.norm(sim.velocities)) < 1e-6
    # The same as the plane wall z = 0: the face contact is the wall formula.
    wall = on_plane(x, y, walls=("z-",), mesh=False)
    wall.run(6000)
    np.testing.assert_array_equal(sim.positions, wall.positions)


@pytest.mark.parametrize("spin", [1.0, 0.0])
def test_rolling_across_triangles_is_the_plane_wall(spin):
    # Rolling (spin = v / R) or sliding into rolling (friction at work, springs carried
    # from triangle to triangle): across ~20 triangles the trajectory is the plane wall's,
    # bit for bit: no bump at edges, one spring handed over at every crossing.
    v0 = 0.05
    args = dict(x=0.3 * CELL, y=2.3 * CELL, velocity=(v0, 0.3 * v0, 0.0),
                spin=(-0.3 * v0 / R * spin, v0 / R * spin, 0.0))
    sim = on_plane(**args)
    wall = on_plane(**args, walls=("z-",), mesh=False)
    steps = 24000
    sim.run(steps)
    wall.run(steps)
    travelled = sim.positions[0, 0] - 0.3 * CELL
    assert travelled > 3.5 * CELL  # crossed many triangles and edges
    np.testing.assert_array_equal(sim.positions, wall.positions)
    np.testing.assert_array_equal(sim.velocities, wall.velocities)
    np.testing.assert_array_equal(sim.angular_velocities, wall.angular_velocities)
    speed = np.linalg.norm(sim.velocities[0, :2])
    if spin:
        # The 1e-4 lost is the settling of the sphere released at z = R (the plane wall
        # loses the same bits); no loss at the ~20 edge crossings.
        assert abs(speed - math.hypot(v0, 0.3 * v0)) <= 2e-4 * v0


def test_hooke_on_triangles_is_the_hooke_plane_wall():
    # The hooke model's wall contact (full radius as lever arm, LAMMPS' convention) is the
    # same on a mesh face as on the plane wall, bit for bit, across edges too.
    hooke = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                              restitution=0.5, friction=0.5, normal_stiffness=200.0,
                              normal_damping=2000.0)
    v0 = 0.05
    args = dict(x=0.3 * CELL, y=2.3 * CELL, velocity=(v0, 0.3 * v0, 0.0),
                spin=(0.0, 0.5 * v0 / R, 0.0), material=hooke, model="hooke")
    sim = on_plane(**args)
    wall = on_plane(**args, walls=("z-",), mesh=False)
    sim.run(3000)
    wall.run(3000)
    assert sim.positions[0, 0] - 0.3 * CELL > CELL     # crossed edges
    np.testing.assert_array_equal(sim.positions, wall.positions)
    np.testing.assert_array_equal(sim.angular_velocities, wall.angular_velocities)


def test_translating_plane_is_galilean():
    # A sphere at rest on a plane moving at u equals a sphere moving at -u on a plane at rest.
    u = np.array([0.04, -0.01, 0.0])
    plane = square_grid(N_GRID, L, name="floor")
    box = ([-L, -L, 0], [2 * L, 2 * L, L])
    x = [[0.5 * L, 0.5 * L, R]]
    moving = grainsim.Simulation.from_arrays(x, [R], box=box, walls=(), material=MAT,
                                             meshes=[plane.translating(u)])
    still = grainsim.Simulation.from_arrays(x, [R], [-u], box=box, walls=(), material=MAT,
                                            meshes=[plane])
    moving.run(3000)
    still.run(3000)
    np.testing.assert_allclose(moving.velocities - u, still.velocities, atol=1e-9)
    np.testing.assert_allclose(moving.angular_velocities, still.angular_velocities,
                               rtol=1e-6, atol=1e-6)
    # Friction dragged the sphere along.
    assert moving.velocities[0] @ u > 0.1 * (u @ u)
    np.testing.assert_allclose(moving.mesh_vertices("floor"), plane.vertices + u * moving.time)


def drum_sim(n=40, omega=3.0, **options):
    drum = cylinder(0.02, 0.008, segments=40, name="drum").rotating((0, 0, 0), (0, 0, 1),
                                                                     omega)
    rng = np.random.default_rng(1)
    pts = []
    while len(pts) < n:
        # The lower part of the drum, just clear of its wall (within reach in a few ms).
        p = rng.uniform([-0.019, -0.019, -0.002], [0.019, -0.005, 0.002])
        if 0.0160 < np.hypot(p[0], p[1]) < 0.0188 and \
                all(np.linalg.norm(p - q) > 2.2 * R for q in pts):
            pts.append(p)
    falling = np.tile([0.0, -0.3, 0.0], (n, 1))  # towards the drum's lower wall
    return grainsim.Simulation.from_arrays(np.array(pts), np.full(n, R), falling,
                                           box=([-0.021, -0.021, -0.0041], [0.021, 0.021, 0.0041]),
                                           walls=(), material=MAT, meshes=[drum],
                                           gravity=(0.0, -9.81, 0.0), **options)


def test_resume_in_a_rotating_drum_is_bit_identical(tmp_path):
    straight = drum_sim().run(2000)
    first = drum_sim().run(1200)
    state = first.state_dict()
    assert state["mesh_contacts"].shape[0] > 0 and np.any(state["mesh_springs"] != 0)
    resumed = grainsim.Simulation.from_state_dict(state, **first.config()).run(800)
    path = tmp_path / "drum.npz"
    grainsim.save_checkpoint(path, first)
    loaded = grainsim.load_checkpoint(path).run(800)
    for other in (resumed, loaded):
        np.testing.assert_array_equal(other.positions, straight.positions)
        np.testing.assert_array_equal(other.angular_velocities, straight.angular_velocities)
        a, b = other.mesh_forces()["drum"], straight.mesh_forces()["drum"]
        np.testing.assert_array_equal(a["force"], b["force"])
        np.testing.assert_array_equal(a["torque"], b["torque"])
        s1, s2 = other.state_dict(), straight.state_dict()
        np.testing.assert_array_equal(s1["mesh_springs"], s2["mesh_springs"])
        np.testing.assert_array_equal(s1["mesh_contacts"], s2["mesh_contacts"])
    # The drum drags the bed round: the torque the bed exerts opposes the rotation.
    assert straight.mesh_forces()["drum"]["torque"][2] < 0.0
    np.testing.assert_array_equal(straight.mesh_forces()["drum"]["point"], [0.0, 0.0, 0.0])


def test_results_do_not_depend_on_skin_or_threads():
    base = drum_sim(skin=0.0).run(400)
    for options in ({"skin": 0.8 * R}, {"skin": 0.3 * R, "threads": 2}):
        other = drum_sim(**options).run(400)
        np.testing.assert_array_equal(other.positions, base.positions)
        np.testing.assert_array_equal(other.mesh_forces()["drum"]["force"],
                                      base.mesh_forces()["drum"]["force"])


def test_state_dict_mesh_keys_are_checked():
    sim = drum_sim(n=10).run(50)
    state = sim.state_dict()
    bad = dict(state)
    bad["mesh_contacts"] = state["mesh_contacts"][::-1].copy()
    if len(bad["mesh_contacts"]) > 1:
        with pytest.raises(ValueError, match="mesh_contacts"):
            grainsim.Simulation.from_state_dict(bad, **sim.config())
    bad = dict(state)
    bad["mesh_reference"] = state["mesh_reference"][:-1]
    with pytest.raises(ValueError, match="mesh_reference"):
        grainsim.Simulation.from_state_dict(bad, **sim.config())


# ---- the grid search against brute force ---------------------------------------------------
def _random_mesh(rng, count, size):
    centres = rng.uniform(0.0, 1.0, (count, 3))
    corners = centres[:, None, :] + rng.normal(0.0, size, (count, 3, 3))
    return corners.reshape(-1, 3), np.arange(3 * count).reshape(count, 3)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 32 - 1), tri_size=st.sampled_from([0.005, 0.05, 0.4]),
       radius=st.sampled_from([0.002, 0.03, 0.2]), margin=st.sampled_from([0.0, 0.01]),
       cell=st.sampled_from([0.01, 0.1, 1.0]))
def test_grid_candidates_equal_brute_force(seed, tri_size, radius, margin, cell):
    rng = np.random.default_rng(seed)
    vertices, triangles = _random_mesh(rng, int(rng.integers(1, 60)), tri_size)
    geometry = _Geometry(np.ascontiguousarray(vertices), triangles)
    n = int(rng.integers(1, 200))
    positions = rng.uniform(-0.2, 1.2, (n, 3))
    radii = radius * rng.uniform(0.5, 1.0, n)
    active = rng.random(n) < 0.9
    grid = TriangleGrid(cell)
    grid.bin(geometry.lo, geometry.hi)
    start, tri = grid.search(positions, radii, active, margin, geometry.x, geometry.n,
                             geometry.bary, geometry.lo, geometry.hi, geometry.slack)
    b_start, b_tri = brute_candidates(positions, radii, active, margin, geometry.x,
                                      geometry.n, geometry.bary, geometry.slack)
    np.testing.assert_array_equal(start, b_start)
    np.testing.assert_array_equal(tri, b_tri)


def test_log_has_columns_per_mesh(tmp_path):
    sim = on_plane(3.37 * CELL, 3.11 * CELL)
    log = sim.add_writer(grainsim.LogWriter(tmp_path / "log.csv"), 2000)
    sim.run(6000)
    header, *rows = log.text.strip().split("\n")
    columns = header.split(",")
    for what in ("fx", "fy", "fz", "tx", "ty", "tz", "contacts"):
        assert f"mesh_floor_{what}" in columns
    last = dict(zip(columns, rows[-1].split(",")))
    weight = float(sim.masses[0]) * 9.81
    assert abs(float(last["mesh_floor_fz"]) + weight) <= 1e-3 * weight
    assert last["mesh_floor_contacts"] == "1"
    assert "seconds_meshes" in columns


def test_curved_surfaces_convex_one_contact_concave_two():
    # Outside a horizontal cylinder (convex), resting on a crease between two facets:
    # the shared edge is active on one side only, one contact.  Inside it (concave) over
    # a crease, both facets touch (as in LIGGGHTS: 5.6 degrees is not coplanar); the
    # weight is carried either way.
    drum = cylinder(0.01, 0.006, segments=64, axis=(0, 1, 0), name="pipe")
    apothem = 0.01 * math.cos(math.pi / 64)
    phi = 2 * math.pi * 16 / 64  # vertex column 16 sits at the top (z = +0.01)
    crease = 0.01 * np.array([math.cos(phi), 0.0, math.sin(phi)])
    for outside, z_sign in ((True, 1.0), (False, -1.0)):
        centre = z_sign * (np.abs(crease) + np.array([0.0, 0.0, R]) * (1 if outside else -1))
        box = ([-0.013, -0.004, -0.013], [0.013, 0.004, 0.013])
        sim = grainsim.Simulation.from_arrays([centre], [R], box=box, walls=(), material=MAT,
                                              meshes=[drum])
        sim.run(8000)
        got = sim.mesh_forces()["pipe"]
        weight = float(sim.masses[0]) * 9.81
        assert abs(got["force"][2] + weight) <= 1e-3 * weight
        assert got["contacts"] == (1 if outside else 2)
        assert abs(np.hypot(*sim.positions[0, [0, 2]]) - (apothem + (R if outside else -R))) \
            < 0.05 * R


def test_triangles_are_binned_again_only_when_the_mesh_moved_half_the_skin():
    skin = 0.4 * R
    still = drum_sim(omega=0.0, skin=skin).run(600)
    assert still.engine.meshes.grid.builds == 1  # particle rebuilds reuse the bins
    sim = drum_sim(omega=3.0, skin=skin).run(600)
    # Rim speed 0.06 m/s; 600 steps of 1.3e-5 s move it 0.47 mm = 2.3 half skins.
    travel = 3.0 * 0.02 * sim.time
    assert sim.engine.meshes.grid.builds == 1 + int(travel / (0.5 * skin))


def test_energy_counts_mesh_springs_and_survives_a_resume():
    sim = drum_sim().run(1200)
    walls = sim.engine.meshes
    assert np.any(walls.result[:, 6] == 1.0)
    energy = sim.energy()
    again = grainsim.Simulation.from_state_dict(sim.state_dict(), **sim.config())
    assert again.energy() == energy
    # Without the meshes' term the elastic energy would be the pairs' alone.
    engine = sim.engine
    pairs_only = energy["elastic"] - walls.elastic_energy(
        engine.particles, engine.model_code, engine.props, sim.time,
        engine.particles.internal_index())
    assert pairs_only < energy["elastic"]
