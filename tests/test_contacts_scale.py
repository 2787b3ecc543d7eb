"""Large inputs, a real peer, memory, thread-count independence and the grid API."""

import json
import os
import subprocess
import sys
import tracemalloc

import numba
import numpy as np
import pytest
from conftest import assert_same_contacts
from scipy.spatial import cKDTree

import grainsim

GRID_NAMES = ["center", "overlap"]


def _packing(n, ratio, seed=0, fraction=0.5):
    rng = np.random.default_rng(seed)
    radii = rng.uniform(1.0 / ratio, 1.0, n)
    side = ((4 / 3) * np.pi * np.sum(radii ** 3) / fraction) ** (1 / 3)
    return rng.random((n, 3)) * side, radii


@pytest.mark.parametrize("ratio", [1.0, 10.0])
def test_agrees_with_scipy_ckdtree_on_1e5_particles(ratio):
    positions, radii = _packing(100_000, ratio, seed=int(ratio))
    tree = cKDTree(positions)
    candidates = tree.query_pairs(2 * radii.max(), output_type="ndarray")
    i, j = candidates[:, 0], candidates[:, 1]
    d = np.linalg.norm(positions[i] - positions[j], axis=1)
    keep = d < radii[i] + radii[j]
    reference = np.stack([np.minimum(i, j), np.maximum(i, j)], 1)[keep]
    reference = reference[np.lexsort((reference[:, 1], reference[:, 0]))]
    assert len(reference) > 50_000
    results = []
    for grid in GRID_NAMES:
        found = grainsim.find_contacts(positions, radii, grid=grid)
        np.testing.assert_array_equal(found.pairs, reference, err_msg=grid)
        np.testing.assert_allclose(
            found.distances, np.linalg.norm(positions[found.pairs[:, 0]]
                                            - positions[found.pairs[:, 1]], axis=1),
            rtol=1e-15, atol=0)
        results.append(found)
    assert_same_contacts(results[0], results[1], "center vs overlap")


@pytest.mark.parametrize("grid", GRID_NAMES)
def test_sparse_domain_memory_follows_particles(grid):
    """1,000 particles in a cube a million diameters wide: a peak of well under 100 MB."""
    rng = np.random.default_rng(3)
    n = 1000
    radii = rng.uniform(0.5, 1.0, n)
    positions = rng.random((n, 3)) * 2e6
    positions[500:510] = positions[0] + rng.random((10, 3))  # some contacts
    grainsim.find_contacts(positions[:20], radii[:20], grid=grid)  # compile outside the trace
    tracemalloc.start()
    try:
        found = grainsim.find_contacts(positions, radii, grid=grid)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert found.stats["cells"] > 10**15
    assert found.stats["memory_bytes"] < 1_000_000
    assert peak < 20_000_000, f"peak {peak / 1e6:.1f} MB"
    assert_same_contacts(found, grainsim.find_contacts(positions, radii, grid="brute"), grid)
    assert len(found) > 0


_DIGEST = r"""
import hashlib, json, sys
import numpy as np, grainsim
rng = np.random.default_rng(11)
n = 30000
radii = np.where(rng.random(n) < 0.02, 1.0, 0.1)
positions = rng.random((n, 3)) * 14
out = {}
for grid in ("center", "overlap"):
    c = grainsim.find_contacts(positions, radii, grid=grid, margin=0.01)
    h = hashlib.sha256()
    for a in (c.pairs, c.distances, c.offsets):
        h.update(np.ascontiguousarray(a).tobytes())
    stats = {k: v for k, v in c.stats.items() if not k.endswith("_seconds")}
    out[grid] = [h.hexdigest(), stats]
print(json.dumps(out))
"""


def test_thread_count_independence_across_processes():
    digests = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        run = subprocess.run([sys.executable, "-c", _DIGEST], env=env, capture_output=True,
                             text=True, check=True)
        digests.append(json.loads(run.stdout.strip().splitlines()[-1]))
    assert digests[0] == digests[1]
    assert digests[0]["center"][0] == digests[0]["overlap"][0]


