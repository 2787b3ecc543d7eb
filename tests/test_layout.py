"""Cell keys: the one formula of grainsim.contact.layout, checked against NumPy."""

import numpy as np
import pytest

from grainsim.contact.layout import cell_keys, cell_keys_active, make_layout


def _reference_keys(positions, active, origin, cell, nx, ny, nz):
    """``(iz * ny + iy) * nx + ix`` with clamped floor; inactive particles get nx*ny*nz."""
    shape = np.array([nx, ny, nz])
    index = np.floor((positions - origin) / cell).astype(np.int64)
    index = np.minimum(np.maximum(index, 0), shape - 1)
    keys = (index[:, 2] * ny + index[:, 1]) * nx + index[:, 0]
    return np.where(active, keys, nx * ny * nz)


@pytest.fixture(scope="module")
def grid_case():
    rng = np.random.default_rng(3)
    # Some points lie outside the grid on every side: their cells are clamped.
    positions = rng.uniform(-2.0, 12.0, (5000, 3))
    origin = np.array([0.0, 0.5, -1.0])
    return positions, origin, 0.7, 15, 13, 19


def test_cell_keys_active_matches_reference(grid_case):
    positions, origin, cell, nx, ny, nz = grid_case
    active = np.random.default_rng(4).random(positions.shape[0]) < 0.8
    keys = np.empty(positions.shape[0], dtype=np.int64)
    cell_keys_active(positions, active, origin, cell, nx, ny, nz, keys)
    np.testing.assert_array_equal(keys, _reference_keys(positions, active, origin, cell,
                                                        nx, ny, nz))
    assert (keys[~active] == nx * ny * nz).all() and (keys[active] < nx * ny * nz).all()


def test_cell_keys_is_cell_keys_active_with_all_active(grid_case):
    positions, origin, cell, nx, ny, nz = grid_case
    keys = np.empty(positions.shape[0], dtype=np.int64)
    cell_keys(positions, origin, cell, nx, ny, nz, keys)
    every = np.empty_like(keys)
    cell_keys_active(positions, np.ones(positions.shape[0], dtype=np.bool_), origin, cell,
                     nx, ny, nz, every)
    np.testing.assert_array_equal(keys, every)
    np.testing.assert_array_equal(keys, _reference_keys(positions, True, origin, cell,
                                                        nx, ny, nz))


def test_layout_key_of_a_cell():
    layout = make_layout(np.zeros(3), np.array([3.0, 1.0, 1.0]), 1.0, inflate=False)
    nx, ny, nz = layout.shape
    keys = [layout.key((ix, iy, iz)) for iz in range(nz) for iy in range(ny)
            for ix in range(nx)]
    assert keys == list(range(layout.cells))  # z-major, x fastest
    with pytest.raises(ValueError, match=r"cell \(4, 0, 0\) is outside the grid"):
        layout.key((4, 0, 0))
