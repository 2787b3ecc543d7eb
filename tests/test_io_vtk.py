"""VTK output read back with VTK's own XML reader; the CSV log; wall forces."""

from __future__ import annotations

import csv
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from grainsim.io import parse_scene, run_scene, save_particles

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402

SCENE = """\
[box]
lo = [0.0, 0.0, 0.0]
hi = {hi}
walls = ["x-", "x+", "y-", "y+", "z-"]

[particles]
file = "bed.npz"

[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5

[grid]
skin = 0.2e-3

[run]
steps = 60
threads = 1

[output.vtk]
every = 20
contacts = true

[output.log]
every = 15
"""


def compressed_bed(shape=(6, 6, 5), seed=0):
    """Spheres on a lattice slightly tighter than their diameters: many contacts at once."""
    rng = np.random.default_rng(seed)
    spacing = 1.98e-3
    index = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1)
    positions = spacing * (index.reshape(-1, 3)[:, ::-1] + 0.5)
    n = len(positions)
    radii = rng.uniform(0.97e-3, 1.0e-3, n)
    velocities = rng.normal(0.0, 0.05, (n, 3))
    hi = [spacing * s for s in shape[::-1]]
    return positions, radii, velocities, hi


def read_vtu(path: Path):
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    assert grid.GetNumberOfPoints() > 0, f"VTK read nothing from {path}"
    points = vtk_to_numpy(grid.GetPoints().GetData())
    point_data = {grid.GetPointData().GetArrayName(k):
                  vtk_to_numpy(grid.GetPointData().GetArray(k))
                  for k in range(grid.GetPointData().GetNumberOfArrays())}
    cell_data = {grid.GetCellData().GetArrayName(k):
                 vtk_to_numpy(grid.GetCellData().GetArray(k))
                 for k in range(grid.GetCellData().GetNumberOfArrays())}
    return grid, points, point_data, cell_data


@pytest.fixture(scope="module")
def bed_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("vtk")
    positions, radii, velocities, hi = compressed_bed()
    types = np.arange(len(radii)) % 2
    save_particles(tmp / "bed.npz", positions, radii, velocities=velocities, types=types)
    text = SCENE.format(hi=hi).replace('friction = 0.5\n', 'friction = 0.5\n\n'
                                       '[materials.steel]\ndensity = 7800.0\n'
                                       'youngs_modulus = 1.0e7\npoisson_ratio = 0.3\n'
                                       'restitution = 0.6\nfriction = 0.4\n\n[physics]\n'
                                       'types = ["glass", "steel"]\n', 1)
    (tmp / "scene.toml").write_text(text)
    result = run_scene(tmp / "scene.toml", directory=tmp / "out", quiet=True)
    return result, tmp / "out"


def test_particle_vtu_has_the_expected_arrays_and_values(bed_run):
    result, out = bed_run
    sim = result.simulation
    assert sim.step_count == 60
    grid, points, data, _ = read_vtu(out / "particles_000060.vtu")
    assert grid.GetNumberOfCells() == sim.n  # one vertex cell per particle
    ids = data["id"]
    np.testing.assert_array_equal(ids, np.arange(sim.n))
    np.testing.assert_array_equal(points, sim.positions)
    np.testing.assert_array_equal(data["radius"], sim.radii)
    np.testing.assert_array_equal(data["velocity"], sim.velocities)
    np.testing.assert_array_equal(data["angular_velocity"], sim.angular_velocities)
    np.testing.assert_array_equal(data["type"], np.arange(sim.n) % 2)
    pairs, history = sim.contacts()
    assert len(pairs) > 100 and np.abs(history).max() > 0
    counts = np.bincount(pairs.ravel(), minlength=sim.n)
    np.testing.assert_array_equal(data["contact_count"], counts)
    assert data["wall_contact_count"].max() >= 1
    np.testing.assert_array_equal(data["wall_contact_count"], sim.wall_forces().particle_contacts)
    assert np.abs(data["angular_velocity"]).max() > 0