@pytest.mark.parametrize("grid", GRID_NAMES)
def test_thread_count_independence_in_process(grid):
    positions, radii = _packing(40_000, 5.0, seed=5)
    results = []
    old = numba.get_num_threads()
    try:
        for threads in (1, numba.config.NUMBA_NUM_THREADS):
            numba.set_num_threads(threads)
            results.append(grainsim.find_contacts(positions, radii, grid=grid, margin=0.05))
    finally:
        numba.set_num_threads(old)
    assert_same_contacts(results[0], results[1], grid)
    strip = lambda s: {k: v for k, v in s.items() if not k.endswith("_seconds")}  # noqa: E731
    assert strip(results[0].stats) == strip(results[1].stats)


def test_stats_fields_and_meaning():
    positions, radii = _packing(5000, 10.0, seed=9)
    for grid in GRID_NAMES:
        c = grainsim.find_contacts(positions, radii, grid=grid)
        s = c.stats
        for key in ("grid", "cell_size", "cells", "occupied_cells", "entries", "candidates",
                    "memory_bytes", "build_seconds", "query_seconds"):
            assert key in s, key
        assert s["grid"] == grid
        assert s["cells"] >= s["occupied_cells"] > 0
        assert s["candidates"] >= len(c)
        assert s["memory_bytes"] > 0 and s["build_seconds"] >= 0 and s["query_seconds"] >= 0
    center = grainsim.find_contacts(positions, radii, grid="center").stats
    assert center["entries"] == 5000
    assert center["cell_size"] == 2 * radii.max()
    overlap = grainsim.find_contacts(positions, radii, grid="overlap", cell_size=0.5).stats
    assert overlap["entries"] > 5000
    assert overlap["encounters"] >= overlap["candidates"]
    assert overlap["cell_size"] == 0.5


def test_contacts_helpers():
    positions = np.array([[0.0, 0, 0], [1.5, 0, 0], [0.75, 1.0, 0], [9, 9, 9]])
    c = grainsim.find_contacts(positions, np.ones(4))
    assert c.pairs.tolist() == [[0, 1], [0, 2], [1, 2]]
    assert c.partners(0).tolist() == [1, 2] and c.partners(3).tolist() == []
    assert c.counts().tolist() == [2, 2, 2, 0]
    assert c.n_particles == 4


