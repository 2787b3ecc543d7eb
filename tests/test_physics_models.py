"""Contact models against analytic results: restitution, contact time, rolling, materials."""

from __future__ import annotations

import math

import numpy as np
import pytest

import grainsim
from grainsim.physics import pair_tables
from grainsim.physics.materials import beta_from_restitution

RADIUS = 1e-3
DENSITY = 2500.0
MASS = 4.0 / 3.0 * math.pi * RADIUS ** 3 * DENSITY
E, NU = 1e7, 0.3
KN, KT = 500.0, 400.0
SPEED = 0.5


def material(e: float, mu: float = 0.0) -> grainsim.Material:
    return grainsim.Material(density=DENSITY, youngs_modulus=E, poisson_ratio=NU,
                             restitution=e, friction=mu, normal_stiffness=KN,
                             tangential_stiffness=KT)


def hertz_time(m_eff: float, r_eff: float, v: float) -> float:
    """Undamped Hertz contact time 2.87 (m*^2 / (R* Y*^2 v))^(1/5)."""
    y_eff = E / (2.0 * (1.0 - NU ** 2))
    return 2.87 * (m_eff ** 2 / (r_eff * y_eff ** 2 * v)) ** 0.2


def linear_time(k: float, m_eff: float, e: float) -> float:
    """pi / damped frequency of the linear spring-dashpot."""
    zeta = -float(beta_from_restitution(e))
    omega = math.sqrt(k / m_eff)
    return math.pi / (omega * math.sqrt(1.0 - zeta ** 2))


def head_on(model: str, e: float, wall: bool, steps_per_contact: int = 2000):
    """Head-on impact; returns (measured restitution, measured contact time)."""
    if wall:
        x = np.array([[0.0, 0.0, 1.0001 * RADIUS]])
        v = np.array([[0.0, 0.0, -SPEED]])
        m_eff, r_eff = MASS, RADIUS
        walls = ("z-",)
    else:
        x = np.array([[-1.0001 * RADIUS, 0.0, 0.0], [1.0001 * RADIUS, 0.0, 0.0]])
        v = np.array([[0.5 * SPEED, 0.0, 0.0], [-0.5 * SPEED, 0.0, 0.0]])
        m_eff, r_eff = 0.5 * MASS, 0.5 * RADIUS
        walls = ()
    t_ref = hertz_time(m_eff, r_eff, SPEED) if model == "hertz" else linear_time(KN, m_eff, e)
    dt = t_ref / steps_per_contact
    sim = grainsim.Simulation.from_arrays(x, np.full(len(x), RADIUS), v,
                                          box=((-0.01, -0.01, 0.0), (0.01, 0.01, 0.01)),
                                          walls=walls, material=material(e), model=model,
                                          dt=dt, gravity=(0.0, 0.0, 0.0), skin=0.1 * RADIUS)
    in_contact = []

    def touching(s):
        p = s.positions
        if wall:
            in_contact.append(p[0, 2] <= RADIUS)
        else:
            in_contact.append(np.linalg.norm(p[1] - p[0]) < 2 * RADIUS)

    sim.add_writer(touching, grainsim.Periodic(1))
    sim.run(int(2.5 * steps_per_contact) + 200)
    assert not in_contact[-1], "contact not over"
    steps_in_contact = int(np.count_nonzero(in_contact))
    vel = sim.velocities
    if wall:
        e_measured = vel[0, 2] / SPEED
    else:
        e_measured = (vel[1, 0] - vel[0, 0]) / SPEED
    return e_measured, steps_in_contact * dt, t_ref


@pytest.mark.parametrize("model", ["hertz", "linear"])
@pytest.mark.parametrize("wall", [False, True], ids=["pair", "wall"])
@pytest.mark.parametrize("e", [0.1, 0.3, 0.5, 0.7, 0.95])
def test_head_on_restitution(model, wall, e):
    e_measured, _, _ = head_on(model, e, wall, steps_per_contact=1000)
    assert abs(e_measured - e) <= 0.01 * e, e_measured


@pytest.mark.parametrize("wall", [False, True], ids=["pair", "wall"])
def test_hertz_contact_time(wall):
    e_measured, t_measured, t_ref = head_on("hertz", 1.0, wall)
    assert abs(e_measured - 1.0) < 1e-4
    # 2.87 is the rounded coefficient (2.8683...); 2 % is the bound.
    assert abs(t_measured / t_ref - 1.0) < 0.02, t_measured / t_ref


@pytest.mark.parametrize("wall", [False, True], ids=["pair", "wall"])
@pytest.mark.parametrize("e", [0.3, 1.0])
def test_linear_contact_time(wall, e):
    _, t_measured, t_ref = head_on("linear", e, wall)
    assert abs(t_measured / t_ref - 1.0) < 0.01, t_measured / t_ref


