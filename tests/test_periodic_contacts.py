"""Periodic boundaries in find_contacts: every grid against brute force and cKDTree."""

import numpy as np
import pytest
from conftest import assert_same_contacts
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

import grainsim
from grainsim.contact.periodic import wrap_positions

GRIDS = ["center", "overlap", "hierarchical", "auto"]


@st.composite
def periodic_sets(draw):
    """Polydisperse spheres in a periodic box, some exactly on lo and on hi."""
    n = draw(st.integers(min_value=2, max_value=600))
    ratio = draw(st.sampled_from([1.0, 2.0, 10.0, 50.0]))
    periodic = draw(st.tuples(st.booleans(), st.booleans(), st.booleans()))
    if not any(periodic):
        periodic = (True, False, False)
    seed = draw(st.integers(min_value=0, max_value=2**32 - 1))
    margin_factor = draw(st.sampled_from([0.0, 0.0, 0.1, 0.5]))
    # Box length per axis in units of the smallest allowed, 2 * reach: 1 is the
    # limit itself (at most 2 cells of the center grid per axis).
    stretch = draw(st.tuples(*[st.sampled_from([1.0, 1.0 + 1e-12, 1.5, 3.0, 8.0])] * 3))
    offset = draw(st.sampled_from([0.0, -3.25, 1234.5]))
    rng = np.random.default_rng(seed)
    rmax = 1.0
    radii = np.exp(rng.uniform(np.log(rmax / ratio), np.log(rmax), n))
    radii[0] = rmax
    margin = margin_factor * float(radii.min())
    reach = 2 * rmax + margin
    length = 2 * reach * np.array(stretch)
    lo = np.full(3, offset)
    hi = lo + length
    short = hi - lo < 2 * reach   # rounding of lo + length
    hi[short] = np.nextafter(hi[short], np.inf)
    length = hi - lo
    x = lo + rng.random((n, 3)) * length
    # Spheres exactly on the faces and spanning them; a few coincident ones.
    k = rng.integers(0, n, n // 5 + 1)
    axis = rng.integers(0, 3, k.size)
    x[k, axis] = np.where(rng.random(k.size) < 0.5, lo[axis], hi[axis])
    k = rng.integers(0, n, n // 10 + 1)
    axis = rng.integers(0, 3, k.size)
    x[k, axis] = np.where(rng.random(k.size) < 0.5, lo[axis] + 0.3 * radii[k],
                          hi[axis] - 0.3 * radii[k])
    x[: n // 20] = x[n // 20: 2 * (n // 20)]
    # Non-periodic axes: spread further than the box, positions may be anywhere.
    for a in range(3):
        if not periodic[a]:
            x[:, a] = lo[a] + (rng.random(n) * 3 - 1) * length[a]
    return x, radii, margin, (lo, hi), periodic


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=periodic_sets(), grid=st.sampled_from(GRIDS))
def test_periodic_grids_match_brute_force(data, grid):
    x, radii, margin, box, periodic = data
    expected = grainsim.find_contacts(x, radii, grid="brute", margin=margin, box=box,
                                      periodic=periodic)
    found = grainsim.find_contacts(x, radii, grid=grid, margin=margin, box=box,
                                   periodic=periodic)
    assert_same_contacts(found, expected, grid)
    np.testing.assert_array_equal(found.shifts, expected.shifts)
    assert found.shifts.dtype == np.int64 and found.shifts.shape == (len(found), 3)
    # Ghosts exist where a sphere lies within reach of a periodic face (not otherwise:
    # two spheres far from every face need none).
    lo, hi = box
    reach = 2.0 * radii.max() + margin
    near = any(np.any((x[:, a] - lo[a] < reach) | (hi[a] - x[:, a] < reach))
               for a in range(3) if periodic[a])
    if near:
        assert found.stats["ghosts"] > 0


def _separation(x, pairs, shifts, box):
    """``(x_j + s L) - x_i`` per axis, the addition skipped where s == 0."""
    lo, hi = (np.asarray(b, float) for b in box)
    xj = x[pairs[:, 1]].copy()
    for a in range(3):
        s = shifts[:, a]
        xj[s != 0, a] = xj[s != 0, a] + s[s != 0] * (hi[a] - lo[a])
    return xj - x[pairs[:, 0]]


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=periodic_sets())
def test_periodic_matches_ckdtree(data):
    """Pairs as scipy's periodic kd-tree finds them (r = reach, filtered by r_i + r_j)."""
    x, radii, margin, box, periodic = data
    lo, hi = box
    periodic = np.array(periodic)
    found = grainsim.find_contacts(x, radii, grid="center", margin=margin, box=box,
                                   periodic=periodic)
    # cKDTree wants [0, L) on periodic axes (a sphere on hi is the one on lo) and
    # boxsize 0 on the others.
    shifted = x - np.where(periodic, lo, 0.0)
    length = np.where(periodic, hi - lo, 0.0)
    for a in np.flatnonzero(periodic):
        shifted[shifted[:, a] >= length[a], a] -= length[a]
        shifted[:, a] = np.clip(shifted[:, a], 0.0, np.nextafter(length[a], 0))
    tree = cKDTree(shifted, boxsize=length)
    reach = 2 * radii.max() + margin
    matrix = tree.sparse_distance_matrix(tree, reach, output_type="ndarray")
    i, j, d = matrix["i"], matrix["j"], matrix["v"]
    upper = i < j
    i, j, d = i[upper], j[upper], d[upper]
    cut = radii[i] + radii[j] + margin
    # Pairs within rounding of their cutoff are decided by our exact test; skip them.
    clear = np.abs(d - cut) > 1e-9 * reach
    ours = {(a, b) for a, b in found.pairs.tolist()}
    theirs = {(a, b) for a, b, ok in zip(i.tolist(), j.tolist(), clear) if ok and True}
    theirs_in = {(a, b) for (a, b), dd, c, ok in zip(zip(i.tolist(), j.tolist()), d, cut, clear)
                 if ok and dd < c}
    assert theirs_in <= ours
    assert not (ours & (theirs - theirs_in))
    # Distances and the shifts' separations agree with the tree's distances.
    lookup = {(a, b): dd for a, b, dd in zip(i.tolist(), j.tolist(), d)}
    sep = _separation(x, found.pairs, found.shifts, box)
    norm = np.sqrt(np.einsum("ij,ij->i", sep, sep))
    np.testing.assert_allclose(norm, found.distances, rtol=1e-12, atol=1e-12 * reach)
    tree_d = np.array([lookup.get((a, b), np.nan) for a, b in found.pairs.tolist()])
    np.testing.assert_allclose(found.distances, tree_d, rtol=1e-9, atol=1e-9 * reach)


def test_shift_sign_convention():
    """``x_j + shifts * L - x_i`` is the separation vector of pair (i, j), i < j."""
    box = ([0.0, 0.0, 0.0], [10.0, 8.0, 6.0])
    x = np.array([[0.25, 7.75, 3.0],    # near x-, near y+
                  [9.75, 0.25, 3.0],    # near x+, near y-
                  [5.0, 4.0, 5.9]])
    for grid in GRIDS + ["brute"]:
        c = grainsim.find_contacts(x, [0.5, 0.5, 0.5], grid=grid, box=box,
                                   periodic=("x", "y"))
        assert c.pairs.tolist() == [[0, 1]], grid
        assert c.shifts.tolist() == [[-1, 1, 0]], grid
        sep = x[1] + c.shifts[0] * np.array([10.0, 8.0, 6.0]) - x[0]
        np.testing.assert_array_equal(sep, [-0.5, 0.5, 0.0])
        assert c.distances[0] == np.sqrt(0.5)
    # z is not periodic: sphere 2 (z = 5.9) does not meet its image below z = 0.
    c = grainsim.find_contacts([[5, 4, 0.1], [5, 4, 5.9]], [0.5, 0.5], box=box,
                               periodic=(True, True, False))
    assert len(c) == 0
    c = grainsim.find_contacts([[5, 4, 0.1], [5, 4, 5.9]], [0.5, 0.5], box=box,
                               periodic=(True, True, True))
    assert c.shifts.tolist() == [[0, 0, -1]]


def test_shifts_are_zero_without_periodic_axes():
    rng = np.random.default_rng(3)
    x = rng.random((300, 3)) * 5
    for grid in GRIDS + ["brute"]:
        c = grainsim.find_contacts(x, np.full(300, 0.3), grid=grid)
        assert c.shifts.shape == (len(c), 3) and not c.shifts.any()
        p = grainsim.find_contacts(x, np.full(300, 0.3), grid=grid,
                                   box=([0, 0, 0], [5, 5, 5]), periodic=(False,) * 3)
        assert_same_contacts(p, c, grid)


def test_box_too_short_names_the_minimum():
    x = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]])
    # reach = 2 * 0.5 + 0.25 = 1.25: x needs 2.5.
    for grid in GRIDS + ["brute"]:
        with pytest.raises(ValueError, match=r"along x.*at least 2\.5 long"):
            grainsim.find_contacts(x, [0.5, 0.5], grid=grid, margin=0.25,
                                   box=([0, 0, 0], [2.4, 9, 9]), periodic=("x",))
        # Exactly the minimum is fine (and a 2-cell axis gives each pair once).
        c = grainsim.find_contacts(x, [0.5, 0.5], grid=grid, margin=0.25,
                                   box=([0, 0, 0], [2.5, 9, 9]), periodic=("x",))
        assert c.pairs.tolist() == [[0, 1]] and c.shifts.tolist() == [[0, 0, 0]]
        assert c.distances.tolist() == [1.0]