@pytest.mark.parametrize("grid_class", [grainsim.CenterGrid, grainsim.OverlapGrid])
def test_cell_lists_hold_the_right_particles(grid_class):
    rng = np.random.default_rng(2)
    positions = rng.random((3000, 3)) * 20
    radii = rng.uniform(0.1, 0.4, 3000)
    grid = grid_class(positions, radii, cell_size=1.0)
    layout = grid.layout
    keys, offsets = grid.occupied_cells()
    assert np.all(np.diff(keys) > 0) and offsets[-1] == grid.entries
    nx, ny, _ = layout.shape
    members = grid.order if grid_class is grainsim.CenterGrid else grid.entry_particle
    for k in range(0, len(keys), 37):
        key = int(keys[k])
        cell = (key % nx, (key // nx) % ny, key // (nx * ny))
        inside = np.sort(members[offsets[k]:offsets[k + 1]])
        np.testing.assert_array_equal(np.sort(grid.cell_particles(cell)), inside)
        lo = layout.origin + np.array(cell) * layout.cell_size
        hi = lo + layout.cell_size
        if grid_class is grainsim.CenterGrid:
            expect = np.flatnonzero(np.all((positions >= lo) & (positions < hi), axis=1))
        else:  # boxes overlapping the cell (boundary cases within rounding allowed)
            expect = np.flatnonzero(np.all((positions + radii[:, None] > lo)
                                           & (positions - radii[:, None] < hi), axis=1))
        np.testing.assert_array_equal(inside, expect)
    with pytest.raises(ValueError, match="outside the grid"):
        grid.cell_particles((-1, 0, 0))


@pytest.mark.parametrize("grid", GRID_NAMES)
def test_many_contacts_per_particle_overflow_the_first_guess(grid):
    """Every particle touches every other: the chunked buffers must be resized."""
    rng = np.random.default_rng(4)
    n = 2500
    positions = rng.random((n, 3)) * 0.1
    positions[::7] = positions[0]  # and exact duplicates
    radii = rng.uniform(0.5, 1.0, n)
    found = grainsim.find_contacts(positions, radii, grid=grid)
    assert len(found) == n * (n - 1) // 2
    assert_same_contacts(found, grainsim.find_contacts(positions, radii, grid="brute"), grid)


@pytest.mark.parametrize("grid", ["center", "overlap", "hierarchical"])
def test_one_crowded_chunk_that_overflows_its_slice_gives_exact_pairs(grid):
    """200 mutually touching spheres among 12,000 isolated ones overflow one chunk."""
    side = 23
    lattice = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1)
    sparse = 10.0 * lattice.reshape(-1, 3)[:12000].astype(float)
    rng = np.random.default_rng(8)
    cluster = np.array([55.0, 55.0, 55.0]) + 0.1 * rng.random((200, 3))
    positions = np.concatenate([sparse, cluster])
    perm = rng.permutation(positions.shape[0])
    positions = positions[perm]
    radii = np.ones(positions.shape[0])
    found = grainsim.find_contacts(positions, radii, grid=grid)
    members = np.sort(np.flatnonzero(perm >= 12000))
    expect = grainsim.find_contacts(positions[members], radii[members], grid="brute")
    np.testing.assert_array_equal(found.pairs, members[expect.pairs])
    np.testing.assert_array_equal(found.distances, expect.distances)
    assert len(found) == 200 * 199 // 2


def test_search_in_chunks_redoes_only_the_overflowed_chunks():
    from grainsim.contact.pairs import search_in_chunks

    need = np.array([3, 30, 5, 33], dtype=np.int64)  # 63 fit in the 64 free slots
    calls = []

    def fake_search(buffer):
        calls.append(buffer.chunks.copy())
        for c in buffer.chunks:
            keep = min(need[c], buffer.capacity[c])
            s = buffer.start[c]
            buffer.first[s:s + keep] = c
            buffer.second[s:s + keep] = np.arange(keep) + 100
            buffer.squared_distance[s:s + keep] = 1.0
            buffer.count[c] = need[c]

    order = np.array([2, 0, 3, 1], dtype=np.int64)
    buffer = search_in_chunks(fake_search, np.full(4, 16, dtype=np.int64), order)
    # First pass everything in the given order, then the two crowded chunks alone.
    assert [list(c) for c in calls] == [[2, 0, 3, 1], [3, 1]]
    np.testing.assert_array_equal(buffer.count, need)
    assert (buffer.capacity >= need).all()
    for c in range(4):
        s = buffer.start[c]
        np.testing.assert_array_equal(buffer.first[s:s + need[c]], c)
        np.testing.assert_array_equal(buffer.second[s:s + need[c]], np.arange(need[c]) + 100)
    # Slices never overlap.
    spans = sorted((buffer.start[c], buffer.start[c] + buffer.capacity[c]) for c in range(4))
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:]))
    # Too much for the free space behind the slices: every chunk again, exactly sized.
    need[:] = [300, 1, 1, 1]
    calls.clear()
    buffer = search_in_chunks(fake_search, np.full(4, 16, dtype=np.int64), order)
    assert [list(c) for c in calls] == [[2, 0, 3, 1], [2, 0, 3, 1]]
    np.testing.assert_array_equal(buffer.capacity, need)
    np.testing.assert_array_equal(buffer.first[:300], 0)
