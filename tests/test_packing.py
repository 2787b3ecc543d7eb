"""Dense packings (issue 13): overlap-free, inside, seeded, thread-independent, bad input.

Densities and speed are measured by ``benchmarks/packing.py``, never here.
"""

from __future__ import annotations

import numpy as np
import pytest

import grainsim
import grainsim.packing.dense
from grainsim.base.threads import threads
from grainsim.io import SceneError, parse_scene
from grainsim.packing import PackingError, cube_side, dense_packing, random_radii
from grainsim.physics import FACES
from grainsim.scenes import SETTLE_WALLS  # noqa: E402  (open top, as the settle box)


def cube(radii: np.ndarray, fraction: float, height: float = 1.0):
    """A box for ``radii`` at box solid fraction ``fraction``, ``height`` x taller than wide."""
    side = cube_side(radii, fraction) / height ** (1.0 / 3.0)
    return np.zeros(3), np.array([side, side, side * height])


def worst_overlaps(x, radii, box, walls, grid):
    """Worst pair overlap (of the smaller radius) from ``find_contacts``; worst wall crossing."""
    contacts = grainsim.find_contacts(x, radii, grid=grid)
    pair = 0.0
    if len(contacts):
        i, j = contacts.pairs.T
        pair = float(np.max((radii[i] + radii[j] - contacts.distances)
                            / np.minimum(radii[i], radii[j])))
    lo, hi = box
    wall = 0.0
    for face in walls:
        axis, upper = FACES.index(face) // 2, FACES.index(face) % 2
        gap = hi[axis] - x[:, axis] if upper else x[:, axis] - lo[axis]
        wall = max(wall, float(np.max((radii - gap) / radii)))
    return pair, wall


def assert_packed(x, radii, box, walls=FACES, grid="center", max_overlap=0.005):
    assert x.shape == (radii.shape[0], 3) and x.dtype == np.float64
    assert np.all(np.isfinite(x))
    lo, hi = box
    assert np.all(x >= lo) and np.all(x <= hi), "a centre outside the box"
    pair, wall = worst_overlaps(x, radii, box, walls, grid)
    assert pair <= max_overlap, f"pair overlap {pair}"
    assert wall <= max_overlap, f"wall overlap {wall}"


# ---- packed, inside, at the box's solid fraction ------------------------------------
def test_small_packing_checked_against_brute_force():
    radii = random_radii(400, 0.5, 1.0, seed=2)
    box = cube(radii, 0.55)
    x = dense_packing(radii, box, seed=3)
    assert_packed(x, radii, box, grid="brute")


@pytest.mark.parametrize("fraction, walls", [(0.55, FACES), (0.58, FACES),
                                             (0.60, SETTLE_WALLS)])
def test_equal_spheres_at_dense_fractions(fraction, walls):
    radii = np.full(2000, 1.0)
    box = cube(radii, fraction)
    x, stats = dense_packing(radii, box, walls=walls, seed=1, return_stats=True)
    assert_packed(x, radii, box, walls)
    assert stats["solid_fraction"] == pytest.approx(fraction)
    assert stats["worst_overlap"] <= 0.005
    assert stats["iterations"] >= 1 and stats["searches"] >= 1
    assert stats["grid"] in grainsim.contact.GRIDS and stats["grid"] != "auto"


@pytest.mark.parametrize("rmin, rmax, distribution, fraction", [
    (1.0, 5.0, "uniform", 0.60), (1.0, 20.0, "volume", 0.62)])
def test_wide_distributions(rmin, rmax, distribution, fraction):
    radii = random_radii(2000, rmin, rmax, distribution, seed=4)
    box = cube(radii, fraction)
    x = dense_packing(radii, box, seed=5)
    assert_packed(x, radii, box)


