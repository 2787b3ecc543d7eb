"""Hierarchical grid: exact against brute force, thread-count independent, validated."""

import tracemalloc

import numba
import numpy as np
import pytest
from conftest import assert_same_contacts
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import grainsim
from grainsim.contact.hierarchical import HierarchicalGrid, plan_levels


def _radii(rng, n, ratio, kind):
    rmin = 1.0 / ratio
    if kind == "uniform":
        return rng.uniform(rmin, 1.0, n)
    if kind == "bidisperse":  # 1-10% large ones
        return np.where(rng.random(n) < rng.uniform(0.01, 0.1), 1.0, rmin)
    if kind == "tridisperse":
        return rng.choice([rmin, np.sqrt(rmin), 1.0], n, p=[0.9, 0.08, 0.02])
    if kind == "powerlaw":  # number density ~ r^-3
        return rmin * (1.0 - rng.random(n) * (1.0 - ratio**-2.0)) ** -0.5
    return np.exp(rng.uniform(np.log(rmin), 0.0, n))  # log-uniform


def _positions(rng, n, radii, layout, density):
    side = ((4.0 / 3.0) * np.pi * float(np.sum(radii**3)) / density) ** (1.0 / 3.0)
    if layout == "uniform":
        return rng.random((n, 3)) * side
    if layout == "clustered":
        centres = rng.random((max(1, n // 300), 3)) * side
        return (centres[rng.integers(0, centres.shape[0], n)]
                + rng.normal(0.0, 0.03 * side + 1e-3, (n, 3)))
    if layout == "duplicates":
        base = rng.random((max(1, n // 3), 3)) * side
        return base[rng.integers(0, base.shape[0], n)]
    if layout == "plane":
        pos = rng.random((n, 3)) * side
        pos[:, 1] = -3.0
        return pos
    if layout == "far-apart":  # two groups a million box sides apart
        pos = rng.random((n, 3)) * side
        pos[: n // 2] += 1e6 * side
        return pos
    raise AssertionError(layout)


@st.composite
def particle_sets(draw):
    n = draw(st.integers(min_value=2, max_value=2000))
    ratio = draw(st.sampled_from([1.0, 2.0, 10.0, 50.0, 200.0, 1000.0]))
    kind = draw(st.sampled_from(["uniform", "bidisperse", "tridisperse", "powerlaw",
                                 "loguniform"]))
    layout = draw(st.sampled_from(["uniform", "clustered", "duplicates", "plane", "far-apart"]))
    density = draw(st.sampled_from([0.02, 0.3, 0.6, 1.2]))
    seed = draw(st.integers(min_value=0, max_value=2**32 - 1))
    scale = draw(st.sampled_from([1.0, 1e-5, 1e4]))
    offset = draw(st.sampled_from([0.0, -1e3, 98765.4321]))
    rng = np.random.default_rng(seed)
    radii = _radii(rng, n, ratio, kind) * scale
    positions = _positions(rng, n, radii, layout, density) + offset * scale
    margin = draw(st.sampled_from([0.0, 0.0, 0.2, 3.0])) * float(radii.min())
    return positions, radii, margin


def _random_level_sizes(draw, radii, margin):
    """Strictly increasing level cells ending at (or above) the largest contact size."""
    largest = 2.0 * float(radii.max()) + margin
    smallest = 2.0 * float(radii.min()) + margin
    count = draw(st.integers(1, 6))
    fractions = sorted(set(draw(st.lists(st.floats(0.0, 1.0), min_size=count,
                                         max_size=count))))
    sizes = [smallest * (largest / smallest) ** f * draw(st.sampled_from([0.5, 1.0, 1.7]))
             for f in fractions]
    sizes = sorted(set(s for s in sizes if s < largest)) + [largest * draw(
        st.sampled_from([1.0, 1.0, 3.0]))]
    return sizes


SETTINGS = settings(max_examples=50, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@SETTINGS
@given(data=particle_sets(), direction=st.sampled_from([None, "top-down", "bottom-up"]),
       max_levels=st.sampled_from([12, 12, 2, 4]))
def test_recipe_matches_brute_force(data, direction, max_levels):
    positions, radii, margin = data
    expected = grainsim.find_contacts(positions, radii, grid="brute", margin=margin)
    grid = HierarchicalGrid(positions, radii, margin=margin, direction=direction,
                            max_levels=max_levels)
    found = grid.contacts()
    assert_same_contacts(found, expected, "hierarchical")
    stats = found.stats
    assert stats["entries"] == len(radii)
    assert sum(stats["level_particles"]) == len(radii)
    assert 1 <= stats["levels"] <= max_levels
    assert stats["candidates"] >= len(found)
    # Every particle sits on a level whose cells hold its contact size.
    level = grid.level_of()
    cells = np.asarray(stats["level_cell_sizes"])
    assert np.all(2.0 * radii + margin <= cells[level])
    if direction is not None:
        assert stats["cross_level_search"] == direction


@SETTINGS
@given(data=particle_sets(), level_data=st.data(),
       direction=st.sampled_from(["top-down", "bottom-up"]))
def test_given_levels_match_brute_force(data, level_data, direction):
    positions, radii, margin = data
    sizes = _random_level_sizes(level_data.draw, radii, margin)
    try:
        grid = HierarchicalGrid(positions, radii, margin=margin, level_sizes=sizes,
                                direction=direction)
    except ValueError as error:  # given cells too fine for int64 keys over this domain
        assert "2**62" in str(error)
        return
    expected = grainsim.find_contacts(positions, radii, grid="brute", margin=margin)
    found = grid.contacts()
    assert_same_contacts(found, expected, f"levels {sizes}")
    assert found.stats["level_source"] == "given"
    assert set(found.stats["level_cell_sizes"]) <= set(sizes)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=particle_sets(), factor=st.sampled_from([0.5, 1.0, 3.0, 1e3]))
def test_cell_size_floor_matches_brute_force(data, factor):
    positions, radii, margin = data
    cell = factor * (2.0 * float(radii.min()) + margin)
    expected = grainsim.find_contacts(positions, radii, grid="brute", margin=margin)
    found = grainsim.find_contacts(positions, radii, grid="hierarchical", cell_size=cell,
                                   margin=margin)
    assert_same_contacts(found, expected, "hierarchical with cell_size")
    assert min(found.stats["level_cell_sizes"]) >= cell


@st.composite
def touching_pairs_across_levels(draw):
    """Small spheres touching large ones exactly, with dyadic (exact) values."""
    spacing = draw(st.sampled_from([64.0, 128.0]))
    big = draw(st.sampled_from([8.0, 16.0, 24.0]))
    small = draw(st.sampled_from([0.25, 0.5, 1.0]))
    shape = draw(st.tuples(*[st.integers(1, 5)] * 3))
    offset = draw(st.sampled_from([0.0, 4096.0, -100.5]))
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1).reshape(-1, 3)
    centres = idx * spacing + offset
    # Six small spheres per big one, on the axes, at exactly big + small.
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    smalls = (centres[:, None, :] + axes[None] * (big + small)).reshape(-1, 3)
    positions = np.concatenate([centres, smalls])
    radii = np.concatenate([np.full(len(centres), big), np.full(len(smalls), small)])
    return positions, radii, 6 * len(centres)


@settings(max_examples=40, deadline=None)
@given(case=touching_pairs_across_levels(), direction=st.sampled_from(["top-down", "bottom-up"]),
       given_levels=st.booleans())
def test_exactly_touching_across_levels_is_not_contact(case, direction, given_levels):
    positions, radii, touching = case
    sizes = [2.0 * radii.min(), 2.0 * radii.max()] if given_levels else None
    grid = HierarchicalGrid(positions, radii, level_sizes=sizes, direction=direction)
    found = grid.contacts()
    assert len(grainsim.find_contacts(positions, radii, grid="brute")) == 0
    assert len(found) == 0
    if given_levels:
        assert found.stats["levels"] == 2
    # One ulp of margin makes every touching pair a contact.
    margin = np.spacing(float(radii.max())) * 4
    found = HierarchicalGrid(positions, radii, margin=margin, level_sizes=None,
                             direction=direction).contacts()
    expected = grainsim.find_contacts(positions, radii, grid="brute", margin=margin)
    assert len(expected) == touching
    assert_same_contacts(found, expected, "touching + margin")


@pytest.mark.parametrize("direction", ["top-down", "bottom-up"])
def test_nearly_touching_cross_level_pairs_on_cell_boundaries(direction):
    """Small spheres one ulp inside contact with large ones, centres on cell boundaries."""
    rng = np.random.default_rng(3)
    big = rng.integers(0, 20, (300, 3)).astype(float) * 20.0
    d = rng.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    small = big + d * np.nextafter(10.0 + 0.5, 0.0)
    positions = np.concatenate([big, small])
    radii = np.concatenate([np.full(300, 10.0), np.full(300, 0.5)])
    expected = grainsim.find_contacts(positions, radii, grid="brute")
    found = HierarchicalGrid(positions, radii, level_sizes=[1.0, 20.0],
                             direction=direction).contacts()
    assert len(expected) >= 120  # most are one ulp inside contact
    assert_same_contacts(found, expected, direction)


def _wide_case(n, seed=0):
    rng = np.random.default_rng(seed)
    radii = np.where(rng.random(n) < 0.02, 30.0, 1.0) * rng.uniform(0.8, 1.0, n)
    side = (4.0 / 3.0 * np.pi * np.sum(radii**3) / 0.5) ** (1 / 3)
    return rng.random((n, 3)) * side, radii


@pytest.mark.parametrize("direction", ["top-down", "bottom-up"])
def test_thread_count_independence(direction):
    positions, radii = _wide_case(40_000)
    old = numba.get_num_threads()
    results = []
    try:
        for threads in (1, numba.config.NUMBA_NUM_THREADS):
            numba.set_num_threads(threads)
            results.append(HierarchicalGrid(positions, radii, margin=0.05,
                                            direction=direction).contacts())
    finally:
        numba.set_num_threads(old)
    a, b = results
    assert_same_contacts(a, b, "threads")
    strip = lambda s: {k: v for k, v in s.items() if not k.endswith("_seconds")}  # noqa: E731
    assert strip(a.stats) == strip(b.stats)
    assert a.stats["levels"] >= 2


def test_recipe_choices():
    """One level for equal spheres, separate levels for a bidisperse mix."""
    rng = np.random.default_rng(5)
    n = 30_000
    mono = grainsim.find_contacts(rng.random((n, 3)) * 50, np.ones(n), grid="hierarchical")
    assert mono.stats["levels"] == 1
    assert mono.stats["level_cell_sizes"] == [2.0]
    positions, radii = _wide_case(n)
    wide = grainsim.find_contacts(positions, radii, grid="hierarchical")
    assert wide.stats["levels"] >= 2
    # The large particles are alone on the coarsest level.
    assert wide.stats["level_particles"][-1] == int(np.sum(radii > 2.0))
    estimates = wide.stats["estimates"]
    for key in ("cost_ns", "candidates", "row_lookups", "entries", "cells", "cell_sizes"):
        assert key in estimates
    center = grainsim.find_contacts(positions, radii, grid="center")
    assert wide.stats["candidates"] < center.stats["candidates"] / 5


def test_plan_is_deterministic_and_sample_bounded():
    positions, radii = _wide_case(300_000, seed=2)
    extent = np.ptp(positions, axis=0)
    a = plan_levels(radii, 0.0, extent)
    b = plan_levels(radii.copy(), 0.0, extent)
    np.testing.assert_array_equal(a.upper_sizes, b.upper_sizes)
    assert a.estimates == b.estimates
    assert a.upper_sizes[-1] == 2.0 * radii.max()


def test_empty_and_single():
    for n in (0, 1):
        found = grainsim.find_contacts(np.zeros((n, 3)), np.ones(n), grid="hierarchical")
        assert len(found) == 0 and found.offsets.shape == (n + 1,)
        assert found.stats["entries"] == n


def test_memory_follows_the_particles():
    """1,000 particles in a cube a million diameters wide, radius ratio 1000."""
    rng = np.random.default_rng(11)
    n = 1000
    radii = np.where(rng.random(n) < 0.1, 1.0, 1e-3)
    positions = rng.random((n, 3)) * 2e6
    positions[:20] = positions[20:40] + 0.5  # a few contacts
    expected = grainsim.find_contacts(positions, radii, grid="brute")
    for direction in ("top-down", "bottom-up"):
        HierarchicalGrid(positions[:50], radii[:50], direction=direction).contacts()  # JIT
        tracemalloc.start()
        try:
            found = HierarchicalGrid(positions, radii, direction=direction).contacts()
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert peak < 20e6, f"peak {peak / 1e6:.1f} MB"
        assert_same_contacts(found, expected, direction)
    # Given fine levels the grid is stored sparsely, still small.
    tracemalloc.start()
    try:
        found = HierarchicalGrid(positions, radii, level_sizes=[1.5, 2.0]).contacts()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20e6
    assert not any(found.stats["level_dense_cells"])
    assert_same_contacts(found, expected, "sparse levels")


@pytest.mark.parametrize("level_sizes, message", [
    ([2.0, 1.0, 4.0], "strictly increasing"),
    ([1.0, 1.0, 4.0], "strictly increasing"),
    ([0.5, 1.5], "smaller than the largest contact distance"),
    ([-1.0, 4.0], "positive finite"),
    ([0.0, 4.0], "positive finite"),
    ([np.nan, 4.0], "positive finite"),
    ([1.0, np.inf], "positive finite"),
    ([], "at least one"),
    ([[1.0, 4.0]], "1-D"),
    (["a", "b"], "real numbers"),
    ([1.0, 1e300], "positive finite"),
])
def test_bad_level_sizes(level_sizes, message):
    positions = np.zeros((3, 3))
    positions[:, 0] = [0.0, 1.0, 5.0]
    with pytest.raises(ValueError, match=message):
        HierarchicalGrid(positions, [0.1, 0.5, 1.0], level_sizes=level_sizes)


def test_bad_options():
    positions, radii = np.zeros((2, 3)), np.ones(2)
    with pytest.raises(ValueError, match="not both"):
        HierarchicalGrid(positions, radii, cell_size=3.0, level_sizes=[3.0])
    with pytest.raises(ValueError, match="direction"):
        HierarchicalGrid(positions, radii, direction="sideways")
    for bad in (0, -1, 1000, 2.5, True, "3"):
        with pytest.raises(ValueError, match="max_levels"):
            HierarchicalGrid(positions, radii, max_levels=bad)
    with pytest.raises(ValueError, match="cell_size"):
        grainsim.find_contacts(positions, radii, grid="hierarchical", cell_size=-1.0)
    with pytest.raises(ValueError, match="radii"):
        grainsim.find_contacts(positions, [1.0, -1.0], grid="hierarchical")