def test_outside_the_box_is_refused_and_wrap_positions_fixes_it():
    box = ([0.0, 0.0, 0.0], [10.0, 10.0, 10.0])
    x = np.array([[5.0, 5.0, 5.0], [10.25, 5.0, 5.0], [-0.25, 5.0, 5.0]])
    with pytest.raises(ValueError, match=r"positions\[1\].*outside the periodic box along x"):
        grainsim.find_contacts(x, [0.5] * 3, box=box, periodic=("x",))
    wrapped, images = wrap_positions(x, box, ("x",))
    assert wrapped.tolist() == [[5.0, 5.0, 5.0], [0.25, 5.0, 5.0], [9.75, 5.0, 5.0]]
    assert images.tolist() == [[0, 0, 0], [1, 0, 0], [-1, 0, 0]]
    c = grainsim.find_contacts(wrapped, [0.5] * 3, box=box, periodic=("x",))
    assert c.pairs.tolist() == [[1, 2]] and c.shifts.tolist() == [[-1, 0, 0]]
    # Far away, and values that round onto hi, land in [lo, hi).
    original = np.array([[-1e-17, 0, 0], [35.0, 0, 0], [-25.0, 0, 0], [-10.0, 0, 0]])
    far, k = wrap_positions(original, box, "x")
    assert np.all((far[:, 0] >= 0.0) & (far[:, 0] < 10.0))
    assert k[1:, 0].tolist() == [3, -3, -1]
    np.testing.assert_allclose(far[:, 0] + 10.0 * k[:, 0], original[:, 0], rtol=0,
                               atol=np.spacing(10.0))


def test_bad_periodic_arguments():
    x, r = [[1.0, 1, 1]], [0.1]
    with pytest.raises(ValueError, match="axis names"):
        grainsim.find_contacts(x, r, box=([0] * 3, [2] * 3), periodic=("w",))
    with pytest.raises(ValueError, match="twice"):
        grainsim.find_contacts(x, r, box=([0] * 3, [2] * 3), periodic=("x", "x"))
    with pytest.raises(ValueError, match="need box"):
        grainsim.find_contacts(x, r, periodic=("x",))