def test_open_faces_keep_centres_in_the_box_and_tall_boxes_work():
    radii = random_radii(1500, 0.8, 1.2, seed=6)
    box = cube(radii, 0.5, height=3.0)
    walls = ("x-", "z-")
    x = dense_packing(radii, box, walls=walls, seed=7)
    assert_packed(x, radii, box, walls)
    # Spheres stick out of open faces: some centres are closer than a radius to them.
    lo, hi = box
    assert np.any(hi[0] - x[:, 0] < radii) and np.any(x[:, 2] > hi[2] - radii)


def test_tolerance_and_a_single_sphere():
    radii = np.full(300, 1.0)
    box = cube(radii, 0.5)
    x = dense_packing(radii, box, max_overlap=0.001)
    assert_packed(x, radii, box, max_overlap=0.001)
    one = dense_packing([2.0], ((0, 0, 0), (4.0, 5.0, 6.0)))
    assert one.shape == (1, 3)
    assert np.all(one >= 2.0 * (1 - 0.005)) and np.all(one <= np.array([4, 5, 6]) - 2.0 * 0.995)
    assert dense_packing(np.empty(0), ((0, 0, 0), (1, 1, 1))).shape == (0, 3)


# ---- seeded, thread-independent -----------------------------------------------------
def test_deterministic_for_a_seed_with_any_thread_count(monkeypatch):
    radii = random_radii(2500, 1.0, 4.0, seed=8)          # two search chunks of 2048
    box = cube(radii, 0.5, height=1.5)
    serial = dense_packing(radii, box, walls=SETTLE_WALLS, seed=9)   # small: one thread
    monkeypatch.setattr(grainsim.packing.dense, "PARALLEL_FROM", 0)   # the parallel kernel
    with threads(1):
        one = dense_packing(radii, box, walls=SETTLE_WALLS, seed=9)
    with threads(2):
        two = dense_packing(radii, box, walls=SETTLE_WALLS, seed=9)
    again = dense_packing(radii, box, walls=SETTLE_WALLS, seed=9)
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(one, again)
    np.testing.assert_array_equal(one, serial)
    other = dense_packing(radii, box, walls=SETTLE_WALLS, seed=10)
    assert not np.array_equal(one, other)
    assert_packed(other, radii, box, SETTLE_WALLS)


def test_the_grid_does_not_change_the_result():
    radii = random_radii(500, 0.5, 2.0, seed=11)
    box = cube(radii, 0.5)
    ref = dense_packing(radii, box, seed=12)
    for grid in ("overlap", "hierarchical", "center"):
        np.testing.assert_array_equal(dense_packing(radii, box, seed=12, grid=grid), ref)


def test_positions_follow_the_input_order():
    radii = random_radii(800, 1.0, 10.0, "volume", seed=13)
    box = cube(radii, 0.5)
    x = dense_packing(radii, box, seed=14)
    assert_packed(x, radii, box)
    # The big spheres are where the big radii say: every centre is a big radius
    # away from each wall.
    big = np.argsort(radii)[-5:]
    lo, hi = box
    assert np.all(x[big] >= lo + 0.99 * radii[big, None])
    assert np.all(x[big] <= hi - 0.99 * radii[big, None])


# ---- bad input ----------------------------------------------------------------------
BOX = ((0.0, 0.0, 0.0), (10.0, 10.0, 10.0))


