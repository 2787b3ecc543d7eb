"""Poured beds (``poured_packing``): no overlap, every sphere at rest on its supports, seeded.

Checked against brute force: every pair and wall with ``grid="brute"``, and every
sphere's weight carried by compressive forces along its contact normals
(non-negative least squares).  Densities and speed: ``benchmarks/poured.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls

import grainsim
from grainsim.base.threads import threads
from grainsim.packing import poured_packing, random_radii

CASES = [("mono", np.full(1500, 0.5)),
         ("uniform 1:20", random_radii(2000, 0.05, 1.0, "uniform", 0.05, 3)),
         ("volume 1:50", random_radii(3000, 0.02, 1.0, "volume", 0.05, 4)),
         ("bidisperse 1:10", random_radii(1500, 0.1, 1.0, "bidisperse", 0.2, 5))]


def box_for(radii):
    """A column 16 largest radii wide, tall enough for a bed a few diameters deep."""
    side = 16.0 * radii.max()
    height = 4.0 * np.sum(4 / 3 * np.pi * radii ** 3) / side ** 2 + 4.0 * radii.max()
    return np.zeros(3), np.array([side, side, height])


def supports(x, r, lo, hi):
    """Per sphere: unit normals (from the support to the sphere) of every contact."""
    contacts = grainsim.find_contacts(x, r, grid="brute")
    normals = [[] for _ in range(len(r))]
    for (i, j), d in zip(contacts.pairs, contacts.distances):
        if d < r[i] + r[j]:
            n = (x[i] - x[j]) / d
            normals[i].append(n)
            normals[j].append(-n)
    for axis in range(3):
        for k in np.flatnonzero(x[:, axis] - lo[axis] <= r):
            normals[k].append(np.eye(3)[axis])
        if axis < 2:   # side walls (the top is no wall)
            for k in np.flatnonzero(hi[axis] - x[:, axis] <= r):
                normals[k].append(-np.eye(3)[axis])
    return contacts, normals


@pytest.mark.parametrize("name, radii", CASES, ids=[c[0] for c in CASES])
def test_the_bed_has_no_overlap_and_every_sphere_rests_on_its_supports(name, radii):
    lo, hi = box_for(radii)
    x, stats = poured_packing(radii, (lo, hi), seed=2, max_overlap=0.01, return_stats=True)
    assert x.shape == (len(radii), 3) and np.all(np.isfinite(x))
    contacts, normals = supports(x, radii, lo, hi)
    i, j = contacts.pairs.T
    depth = (radii[i] + radii[j] - contacts.distances) / np.minimum(radii[i], radii[j])
    assert depth.max() <= 0.01 * (1 + 1e-9)
    for axis in range(3):
        assert np.all(x[:, axis] - lo[axis] >= radii * (1 - 0.01))
        if axis < 2:
            assert np.all(hi[axis] - x[:, axis] >= radii * (1 - 0.01))
    # Every sphere's weight is carried: e_z = sum lambda_k n_k with lambda >= 0.
    residuals = []
    for k in range(len(radii)):
        assert normals[k], f"sphere {k} touches nothing"
        _, residual = nnls(np.array(normals[k]).T, np.array([0.0, 0.0, 1.0]))
        residuals.append(residual)
    assert max(residuals) < 1e-6, f"{int(np.argmax(residuals))} is not at rest"
    # A sphere off the floor rests on two supports at least (three but at a circle's
    # lowest point); the stats count the touching pairs.
    on_floor = x[:, 2] - lo[2] <= radii
    assert min(len(normals[k]) for k in np.flatnonzero(~on_floor)) >= 2
    assert stats["contacts_per_particle"] == pytest.approx(2 * np.sum(depth > 0) / len(radii))
    if name in ("mono", "uniform 1:20"):   # beds many diameters deep: granular
        assert stats["contacts_per_particle"] > 4.0
    assert stats["unsettled"] == 0 and stats["worst_overlap"] <= 0.01
    assert stats["height"] == pytest.approx(float(np.max(x[:, 2] + radii)))


def test_contacts_sit_at_half_the_tolerance():
    radii = np.full(600, 1.0)
    x = poured_packing(radii, ((0, 0, 0), (12, 12, 40)), seed=1, max_overlap=0.004)
    c = grainsim.find_contacts(x, radii, grid="brute")
    depth = 2.0 - c.distances
    touching = depth[depth > 0]
    assert len(touching) > 600
    # Supports are met at the contact distance; other neighbours may come closer than
    # r_i + r_j by less (a sphere need not hit what it passes within the tolerance of).
    assert np.all(touching <= 0.002 * (1 + 1e-9))
    assert np.mean(np.isclose(touching, 0.002, rtol=1e-9)) > 0.95


def test_the_same_seed_gives_the_same_bits_and_another_seed_another_bed():
    radii = random_radii(2500, 0.1, 1.0, "uniform", 0.05, 0)
    box = box_for(radii)
    with threads(1):
        one = poured_packing(radii, box, seed=7)
    with threads(2):
        two = poured_packing(radii, box, seed=7)
    assert np.array_equal(one, two)
    assert np.array_equal(one, poured_packing(radii, box, seed=7))
    assert not np.array_equal(one, poured_packing(radii, box, seed=8))


def test_a_bed_of_equal_spheres_is_a_granular_bed():
    radii = np.full(4000, 1.0)
    lo, hi = np.zeros(3), np.array([30.0, 30.0, 60.0])
    x, stats = poured_packing(radii, (lo, hi), return_stats=True)
    # Bulk solid fraction of sequential deposition (about 0.58): count centres in the
    # middle of the bed, away from the walls, the floor and the rough top.
    inner = (np.all((x[:, :2] > 5) & (x[:, :2] < 25), axis=1) & (x[:, 2] > 5)
             & (x[:, 2] < stats["height"] - 6))
    volume = 20.0 * 20.0 * (stats["height"] - 11)
    fraction = inner.sum() * 4 / 3 * np.pi / volume
    assert 0.53 < fraction < 0.62
    assert stats["without_contact"] == 0


def test_small_inputs():
    assert poured_packing(np.empty(0), ((0, 0, 0), (1, 1, 1))).shape == (0, 3)
    one = poured_packing([0.5], ((0, 0, 0), (2, 2, 2)), max_overlap=0.01)
    assert one[0, 2] == pytest.approx(0.5 * (1 - 0.005))   # on the floor


@pytest.mark.parametrize("kwargs, message", [
    (dict(radii=[[1.0]]), "shape"),
    (dict(radii=[1.0, -1.0]), "positive"),
    (dict(radii=[1.0, np.nan]), "NaN"),
    (dict(box=((0, 0, 0), (5, 5))), "box"),
    (dict(box=((0, 0, 0), (5, -5, 5))), "lo < hi"),
    (dict(seed=-1), "seed"),
    (dict(seed=1.5), "seed"),
    (dict(max_overlap=0.0), "max_overlap"),
    (dict(max_overlap=True), "max_overlap"),
    (dict(radii=[3.0]), "too large"),
])
def test_bad_input_is_a_value_error_naming_it(kwargs, message):
    args = dict(radii=[1.0, 0.5], box=((0, 0, 0), (5, 5, 5)))
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        poured_packing(args.pop("radii"), args.pop("box"), **args)


def test_a_bed_taller_than_the_box_is_refused_naming_its_height():
    with pytest.raises(ValueError, match="rises to z = "):
        poured_packing(np.full(400, 1.0), ((0, 0, 0), (10, 10, 6)))


POURED_SCENE = """\
[box]
lo = [0.0, 0.0, 0.0]
hi = [0.008, 0.008, 0.02]
walls = ["x-", "x+", "y-", "y+", "z-"]

