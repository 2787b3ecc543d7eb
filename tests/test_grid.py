"""Every grid, brute force included, is a Grid built and queried the same way."""

import inspect

import numpy as np
import pytest
from conftest import assert_same_contacts

import grainsim
from grainsim.contact import GRIDS, BruteForce, CellGrid, Grid, build_grid, find_contacts


@pytest.fixture(scope="module")
def spheres():
    rng = np.random.default_rng(12)
    n = 400
    return rng.random((n, 3)) * 6.0, 0.05 * 10.0 ** rng.random(n)  # radii 0.05 to 0.5


@pytest.fixture(scope="module")
def reference(spheres):
    positions, radii = spheres
    return {margin: find_contacts(positions, radii, grid="brute", margin=margin)
            for margin in (0.0, 0.1)}


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_every_grid_is_a_grid_with_the_shared_constructor(name):
    cls = GRIDS[name]
    assert issubclass(cls, Grid) and cls.name == name
    assert issubclass(cls, CellGrid) == (name in ("center", "overlap"))
    params = list(inspect.signature(cls.__init__).parameters.values())[1:5]
    assert [(p.name, p.default) for p in params] == [
        ("positions", inspect.Parameter.empty), ("radii", inspect.Parameter.empty),
        ("cell_size", None), ("margin", 0.0)]
    assert all(p.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD for p in params)


def test_grid_is_abstract():
    with pytest.raises(TypeError):
        Grid(np.zeros((1, 3)), np.ones(1))


@pytest.mark.parametrize("name", sorted(GRIDS))
@pytest.mark.parametrize("margin", [0.0, 0.1])
def test_build_grid_and_find_contacts_work_alike_for_every_grid(spheres, reference, name, margin):
    positions, radii = spheres
    expected = reference[margin]
    built = build_grid(positions, radii, grid=name, margin=margin)
    assert type(built) is GRIDS[name] and isinstance(built, Grid)
    assert built.n == len(radii) and built.margin == margin and built.build_seconds >= 0.0
    assert built.entries >= len(radii)
    # Brute force stores nothing; every grid holds at least its sorted entries.
    assert (built.memory_bytes == 0) if name == "brute" else (built.memory_bytes > 0)
    found = built.contacts()
    assert found.stats["grid"] == name
    assert_same_contacts(found, expected, name)
    assert_same_contacts(find_contacts(positions, radii, grid=name, margin=margin), expected,
                         name)
    # The class itself, with the four shared arguments, builds the same grid.
    direct = GRIDS[name](positions, radii, None, margin)
    assert_same_contacts(direct.contacts(), expected, f"{name} constructed directly")


def test_default_grid_is_center(spheres, reference):
    positions, radii = spheres
    assert type(build_grid(positions, radii)) is grainsim.CenterGrid
    assert_same_contacts(find_contacts(positions, radii), reference[0.0], "default")


def test_brute_force_validates_and_ignores_cell_size(spheres, reference):
    positions, radii = spheres
    for cell_size in (None, 0.01, 100.0):
        brute = BruteForce(positions, radii, cell_size=cell_size, margin=0.1)
        assert_same_contacts(brute.contacts(), reference[0.1], f"cell_size={cell_size}")
        found = find_contacts(positions, radii, grid="brute", cell_size=cell_size, margin=0.1)
        assert found.stats["cell_size"] is None
        assert_same_contacts(found, reference[0.1], f"find_contacts cell_size={cell_size}")
    assert BruteForce(positions, radii).entries == len(radii)
    assert BruteForce(positions, radii).memory_bytes == 0
    for bad in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="cell_size"):
            BruteForce(positions, radii, cell_size=bad)
        with pytest.raises(ValueError, match="cell_size"):
            find_contacts(positions, radii, grid="brute", cell_size=bad)