@pytest.mark.parametrize("radii, box, options, match", [
    (np.ones((3, 2)), BOX, {}, r"radii must have shape \(N,\)"),
    ([1.0, -1.0], BOX, {}, r"radii\[1\]"),
    ([1.0, np.nan], BOX, {}, r"radii\[1\]"),
    (["a"], BOX, {}, "real numbers"),
    ([1.0], ((0, 0, 0), (1, 1)), {}, "box corners"),
    ([1.0], ((0, 0, 0), (10, 0, 10)), {}, "lo < hi"),
    ([1.0], (0, 1), {}, "box"),
    ([1.0], BOX, {"walls": ("x-", "top")}, "unknown wall name 'top'"),
    ([1.0], BOX, {"seed": -1}, "seed"),
    ([1.0], BOX, {"seed": 1.5}, "seed"),
    ([1.0], BOX, {"max_overlap": 0.0}, "max_overlap"),
    ([1.0], BOX, {"max_overlap": 1.0}, "max_overlap"),
    ([1.0], BOX, {"max_iterations": 0}, "max_iterations"),
    ([1.0], BOX, {"grid": "kd"}, "unknown grid"),
    ([1.0, 6.0], BOX, {}, r"radius 6 \(radii\[1\]\) is too large for the box"),
    ([1.0, 6.0], BOX, {"walls": ("x-", "y-", "z-")}, None),      # fits against one wall
    ([1.0, 11.0], BOX, {"walls": ("z-",)}, "too large for the box"),
    (np.full(300, 1.0), BOX, {}, "cannot fit: their volume"),
])
def test_bad_input_is_a_value_error(radii, box, options, match):
    if match is None:
        assert dense_packing(radii, box, **options).shape == (len(radii), 3)
        return
    with pytest.raises(ValueError, match=match):
        dense_packing(radii, box, **options)


def test_an_impossible_target_stops_and_says_what_it_reached():
    radii = np.full(500, 1.0)
    box = cube(radii, 0.70)              # far above random close packing
    with pytest.raises(PackingError) as error:          # a ValueError
        dense_packing(radii, box)
    assert isinstance(error.value, ValueError)
    stats = error.value.stats
    assert stats["solid_fraction"] == pytest.approx(0.70)
    assert 0.5 < stats["reached_fraction"] < 0.70 and stats["worst_overlap"] > 0.005
    assert stats["iterations"] < grainsim.packing.dense.DEFAULT_MAX_ITERATIONS
    message = str(error.value)
    assert "no packing within max_overlap=0.005 for solid fraction 0.7000" in message
    assert "stopped after" in message and "no progress" in message
    assert "at solid fraction" in message
    assert "worst overlap" in message
    # The iteration limit is the backstop, and its message names it.
    with pytest.raises(ValueError, match=r"max_iterations=50\)"):
        dense_packing(radii, cube(radii, 0.60), max_iterations=50)


# ---- scene files --------------------------------------------------------------------
SCENE = """\
[box]
lo = [0.0, 0.0, 0.0]
hi = [0.008, 0.008, 0.012]
walls = ["x-", "x+", "y-", "y+", "z-"]

[particles]
count = 300
radius = { distribution = "uniform", min = 0.5e-3, max = 0.7e-3 }
region = { lo = [0.0, 0.0, 0.0], hi = [0.008, 0.008, 0.008] }
arrangement = "dense"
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


def test_scene_arrangement_dense_end_to_end(tmp_path):
    path = tmp_path / "dense.toml"
    path.write_text(SCENE)
    scene = grainsim.io.read_scene(path)
    p = scene.particles
    region = (np.zeros(3), np.full(3, 0.008))
    fraction = 4.0 / 3.0 * np.pi * np.sum(p.radii ** 3) / 0.008 ** 3
    assert 0.5 < fraction < 0.6                       # a dense region
    assert_packed(p.positions, p.radii, region)      # every face of the region a wall
    radii = random_radii(300, 0.5e-3, 0.7e-3, seed=2)
    np.testing.assert_array_equal(p.radii, radii)
    np.testing.assert_array_equal(p.positions, dense_packing(radii, region, seed=3))
    assert 'arrangement = "dense"' in scene.to_toml()
    assert parse_scene(scene.to_toml()).particles.positions.tolist() == p.positions.tolist()
    sim = grainsim.load_scene(path)
    np.testing.assert_array_equal(sim.positions, p.positions)
    sim.run(5)
    assert sim.step_count == 5


def test_scene_region_too_small_for_a_dense_packing():
    text = SCENE.replace("count = 300", "count = 420")     # solid fraction ~0.8
    with pytest.raises(SceneError, match=r"particles.arrangement.*no dense packing of 420"):
        parse_scene(text)
