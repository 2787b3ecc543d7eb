"""Observables on the engine: contact forces, wall forces and torques, the Love–Weber stress."""

from __future__ import annotations

import numpy as np
import pytest

import grainsim
from grainsim.engine.observables import segment_fraction_inside

G = 9.81


def material(friction=0.5, restitution=0.1):
    return grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                             restitution=restitution, friction=friction)


@pytest.fixture(scope="module")
def bed_at_rest():
    """720 frictional spheres settled in a box (side walls frictional too)."""
    rng = np.random.default_rng(3)
    r0, spacing, shape = 1e-3, 2.2e-3, (12, 12, 5)
    index = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1)
    cells = index.reshape(-1, 3)
    x = (cells + 0.5) * spacing + rng.uniform(-0.05, 0.05, cells.shape) * r0
    radii = rng.uniform(0.9 * r0, r0, len(x))
    hi = [shape[0] * spacing, shape[1] * spacing, shape[2] * spacing + 2e-3]
    sim = grainsim.Simulation.from_arrays(x, radii, box=((0, 0, 0), hi),
                                          walls=("x-", "x+", "y-", "y+", "z-"),
                                          material=material())
    # Run until at rest (test_the_bed_is_at_rest), at most 60,000 steps: the last
    # spheres to stop roll along the floor, and when they stop depends on rounding.
    for _ in range(12):
        sim.run(5_000)
        if _at_rest(sim.energy()):
            break
    return sim, np.array(hi)


def _at_rest(energy):
    # Speeds of ~0.1 % of those a fall through the bed's height would give.
    return energy["kinetic"] + energy["rotational"] < 1e-5 * energy["potential"]


def test_the_bed_is_at_rest(bed_at_rest):
    sim, hi = bed_at_rest
    energy = sim.energy()
    assert _at_rest(energy), energy


def test_vertical_stress_at_the_base_is_the_weight_per_area(bed_at_rest):
    sim, hi = bed_at_rest
    weight = sim.masses.sum() * G
    area = hi[0] * hi[1]
    slab = ((0.0, 0.0, 0.0), (hi[0], hi[1], 0.5 * sim.radii.min()))
    stress = sim.stress(slab)
    assert stress.contact[2, 2] == pytest.approx(weight / area, rel=0.02)
    # Thinner than the smallest radius, the slab is crossed only by floor contacts, so its
    # stress is the floor's force per area (an identity of the segment weighting).
    floor = sim.wall_forces().by_wall()["z-"]
    assert stress.contact[2, 2] == pytest.approx(-floor[2] / area, rel=1e-9)
    assert np.all(stress.kinetic == 0.0)  # no centre lies in the slab
    assert stress.volume == pytest.approx(area * 0.5 * sim.radii.min())


def test_whole_box_stress_is_compressive_and_balances_gravity(bed_at_rest):
    sim, hi = bed_at_rest
    stress = sim.stress()
    assert stress.volume == pytest.approx(np.prod(hi))
    np.testing.assert_array_equal(stress.region, [[0, 0, 0], hi])
    # Static equilibrium: V sigma_zz = sum m g z (side-wall friction aside, ~1 % here).
    moment = np.sum(sim.masses * G * sim.positions[:, 2])
    assert stress.contact[2, 2] == pytest.approx(moment / stress.volume, rel=0.02)
    assert stress.contact[0, 0] > 0 and stress.contact[1, 1] > 0  # compression positive
    assert stress.pressure == pytest.approx(np.trace(stress.total) / 3)


def test_floor_carries_the_bed_and_torques_are_about_the_face_centre(bed_at_rest):
    sim, hi = bed_at_rest
    walls = sim.wall_forces()
    weight = sim.masses.sum() * G
    assert walls.walls == ("x-", "x+", "y-", "y+", "z-")
    floor = walls.walls.index("z-")
    assert -walls.force[floor, 2] == pytest.approx(weight, rel=0.02)
    np.testing.assert_array_equal(walls.centre[floor], [hi[0] / 2, hi[1] / 2, 0.0])
    assert walls.contacts[floor] >= 100
    assert walls.particle_contacts.shape == (sim.n,)
    assert walls.particle_contacts.sum() == walls.contacts.sum()
    # At rest the walls together hold the weight: the forces on them sum to (0, 0, -W).
    np.testing.assert_allclose(walls.force.sum(axis=0), [0.0, 0.0, -weight], rtol=0,
                               atol=5e-3 * weight)
    assert walls.force[0, 0] < 0 < walls.force[1, 0]  # side walls pushed outwards


