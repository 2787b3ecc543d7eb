"""Property tests: every grid agrees with the brute-force reference, to the bit."""

import numpy as np
import pytest
from conftest import assert_same_contacts
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import grainsim

GRID_NAMES = ["center", "overlap"]


def _radii(rng, n, ratio, kind):
    rmax = 1.0
    rmin = rmax / ratio
    if kind == "uniform":
        return rng.uniform(rmin, rmax, n)
    if kind == "bidisperse":
        big = rng.random(n) < 0.05
        return np.where(big, rmax, rmin)
    # log-uniform: many small, few large
    return np.exp(rng.uniform(np.log(rmin), np.log(rmax), n))


def _positions(rng, n, radii, layout, density):
    """Centres for ``n`` spheres; ``density`` ~ solid fraction of the box."""
    volume = (4.0 / 3.0) * np.pi * float(np.sum(radii ** 3)) / density
    side = volume ** (1.0 / 3.0)
    if layout == "uniform":
        return rng.random((n, 3)) * side
    if layout == "clustered":
        centres = rng.random((max(1, n // 200), 3)) * side
        which = rng.integers(0, centres.shape[0], n)
        return centres[which] + rng.normal(0.0, 0.05 * side + 1e-3, (n, 3))
    if layout == "duplicates":
        base = rng.random((max(1, n // 3), 3)) * side
        return base[rng.integers(0, base.shape[0], n)]
    if layout == "plane":  # all centres on one plane: a degenerate axis
        pos = rng.random((n, 3)) * side
        pos[:, 2] = 0.25
        return pos
    if layout == "line":
        pos = np.zeros((n, 3))
        pos[:, 0] = rng.random(n) * side * 10
        return pos
    raise AssertionError(layout)


@st.composite
def particle_sets(draw):
    n = draw(st.integers(min_value=2, max_value=2500))
    ratio = draw(st.sampled_from([1.0, 1.5, 3.0, 10.0, 100.0, 1000.0]))
    kind = draw(st.sampled_from(["uniform", "bidisperse", "loguniform"]))
    layout = draw(st.sampled_from(["uniform", "clustered", "duplicates", "plane", "line"]))
    density = draw(st.sampled_from([0.01, 0.2, 0.5, 1.0]))
    seed = draw(st.integers(min_value=0, max_value=2**32 - 1))
    scale = draw(st.sampled_from([1.0, 1e-4, 1e3]))
    offset = draw(st.sampled_from([0.0, -1e3, 12345.678]))
    rng = np.random.default_rng(seed)
    radii = _radii(rng, n, ratio, kind) * scale
    positions = _positions(rng, n, radii, layout, density) + offset * scale
    margin = draw(st.sampled_from([0.0, 0.0, 0.1, 1.0])) * float(radii.min())
    return positions, radii, margin


def _overlap_cell_size(positions, radii, margin, factor):
    """A cell size ``factor * rmin`` raised until the grid stays under ~2e6 entries."""
    a = radii + margin / 2
    size = factor * float(radii.min())
    while np.sum(np.prod(np.minimum(2 * a[:, None] / size + 2,
                                    (np.ptp(positions, axis=0) + 2 * a.max()) / size + 2),
                         axis=1)) > 2e6:
        size *= 2
    return size


@settings(max_examples=120, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=particle_sets(), cell_factor=st.sampled_from([None, 1.0, 1.3, 3.0, 50.0, 1e9]))
def test_center_matches_brute_force(data, cell_factor):
    positions, radii, margin = data
    expected = grainsim.find_contacts(positions, radii, grid="brute", margin=margin)
    cell = None if cell_factor is None else cell_factor * (2 * radii.max() + margin)
    found = grainsim.find_contacts(positions, radii, grid="center", cell_size=cell,
                                   margin=margin)
    assert_same_contacts(found, expected, "center")
    assert found.stats["entries"] == len(radii)
    assert found.stats["candidates"] >= len(found)


@settings(max_examples=120, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=particle_sets(),
       cell_factor=st.sampled_from([None, 0.01, 0.3, 1.0, 2.0, 7.0, 100.0, 1e9]))
def test_overlap_matches_brute_force(data, cell_factor):
    positions, radii, margin = data
    expected = grainsim.find_contacts(positions, radii, grid="brute", margin=margin)
    cell = (None if cell_factor is None
            else _overlap_cell_size(positions, radii, margin, cell_factor))
    found = grainsim.find_contacts(positions, radii, grid="overlap", cell_size=cell,
                                   margin=margin)
    assert_same_contacts(found, expected, "overlap")
    stats = found.stats
    assert stats["entries"] >= len(radii)
    assert stats["encounters"] >= stats["candidates"] >= len(found)


@st.composite
def touching_lattices(draw):
    """Spheres on a dyadic lattice whose neighbours touch exactly (no contact)."""
    shape = draw(st.tuples(*[st.integers(1, 12)] * 3))
    spacing = draw(st.sampled_from([1.0, 0.5, 2.0, 0.125, 3.0]))
    # Split the spacing between neighbours exactly: r_a + r_b == spacing.  The
    # larger radius stays below spacing / sqrt(2) so diagonal neighbours of the
    # same size stay apart.
    split = draw(st.sampled_from([0.5, 0.375, 0.3125]))
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1).reshape(-1, 3)
    positions = idx * spacing + draw(st.sampled_from([0.0, 1024.0, -7.5]))
    parity = idx.sum(axis=1) % 2
    radii = np.where(parity == 0, split * spacing, (1 - split) * spacing)
    return positions.astype(np.float64), radii.astype(np.float64), spacing, shape


@settings(max_examples=60, deadline=None)
@given(lattice=touching_lattices(), grid=st.sampled_from(GRID_NAMES),
       cell_factor=st.sampled_from([None, 1.0, 1.5, 4.0]))
def test_exactly_touching_is_not_contact(lattice, grid, cell_factor):
    positions, radii, spacing, shape = lattice
    if len(radii) < 2:
        return
    cell = None if cell_factor is None else cell_factor * 2 * radii.max()
    found = grainsim.find_contacts(positions, radii, grid=grid, cell_size=cell)
    expected = grainsim.find_contacts(positions, radii, grid="brute")
    assert len(expected) == 0  # every neighbour touches exactly: strictly-less fails
    assert_same_contacts(found, expected, grid)
    # A margin of one ulp of the spacing's scale turns every touching neighbour
    # along an axis into a contact.
    margin = np.spacing(spacing) * 4
    found = grainsim.find_contacts(positions, radii, grid=grid, cell_size=None, margin=margin)
    expected = grainsim.find_contacts(positions, radii, grid="brute", margin=margin)
    axis_neighbours = sum(int(np.prod([s - (a == k) for a, s in enumerate(shape)]))
                          for k in range(3))
    assert len(expected) == axis_neighbours
    assert_same_contacts(found, expected, grid)


@pytest.mark.parametrize("grid", GRID_NAMES)
def test_nearly_touching_across_cell_boundaries(grid):
    """Pairs one ulp inside contact, placed right at cell boundaries, are all found."""
    rng = np.random.default_rng(7)
    n = 2000
    radii = np.full(n, 0.5)
    a = rng.integers(0, 50, (n // 2, 3)).astype(float)  # on cell boundaries for cell 1.0
    direction = rng.normal(size=(n // 2, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    b = a + direction * np.nextafter(1.0, 0.0)
    positions = np.concatenate([a, b])
    expected = grainsim.find_contacts(positions, radii, grid="brute")
    assert len(expected) > n // 4
    for cell in (None, 1.0, 1.0 + 1e-15, 2.0):
        found = grainsim.find_contacts(positions, radii, grid=grid, cell_size=cell)
        assert_same_contacts(found, expected, f"{grid} cell={cell}")
