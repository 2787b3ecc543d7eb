"""Meshes in scene files ([[meshes]]) and in the VTK output (a .pvd series per mesh)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from grainsim.boundaries.mesh import cylinder
from grainsim.io import SceneError, parse_scene, run_scene

SCENE = """\
[box]
lo = [-0.022, -0.006, -0.022]
hi = [0.022, 0.006, 0.022]
walls = []

[particles]
count = 30
radius = 1.0e-3
region = { lo = [-0.01, -0.004, -0.012], hi = [0.01, 0.004, 0.0] }
arrangement = "lattice"
seed = 2

[[meshes]]
name = "drum"
MESH

[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5

[materials.steel]
density = 7800.0
youngs_modulus = 2.0e7
poisson_ratio = 0.3
restitution = 0.7
friction = 0.3

[physics]
types = ["glass"]

[run]
steps = 60
threads = 1

[output.vtk]
every = 30

[output.log]
every = 30
"""

GENERATED = """shape = "cylinder"
params = { radius = 0.02, length = 0.01, segments = 24, axis = [0.0, 1.0, 0.0] }
material = "steel"
rotate = { point = [0.0, 0.0, 0.0], axis = [0.0, 1.0, 0.0], angular_velocity = 5.0 }"""


def test_scene_with_a_generated_rotating_mesh_writes_a_moving_series(tmp_path):
    vtk = pytest.importorskip("vtk")
    path = tmp_path / "drum.toml"
    path.write_text(SCENE.replace("MESH", GENERATED))
    result = run_scene(path, directory=tmp_path / "out", quiet=True)
    assert result.status == "completed"
    out = tmp_path / "out"
    # The series: one file per output step, listed in mesh_drum.pvd with its time.
    entries = ET.parse(out / "mesh_drum.pvd").getroot().findall("./Collection/DataSet")
    particles = ET.parse(out / "particles.pvd").getroot().findall("./Collection/DataSet")
    assert len(entries) == len(particles) == 3  # steps 0, 30, 60
    assert [e.get("file") for e in entries] == \
        [p.get("file").replace("particles", "mesh_drum") for p in particles]
    points = []
    for e in entries:
        reader = vtk.vtkXMLUnstructuredGridReader()
        reader.SetFileName(str(out / e.get("file")))
        reader.Update()
        grid = reader.GetOutput()
        assert grid.GetNumberOfCells() == 24 * 2 + 2 * 24
        from vtk.util.numpy_support import vtk_to_numpy
        points.append(vtk_to_numpy(grid.GetPoints().GetData()))
    drum = cylinder(0.02, 0.01, segments=24, axis=(0, 1, 0)).rotating((0, 0, 0), (0, 1, 0),
                                                                     5.0)
    for e, p in zip(entries, points):
        np.testing.assert_allclose(p, drum.vertices_at(float(e.get("timestep"))), atol=1e-15)
    assert np.abs(points[2] - points[0]).max() > 1e-5  # it moved
    header = (out / "log.csv").read_text().split("\n")[0]
    assert "mesh_drum_tz" in header and "seconds_meshes" in header


def test_scene_mesh_from_file_with_scale_and_round_trip(tmp_path):
    cylinder(20.0, 10.0, segments=24, axis=(0, 1, 0)).to_file(tmp_path / "drum_mm.stl")
    text = SCENE.replace("MESH", 'file = "drum_mm.stl"\nscale = 1e-3\nmove = [0.0, 0.0, 0.0]')
    scene = parse_scene(text, tmp_path / "s.toml")
    sim = scene.build_simulation()
    lo, hi = sim.meshes[0].bounds
    np.testing.assert_allclose(hi, [0.02, 0.005, 0.02], rtol=1e-6)
    again = parse_scene(scene.to_toml(), tmp_path / "s.toml")
    assert again.config == scene.config


@pytest.mark.parametrize("mesh, key, message", [
    ('shape = "sphere"', "meshes[0].shape", "unknown value"),
    ('shape = "cylinder"\nparams = { radius = 0.02 }', "meshes[0].params",
     "missing required key"),
    ('shape = "cylinder"\nparams = { radius = 0.02, length = 0.01, wobble = 1 }',
     "meshes[0].params.wobble", "unknown key"),
    ('file = "nowhere.stl"', "meshes[0]", "does not exist"),
    ('shape = "cylinder"\nfile = "a.stl"', "meshes[0]", "exactly one of"),
    (GENERATED.replace('"steel"', '"gold"'), "meshes[0].material", "unknown value"),
    ('shape = "cylinder"\nparams = { radius = 0.02, length = 0.01 }\n'
     'rotate = { point = [0.0, 0.0, 0.0], axis = [0.0, 1.0] , angular_velocity = 1.0 }',
     "meshes[0].rotate.axis", "list of 3 numbers"),
    ('shape = "cylinder"\nparams = { radius = -0.02, length = 0.01 }', "meshes[0]",
     "radius must be positive"),
])
def test_scene_mesh_errors_name_line_and_key(tmp_path, mesh, key, message):
    text = SCENE.replace("MESH", mesh)
    with pytest.raises(SceneError, match=message) as info:
        parse_scene(text, tmp_path / "bad.toml")
    assert info.value.key == key
    first = text.split("\n").index("[[meshes]]") + 1
    assert first <= info.value.line <= first + 2 + mesh.count("\n")  # in the mesh's table
    assert str(tmp_path / "bad.toml") in str(info.value)


def test_interrupted_scene_with_a_rotating_mesh_resumes_bit_identically(tmp_path):
    from grainsim.io import resume_run

    path = tmp_path / "drum.toml"
    path.write_text(SCENE.replace("MESH", GENERATED))
    assert run_scene(path, directory=tmp_path / "straight", quiet=True).status == "completed"
    first = run_scene(path, directory=tmp_path / "split", quiet=True, stop_at=40)
    assert first.status == "interrupted"
    resumed = resume_run(first.checkpoint, quiet=True)
    assert resumed.status == "completed"
    a = (tmp_path / "straight" / "log.csv").read_text().split("\n")
    b = (tmp_path / "split" / "log.csv").read_text().split("\n")
    columns = a[0].split(",")
    keep = [k for k, c in enumerate(columns) if "seconds" not in c]
    assert a[0] == b[0]
    assert [[r.split(",")[k] for k in keep] for r in a[1:] if r] == \
        [[r.split(",")[k] for k in keep] for r in b[1:] if r]
    assert "mesh_drum_fz" in columns


STATIC = 'shape = "cylinder"\nparams = { radius = 0.02, length = 0.01, segments = 24, ' \
         'axis = [0.0, 1.0, 0.0] }\nmaterial = "steel"'


def _listed(pvd):
    return [e.get("file") for e in ET.parse(pvd).getroot().findall("./Collection/DataSet")]


def test_a_static_mesh_is_written_once_and_listed_at_every_frame(tmp_path, monkeypatch):
    import grainsim.io.vtk as vtk_module

    built = []
    real = vtk_module.triangle_mesh
    monkeypatch.setattr(vtk_module, "triangle_mesh",
                        lambda sim, k: built.append(k) or real(sim, k))
    path = tmp_path / "drum.toml"
    path.write_text(SCENE.replace("MESH", STATIC))
    run_scene(path, directory=tmp_path / "out", quiet=True)
    assert built == [0]        # written at the first frame only, not at steps 30 and 60
    out = tmp_path / "out"
    assert _listed(out / "mesh_drum.pvd") == ["mesh_drum.vtu"] * 3   # steps 0, 30, 60
    assert len(_listed(out / "particles.pvd")) == 3
    assert sorted(p.name for p in out.glob("mesh_*")) == ["mesh_drum.pvd", "mesh_drum.vtu"]


def test_mesh_frames_are_run_outputs_refused_overwritten_and_carried(tmp_path):
    from grainsim.io import resume_run
    from grainsim.io.output_folder import OutputFolderError

    path = tmp_path / "drum.toml"
    path.write_text(SCENE.replace("MESH", GENERATED))
    out = tmp_path / "out"
    first = run_scene(path, directory=out, quiet=True, stop_at=40)
    frames = sorted(p.name for p in out.glob("mesh_drum_*.vtu"))
    assert frames == ["mesh_drum_000000.vtu", "mesh_drum_000030.vtu"]
    # Another run into the folder is refused: the mesh frames are in its way too.
    only_mesh = tmp_path / "only_mesh"
    only_mesh.mkdir()
    (only_mesh / "mesh_drum_000090.vtu").write_text("stale")
    with pytest.raises(OutputFolderError, match="mesh_drum_000090.vtu"):
        run_scene(path, directory=only_mesh, quiet=True)
    # --overwrite deletes them first: no stale frame is left beside the new index.
    run_scene(path, directory=only_mesh, quiet=True, overwrite=True)
    assert not (only_mesh / "mesh_drum_000090.vtu").exists()
    # Resuming elsewhere carries the mesh frames the index lists, so it lists files beside it.
    elsewhere = tmp_path / "elsewhere"
    resume_run(first.checkpoint, directory=elsewhere, quiet=True)
    listed = _listed(elsewhere / "mesh_drum.pvd")
    assert listed[:2] == frames and len(listed) == 3
    assert all((elsewhere / name).is_file() for name in listed)


def test_overwrite_never_deletes_a_mesh_file_the_scene_reads(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    cylinder(0.02, 0.01, segments=24, axis=(0, 1, 0)).to_file(out / "mesh_drum.stl")
    import meshio
    meshio.write(out / "mesh_drum.vtu", meshio.read(out / "mesh_drum.stl"))
    path = out / "drum.toml"
    path.write_text(SCENE.replace("MESH", 'file = "mesh_drum.vtu"\nmaterial = "steel"'))
    from grainsim.io.output_folder import OutputFolderError
    with pytest.raises(OutputFolderError):
        run_scene(path, directory=out, quiet=True, overwrite=True)
    assert (out / "mesh_drum.vtu").is_file()