def test_contact_network_vtu(bed_run):
    result, out = bed_run
    sim = result.simulation
    grid, points, point_data, cells = read_vtu(out / "contacts_000060.vtu")
    pairs = sim.contacts()[0]
    assert grid.GetNumberOfCells() == len(pairs)
    assert grid.GetCellType(0) == vtk.VTK_LINE
    ends = np.array([[grid.GetCell(k).GetPointId(0), grid.GetCell(k).GetPointId(1)]
                     for k in range(grid.GetNumberOfCells())])
    np.testing.assert_array_equal(point_data["id"][ends], pairs)
    np.testing.assert_array_equal(cells["id_first"], pairs[:, 0])
    np.testing.assert_array_equal(cells["id_second"], pairs[:, 1])
    expected = sim.contact_forces()
    np.testing.assert_array_equal(cells["normal_force"], expected.normal)
    np.testing.assert_array_equal(cells["tangential_force"], expected.tangential)
    # Physics: the normal force lies along the centre line and pushes the pair apart;
    # the tangential force is perpendicular to it.
    centre = points[ends[:, 0]] - points[ends[:, 1]]
    unit = centre / np.linalg.norm(centre, axis=1)[:, None]
    fn = np.einsum("ij,ij->i", cells["normal_force"], unit)
    np.testing.assert_allclose(np.cross(cells["normal_force"], unit), 0.0,
                               atol=1e-12 * np.abs(fn).max())
    assert (fn > 0).mean() > 0.9  # repulsive, but for a few damped separating contacts
    ft = cells["tangential_force"]
    np.testing.assert_allclose(np.einsum("ij,ij->i", ft, unit), 0.0,
                               atol=1e-9 * np.abs(fn).max())
    assert np.linalg.norm(ft, axis=1).max() > 0


def test_pvd_series_lists_readable_files_with_times(bed_run):
    result, out = bed_run
    dt = result.simulation.dt
    for kind in ("particles", "contacts"):
        root = ET.parse(out / f"{kind}.pvd").getroot()
        assert root.get("type") == "Collection"
        sets = root.find("Collection").findall("DataSet")
        assert [d.get("file") for d in sets] == [f"{kind}_{s:06d}.vtu" for s in (0, 20, 40, 60)]
        for d, step in zip(sets, (0, 20, 40, 60)):
            assert math.isclose(float(d.get("timestep")), step * dt, rel_tol=1e-12)
            read_vtu(out / d.get("file"))


def test_log_rows_match_the_simulation(bed_run):
    result, out = bed_run
    sim = result.simulation
    with open(out / "log.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["step"]) for r in rows] == [0, 15, 30, 45, 60]
    last = rows[-1]
    energy = sim.energy()
    for column, key in (("kinetic", "kinetic"), ("rotational", "rotational"),
                        ("potential", "potential"), ("elastic", "elastic"),
                        ("total_energy", "total")):
        assert float(last[column]) == energy[key]
    pairs = sim.contacts()[0]
    assert int(last["contacts"]) == len(pairs)
    assert float(last["coordination"]) == pytest.approx(2 * len(pairs) / sim.n)
    assert float(last["time"]) == sim.time
    walls = sim.wall_forces().by_wall()
    for wall, force in walls.items():
        assert [float(last[f"force_{wall}_{a}"]) for a in "xyz"] == force.tolist()
    assert float(last["force_z-_z"]) < 0  # the bed pushes the floor down
    for phase in ("integration", "forces", "walls", "pair_search"):
        assert float(last[f"seconds_{phase}"]) > 0
    summary = (out / "summary.txt").read_text()
    assert "Loop time of" in summary and "Forces" in summary and "Pair list builds" in summary


def test_resting_sphere_pushes_the_floor_with_its_weight(tmp_path):
    """Force on the wall z- of one sphere at rest on it equals its weight."""
    text = """
[box]
lo = [0.0, 0.0, 0.0]
hi = [0.01, 0.01, 0.01]
[particles]
count = 1
radius = 1.0e-3
region = { lo = [0.004, 0.004, 0.0], hi = [0.0063, 0.0063, 0.0023] }
[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.1
friction = 0.5
[run]
steps = 6000
threads = 1
[output.log]
every = 6000
"""
    scene = parse_scene(text)
    result = run_scene(scene, directory=tmp_path, quiet=True)
    sim = result.simulation
    with open(tmp_path / "log.csv") as handle:
        last = list(csv.DictReader(handle))[-1]
    weight = float(sim.masses[0]) * 9.81
    assert abs(float(sim.velocities[0, 2])) < 1e-4
    assert float(last["force_z-_z"]) == pytest.approx(-weight, rel=1e-3)
    for wall in ("x-", "x+", "y-", "y+", "z+"):
        assert float(last[f"force_{wall}_x"]) == 0.0