@pytest.mark.parametrize("model", ["hertz", "linear"])
def test_sliding_sphere_ends_rolling_at_five_sevenths(model):
    """A sphere launched sliding (no spin) on the floor: friction spins it up until
    it rolls, at v = 5/7 v0 (I = 2/5 m r^2, no rolling resistance)."""
    v0, mu, g = 0.2, 0.3, 9.81
    mat = material(0.5, mu)
    # Start at the static overlap so the sphere does not bounce.
    x = np.array([[0.0, 0.0, RADIUS]])
    sim = grainsim.Simulation.from_arrays(x, [RADIUS], [[v0, 0.0, 0.0]], box=((-0.5, -0.01, 0.0),
                                          (0.5, 0.01, 0.01)), walls=("z-",), material=mat,
                                          model=model, dt=2e-6, gravity=(0.0, 0.0, -g))
    t_slide = 2.0 * v0 / (7.0 * mu * g)
    sim.run(int(2.0 * t_slide / sim.dt))
    v_end = sim.velocities[0]
    w_end = sim.angular_velocities[0]
    assert abs(v_end[0] / (5.0 / 7.0 * v0) - 1.0) < 0.01, v_end[0] / v0
    # Rolling without slipping: v = w r (spin about +y for motion along +x).
    assert abs(w_end[1] * RADIUS / v_end[0] - 1.0) < 0.01
    assert sim.wall_history[0, 0].any(), "a rolling contact keeps a tangential spring"


def test_mixing_rules_follow_liggghts():
    a = grainsim.Material(density=1000.0, youngs_modulus=1e7, poisson_ratio=0.25,
                          restitution=0.4, friction=0.2, normal_stiffness=100.0,
                          tangential_stiffness=80.0)
    b = grainsim.Material(density=3000.0, youngs_modulus=5e7, poisson_ratio=0.35,
                          restitution=0.8, friction=0.6, normal_stiffness=300.0,
                          tangential_stiffness=240.0)
    t = pair_tables([a, b], None)
    y = 1.0 / ((1 - 0.25 ** 2) / 1e7 + (1 - 0.35 ** 2) / 5e7)
    g = 1.0 / (2 * (2 - 0.25) * (1 + 0.25) / 1e7 + 2 * (2 - 0.35) * (1 + 0.35) / 5e7)
    assert t.youngs_eff[0, 1] == pytest.approx(y, rel=1e-14)
    assert t.shear_eff[1, 0] == pytest.approx(g, rel=1e-14)
    assert t.beta[0, 1] == pytest.approx(math.log(0.6) / math.sqrt(math.log(0.6) ** 2
                                                                   + math.pi ** 2))
    assert t.friction[0, 1] == pytest.approx(0.4)
    assert t.kn[0, 1] == pytest.approx(2 * 100 * 300 / 400)
    assert t.kn[0, 0] == 100.0 and t.kt[1, 1] == 240.0
    # Walls default to each particle's own material; a wall material mixes in.
    assert t.youngs_eff[2, 0] == t.youngs_eff[0, 0]
    tw = pair_tables([a, b], b)
    assert tw.youngs_eff[2, 0] == t.youngs_eff[0, 1]
    assert beta_from_restitution(1.0) == 0.0


def test_two_materials_in_a_simulation():
    soft = material(0.5)
    hard = grainsim.Material(density=7800.0, youngs_modulus=2e8, poisson_ratio=0.28,
                             restitution=0.9, friction=0.3)
    x = np.array([[0.0, 0.0, 0.002], [0.005, 0.0, 0.002]])
    sim = grainsim.Simulation.from_arrays(x, [RADIUS, RADIUS], box=((-0.01,) * 3, (0.01,) * 3),
                                          material=[soft, hard], types=[0, 1],
                                          wall_material=hard)
    masses = sim.masses
    assert masses[1] / masses[0] == pytest.approx(7800.0 / 2500.0)
    sim.run(200)
    assert np.isfinite(sim.positions).all()


@pytest.mark.parametrize("kwargs, match", [
    (dict(density=0.0), "density"),
    (dict(density=-1.0), "density"),
    (dict(youngs_modulus=0.0), "youngs_modulus"),
    (dict(youngs_modulus=float("nan")), "youngs_modulus"),
    (dict(poisson_ratio=0.5), "poisson_ratio"),
    (dict(poisson_ratio=-1.0), "poisson_ratio"),
    (dict(restitution=0.0), "restitution"),
    (dict(restitution=1.1), "restitution"),
    (dict(friction=-0.1), "friction"),
    (dict(normal_stiffness=0.0), "normal_stiffness"),
    (dict(tangential_stiffness=-5.0), "tangential_stiffness"),
])
def test_bad_material_values(kwargs, match):
    base = dict(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5,
                friction=0.5)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        grainsim.Material(**base)
