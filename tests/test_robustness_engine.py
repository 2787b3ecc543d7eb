"""Hostile use of the engine (issue 23): per-particle structures that insertion, outlets,
reordering or a loaded state could leave short or stale, and bad input refused early."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from grainsim.mesh import plate_with_hole

import grainsim
from grainsim.physics.triangles import mesh_elastic_energy

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)
HOPPER_BOX = ((-0.02, -0.02, -0.02), (0.02, 0.02, 0.03))


def plate_and_insertion(**options):
    """An outlet plate at z = 0 and batches placed just above it (candidates at once)."""
    mesh = plate_with_hole((0.03, 0.03), (0.004, 0.004), name="plate")
    insertion = grainsim.Insertion(((-0.01, -0.01, 0.0011), (0.01, 0.01, 0.004)),
                                   rate=20000, radius=1e-3, every=100, seed=3,
                                   velocity=(0.0, 0.0, -0.5))
    return grainsim.Simulation.from_arrays(np.empty((0, 3)), np.empty(0), box=HOPPER_BOX,
                                           material=MAT, meshes=[mesh], insertions=[insertion],
                                           **options)


def test_mesh_candidates_grow_with_an_insertion_batch():
    # The candidate list is per particle: a batch must extend it, or energy() (so the
    # LogWriter) reads past its end in the kernel (a segfault in issue 23).
    sim = plate_and_insertion()
    for _ in range(3):
        sim.run(100)  # a batch after each 100 steps
        walls = sim.engine.meshes
        assert len(walls.cand_start) == sim.n + 1
        assert len(walls.candidate_owners()) == walls.cand_start[-1]
        assert np.any(walls.result[:, 6] == 1.0)  # mesh springs to count
        energy = sim.energy()
        again = grainsim.Simulation.from_state_dict(sim.state_dict(), **sim.config())
        assert again.energy() == energy
    sim.mesh_forces()
    sim.run(1)  # the next step searches the candidates of the new particles
    assert len(sim.engine.meshes.cand_start) == sim.n + 1


def test_a_short_mesh_candidate_list_is_refused_before_the_kernel():
    sim = plate_and_insertion().run(100)
    walls = sim.engine.meshes
    walls.cand_start = walls.cand_start[:-5]
    with pytest.raises(RuntimeError, match="mesh candidate list out of step"):
        sim.energy()


@pytest.mark.parametrize("model, fields, missing", [
    ("hooke", {"normal_damping": 2000.0}, "normal_stiffness"),
    ("hooke", {"normal_stiffness": 200.0}, "normal_damping"),
    ("linear", {"normal_stiffness": 200.0}, "tangential_stiffness"),
])
def test_a_mesh_material_without_the_models_fields_is_refused(model, fields, missing):
    # A hooke mesh without normal_stiffness exerted no force: particles fell through it.
    full = dict(normal_stiffness=200.0, normal_damping=2000.0, tangential_stiffness=100.0)
    particles = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                                  restitution=0.5, friction=0.5, **full)
    wall = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                             restitution=0.5, friction=0.5, **fields)
    mesh = plate_with_hole((0.03, 0.03), (0.004, 0.004), material=wall, name="plate")
    with pytest.raises(ValueError, match=rf"model='{model}' needs .* on mesh 'plate'.*"
                                         rf"lacks {missing}"):
        grainsim.Simulation.from_arrays([[0.0, 0.0, 0.01]], [1e-3], box=HOPPER_BOX,
                                        material=particles, meshes=[mesh], model=model)
    # With every field it builds.
    grainsim.Simulation.from_arrays([[0.0, 0.0, 0.01]], [1e-3], box=HOPPER_BOX,
                                    material=particles, model=model, meshes=[plate_with_hole(
                                        (0.03, 0.03), (0.004, 0.004), material=particles)])


def _square(size, z, name):
    v = np.array([[0.0, 0.0, z], [size, 0.0, z], [size, size, z], [0.0, size, z]])
    return grainsim.Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), name=name)


@pytest.mark.parametrize("speed", [400.0, 4000.0])
def test_a_sphere_through_a_mesh_in_one_step_is_an_error_as_through_a_wall(speed):
    # The plane wall sees the sphere beyond it (an overlap beyond max_overlap); a
    # triangle has no inner side, so a sphere moving more than 1.5 radii a step passed
    # through it silently.
    size, r = 0.012, 1e-3
    start = [[0.5 * size, 0.5 * size, 0.009]]
    wall = grainsim.Simulation.from_arrays(start, [r], [[0.0, 0.0, -speed]],
                                           box=([0, 0, 0.006], [size] * 3), walls=("z-",),
                                           material=MAT)
    with pytest.raises(grainsim.SimulationError, match="particle 0 has an overlap beyond"):
        wall.run(3)
    sim = grainsim.Simulation.from_arrays(start, [r], [[0.0, 0.0, -speed]],
                                          box=([0, 0, 0], [size] * 3), walls=(), material=MAT,
                                          meshes=[_square(size, 0.006, "floor")])
    with pytest.raises(grainsim.SimulationError,
                       match=r"step 1: particle 0 has passed through mesh 'floor' \(triangle "
                             r"[01]\) in one step .* too large\?\); the simulation keeps the "
                             r"state before this step") as info:
        sim.run(3)
    assert info.value.step == 1 and info.value.particle == 0
    assert sim.step_count == 0
    np.testing.assert_array_equal(sim.positions, start)


def test_a_fast_sphere_that_misses_the_mesh_runs_on():
    size, r = 0.012, 1e-3
    sim = grainsim.Simulation.from_arrays([[0.5 * size, 0.5 * size, 0.009],
                                           [0.5 * size, 0.5 * size, 0.003]], [r, r],
                                          [[0.0, 0.0, 100.0], [300.0, 0.0, 0.0]],
                                          box=([0, 0, 0], [size] * 3), walls=(), material=MAT,
                                          meshes=[_square(size, 0.006, "floor")])
    sim.run(3)  # up and away, and sideways under the mesh: both leave through open faces
    assert sim.n_active == 0
    assert [k for k in sim.removed().where] == ["z+", "x+"]


@pytest.mark.parametrize("region", [((0.05, -0.01, 0.0), (0.07, 0.01, 0.02)),
                                    ((-0.01, -0.01, 0.03), (0.01, 0.01, 0.05))])
def test_an_insertion_region_outside_the_box_is_refused(region):
    # It was accepted, and every batch only counted its particles as missed.
    def insertion():
        return grainsim.Insertion(region, rate=1000.0, radius=1e-3, name="feed")

    message = (r"insertion 'feed': its region lo=\[.*\] hi=\[.*\] lies outside the box "
               r"lo=\[-0\.02, -0\.02, -0\.02\] hi=\[0\.02, 0\.02, 0\.03\]")
    with pytest.raises(ValueError, match=message):
        grainsim.Simulation.from_arrays(np.empty((0, 3)), np.empty(0), box=HOPPER_BOX,
                                        material=MAT, insertions=[insertion()])
    sim = grainsim.Simulation.from_arrays([[0.0, 0.0, 0.0]], [1e-3], box=HOPPER_BOX,
                                          material=MAT)
    with pytest.raises(ValueError, match=message):
        sim.add_insertion(insertion())
    assert sim.insertions == ()


def test_a_frozen_particle_in_an_outlet_stays_put():
    # Frozen particles "never move": an outlet removed one silently.
    x = [[0.0, 0.0, 0.001], [0.005, 0.0, 0.004]]
    drain = grainsim.Outlet(((-0.01, -0.01, -0.02), (0.01, 0.01, 0.002)), name="drain")
    sim = grainsim.Simulation.from_arrays(x, [1e-3, 1e-3], [[0, 0, 0], [0, 0, -1.0]],
                                          box=HOPPER_BOX, material=MAT,
                                          frozen=[True, False], outlets=[drain])
    sim.run(300)
    assert sim.active.tolist() == [True, False]  # the moving one fell in and left
    assert sim.outlet_totals()["drain"]["count"] == 1
    assert sim.removed().ids.tolist() == [1]
    np.testing.assert_array_equal(sim.positions[0], x[0])
    again = grainsim.Simulation.from_state_dict(sim.state_dict(), **sim.config())
    assert again.run(10).active.tolist() == [True, False]


@pytest.mark.skipif(not numba.config.BOUNDSCHECK,
                    reason="only under NUMBA_BOUNDSCHECK=1 (the second test run of .ci/run)")
def test_bounds_checks_are_live():
    # Numba's on-disk cache does not key on NUMBA_BOUNDSCHECK: a kernel cached without
    # the checks would be reused, reading past the end silently.  .ci/run gives the
    # checked run its own cache; this fails if the engine's kernels are unchecked.  The
    # kernel is called with the engine's own argument types (no fresh specialisation),
    # a candidate list two rows short, as the insertion bug of issue 23 left it.
    sim = plate_and_insertion().run(100)
    walls = sim.engine.meshes
    assert len(walls.cand_tri) > 0
    g = walls.geometry
    p = sim.engine.particles
    short = np.ascontiguousarray(walls.cand_start[:-2])
    with pytest.raises(IndexError):
        mesh_elastic_energy(sim.engine.model_code, p.internal_index(), p["x"], p["radii"],
                            p["types"], p["active"], short, walls.cand_tri, g.x, g.n, g.bary,
                            walls.tri_mesh, walls.result, walls.props, walls.history)