[particles]
count = 300
radius = { distribution = "uniform", min = 0.3e-3, max = 0.6e-3 }
region = { lo = [0.0, 0.0, 0.0], hi = [0.008, 0.008, 0.012] }
arrangement = "poured"
seed = 2

[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5

[run]
steps = 5
threads = 1
"""


def test_scene_arrangement_poured_end_to_end(tmp_path):
    from grainsim.io import SceneError, parse_scene, read_scene

    path = tmp_path / "poured.toml"
    path.write_text(POURED_SCENE)
    scene = read_scene(path)
    p = scene.particles
    radii = random_radii(300, 0.3e-3, 0.6e-3, seed=2)
    np.testing.assert_array_equal(p.radii, radii)
    region = (np.zeros(3), np.array([0.008, 0.008, 0.012]))
    np.testing.assert_array_equal(p.positions, poured_packing(radii, region, seed=3))
    assert 'arrangement = "poured"' in scene.to_toml()
    sim = grainsim.load_scene(path)       # the engine accepts it: no overlap beyond its limit
    sim.run(5)
    assert sim.step_count == 5
    # A region too low for the bed is a scene error naming the key.
    low = POURED_SCENE.replace("hi = [0.008, 0.008, 0.012] }", "hi = [0.008, 0.008, 0.002] }")
    with pytest.raises(SceneError, match=r"particles.arrangement.*no poured packing of 300"):
        parse_scene(low)
