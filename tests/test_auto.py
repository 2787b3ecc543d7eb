"""Automatic grid choice: exact whatever it picks, and it says what it picked and why."""

import numba
import numpy as np
import pytest
from conftest import assert_same_contacts
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_hierarchical import particle_sets

import grainsim
from grainsim.contact.auto import AutoGrid, choose_grid, estimate_grid_costs

ESTIMATE_KEYS = {"cell_size", "entries", "cells", "candidates", "cost_ns"}


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=particle_sets())
def test_auto_matches_brute_force(data):
    positions, radii, margin = data
    expected = grainsim.find_contacts(positions, radii, grid="brute", margin=margin)
    found = grainsim.find_contacts(positions, radii, grid="auto", margin=margin)
    assert_same_contacts(found, expected, "auto")
    stats = found.stats
    assert stats["grid"] == "auto"
    assert stats["chosen"] in ("center", "hierarchical", "overlap")
    assert "hierarchical" in stats["estimates"]
    assert set(stats["estimates"]) <= {"center", "hierarchical", "overlap"}
    for name, estimate in stats["estimates"].items():
        assert ESTIMATE_KEYS <= set(estimate), name
        assert estimate["cost_ns"] > 0 and estimate["entries"] >= len(radii) * 0.999
    assert stats["chosen"] == choose_grid(stats["estimates"])
    for key in ("cell_size", "cells", "occupied_cells", "entries", "candidates",
                "memory_bytes", "build_seconds", "query_seconds", "chosen_settings"):
        assert key in stats


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=particle_sets(), factor=st.sampled_from([0.7, 1.0, 4.0]))
def test_auto_with_cell_size(data, factor):
    positions, radii, margin = data
    largest = 2.0 * float(radii.max()) + margin
    cell = factor * largest
    try:
        found = grainsim.find_contacts(positions, radii, grid="auto", cell_size=cell,
                                       margin=margin)
    except ValueError as error:  # the given cells are too fine for int64 keys here
        assert "2**62" in str(error)
        return
    expected = grainsim.find_contacts(positions, radii, grid="brute", margin=margin)
    assert_same_contacts(found, expected, "auto with cell_size")
    # The center grid cannot use cells smaller than the largest contact distance.
    if cell < largest:
        assert "center" not in found.stats["estimates"]


def _scene(kind, n, seed=0):
    rng = np.random.default_rng(seed)
    if kind == "mono":
        radii = np.ones(n)
    elif kind == "bidisperse-50":
        radii = np.where(rng.random(n) < 0.01, 50.0, 1.0)
    else:  # power law r^-3 over 1:50
        radii = (1.0 - rng.random(n) * (1.0 - 50.0**-2)) ** -0.5
    side = (4.0 / 3.0 * np.pi * np.sum(radii**3) / 0.5) ** (1 / 3)
    return rng.random((n, 3)) * side, radii


def test_choices_follow_the_distribution():
    """Equal spheres: the center grid; wide distributions: anything but the center grid."""
    positions, radii = _scene("mono", 50_000)
    estimates, _ = estimate_grid_costs(positions, radii)
    assert choose_grid(estimates) == "center"
    for kind in ("bidisperse-50", "powerlaw-50"):
        positions, radii = _scene(kind, 50_000)
        estimates, plan = estimate_grid_costs(positions, radii)
        assert choose_grid(estimates) != "center", kind
        # The 1-Particle:1-Cell grid is expected to test many more pairs.
        assert estimates["center"]["candidates"] > 10 * estimates["hierarchical"]["candidates"]
        assert estimates["hierarchical"]["levels"] == len(plan.upper_sizes) >= 2


def test_estimates_track_the_real_counts():
    """The model's entries and pair tests are within a factor 2 of what the grids do."""
    for kind in ("mono", "bidisperse-50", "powerlaw-50"):
        positions, radii = _scene(kind, 40_000, seed=4)
        estimates, _ = estimate_grid_costs(positions, radii)
        for grid in ("center", "hierarchical"):
            real = grainsim.find_contacts(positions, radii, grid=grid).stats
            assert estimates[grid]["entries"] == real["entries"]
            ratio = estimates[grid]["candidates"] / max(real["candidates"], 1)
            assert 0.5 < ratio < 2.0, (kind, grid, ratio)


def test_auto_thread_count_independence():
    positions, radii = _scene("powerlaw-50", 30_000, seed=9)
    old = numba.get_num_threads()
    results = []
    try:
        for threads in (1, numba.config.NUMBA_NUM_THREADS):
            numba.set_num_threads(threads)
            results.append(AutoGrid(positions, radii, margin=0.1).contacts())
    finally:
        numba.set_num_threads(old)
    a, b = results
    assert_same_contacts(a, b, "threads")
    strip = lambda s: {k: v for k, v in s.items() if not k.endswith("_seconds")}  # noqa: E731
    assert strip(a.stats) == strip(b.stats)


def test_auto_empty_and_single():
    for n in (0, 1):
        found = grainsim.find_contacts(np.zeros((n, 3)), np.ones(n), grid="auto")
        assert len(found) == 0 and found.stats["grid"] == "auto"


def test_auto_bad_input():
    with pytest.raises(ValueError, match="margin"):
        grainsim.find_contacts(np.zeros((2, 3)), np.ones(2), grid="auto", margin=-1.0)
    with pytest.raises(ValueError, match="positions"):
        grainsim.find_contacts(np.full((2, 3), np.nan), np.ones(2), grid="auto")