def test_contact_forces_fields():
    x = np.array([[0.0, 0.0, 0.0], [1.9e-3, 0.2e-3, 0.0]])
    v = np.array([[0.0, 0.01, 0.0], [0.0, -0.01, 0.0]])
    radii = np.array([1e-3, 1.1e-3])
    sim = grainsim.Simulation.from_arrays(x, radii, v, box=((-1,) * 3, (1,) * 3), walls=(),
                                          material=material(), gravity=(0, 0, 0), dt=1e-7)
    sim.run(30)
    forces = sim.contact_forces()
    assert len(forces) == 1
    np.testing.assert_array_equal(forces.pairs, sim.contacts()[0])
    p = sim.positions
    branch = p[0] - p[1]
    np.testing.assert_array_equal(forces.branch[0], branch)
    distance = np.linalg.norm(branch)
    assert forces.overlap[0] == pytest.approx(radii.sum() - distance, rel=1e-12)
    unit = branch / distance
    np.testing.assert_allclose(forces.point[0], p[0] - (radii[0] - forces.overlap[0] / 2) * unit,
                               rtol=0, atol=1e-15)
    # Normal part along the line of centres, pushing 0 away from 1; tangential part across it.
    assert np.dot(forces.normal[0], unit) > 0
    assert np.cross(forces.normal[0], unit) == pytest.approx(np.zeros(3), abs=1e-12)
    assert abs(np.dot(forces.tangential[0], unit)) < 1e-12 * np.linalg.norm(forces.normal[0])
    assert np.linalg.norm(forces.tangential[0]) > 0
    # The only force on each sphere is this contact's (up to damping with full-step instead
    # of half-step velocities, O(dt): 0.14 % here).
    np.testing.assert_allclose(forces.force[0], sim.forces[0], rtol=1e-2)
    np.testing.assert_allclose(-forces.force[0], sim.forces[1], rtol=1e-2)


def test_wall_torque_of_one_sphere_resting_off_centre():
    sim = grainsim.Simulation.from_arrays([[0.003, 0.007, 0.00099]], [1e-3],
                                          box=((0, 0, 0), (0.01, 0.01, 0.01)), walls=("z-",),
                                          material=material())
    walls = sim.wall_forces()
    force = walls.force[0]
    assert force[2] < 0 and walls.contacts.tolist() == [1]
    arm = np.array([0.003 - 0.005, 0.007 - 0.005, 0.0])
    np.testing.assert_allclose(walls.torque[0], np.cross(arm, force), rtol=1e-12)
    assert walls.particle_contacts.tolist() == [1]


def test_kinetic_stress_of_a_gas():
    x = np.array([[0.2, 0.5, 0.5], [0.8, 0.5, 0.5], [0.5, 0.5, 0.9]])
    v = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    sim = grainsim.Simulation.from_arrays(x, [0.01] * 3, v, box=((0,) * 3, (1,) * 3), walls=(),
                                          material=material(), gravity=(0, 0, 0))
    m = sim.masses[0]
    stress = sim.stress(((0, 0, 0), (1, 1, 0.6)))  # the two moving spheres only
    expected = np.zeros((3, 3))
    expected[0, 0] = 2 * m / 0.6
    np.testing.assert_allclose(stress.kinetic, expected, rtol=1e-12)
    assert np.all(stress.contact == 0)
    # Over the box the mean velocity is still 0: the resting sphere adds nothing.
    np.testing.assert_allclose(sim.stress().kinetic[0, 0], 2 * m, rtol=1e-12)


@pytest.mark.parametrize("region, match", [
    (((0, 0), (1, 1)), "pair \\(lo, hi\\) of finite 3-vectors"),
    (((0, 0, 0), (1, 1, np.nan)), "finite"),
    (((0, 0, 1), (1, 1, 0)), "lo < hi"),
    ("box", "pair"),
])
def test_bad_regions_are_refused(region, match):
    sim = grainsim.Simulation.from_arrays([[0.5, 0.5, 0.5]], [0.01], box=((0,) * 3, (1,) * 3),
                                          material=material())
    with pytest.raises(ValueError, match=match):
        sim.stress(region)


def test_segment_fraction_on_edges_and_axis_parallel_segments():
    box = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    start = np.array([[0.5, 0.5, -1.0], [0.5, 2.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.5]])
    end = np.array([[0.5, 0.5, 3.0], [0.5, 2.0, 1.0], [1.0, 1.0, 1.0], [0.5, 0.5, 0.5]])
    np.testing.assert_allclose(segment_fraction_inside(start, end, box), [0.25, 0.0, 1.0, 1.0])


def test_regions_that_tile_the_box_add_up_to_the_box(bed_at_rest):
    """Split through a particle's centre: every contact and particle is counted once."""
    sim, hi = bed_at_rest
    cut = sim.positions[0]
    whole = sim.stress()
    for axis in range(3):
        upper = hi.copy()
        upper[axis] = cut[axis]
        lower = np.zeros(3)
        lower[axis] = cut[axis]
        parts = [sim.stress(((0.0, 0.0, 0.0), upper)), sim.stress((lower, hi))]
        for name in ("contact", "kinetic"):
            total = sum(getattr(p, name) * p.volume for p in parts)
            np.testing.assert_allclose(total, getattr(whole, name) * whole.volume,
                                       rtol=1e-9, atol=1e-12 * np.abs(whole.contact).max())
