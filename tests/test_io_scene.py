"""Scene files: round trips, every bad-file rule, particle files, and file == Python."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

import grainsim
from grainsim.io import SceneError, load_particles, parse_scene, read_scene, save_particles
from grainsim.io.scene import dump_toml

BASE = """\
[box]
lo = [0.0, 0.0, 0.0]
hi = [0.01, 0.01, 0.02]
walls = ["x-", "x+", "y-", "y+", "z-"]

[particles]
count = 60
radius = { distribution = "uniform", min = 0.5e-3, max = 0.8e-3 }
seed = 3
velocity = [0.0, 0.0, -0.1]

[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5

[physics]
model = "hertz"
gravity = [0.0, 0.0, -9.81]

[grid]
kind = "center"
skin = 0.2e-3

[run]
steps = 40
dt = 1.0e-5
threads = 1

[output.log]
every = 10
"""


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def line_of(text: str, pattern: str) -> int:
    """1-based line of the first line matching ``pattern``."""
    for number, line in enumerate(text.splitlines(), start=1):
        if re.search(pattern, line):
            return number
    raise AssertionError(f"{pattern!r} not in text")


def final_state(sim):
    return sim.positions, sim.velocities, sim.angular_velocities, sim.contacts()[1]


# ---- round trips -----------------------------------------------------------------------
def test_scene_round_trip_keeps_config_and_simulation(tmp_path):
    first = read_scene(write(tmp_path, BASE))
    text = first.to_toml()
    second = parse_scene(text, tmp_path / "again.toml")
    second.config["output"]["directory"] = first.config["output"]["directory"]
    assert second.config == first.config
    assert dump_toml(second.config) == dump_toml(first.config)
    # Defaults are explicit in the written text.
    for default in ('arrangement = "lattice"', 'cell_size = "auto"', "max_overlap = 0.25",
                    "reorder_every = 20"):
        assert default in text
    a, b = first.build_simulation(), second.build_simulation()
    a.run(40)
    b.run(40)
    for x, y in zip(final_state(a), final_state(b)):
        np.testing.assert_array_equal(x, y)


def test_round_trip_with_particle_file_and_several_materials(tmp_path):
    rng = np.random.default_rng(0)
    n = 27
    grid = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    positions = 1e-3 + 2.5e-3 * grid + rng.uniform(-1e-4, 1e-4, (n, 3))
    radii = rng.uniform(0.8e-3, 1.0e-3, n)
    types = rng.integers(0, 2, n)
    save_particles(tmp_path / "bed.csv", positions, radii, types=types)
    text = (BASE.replace('count = 60\nradius = { distribution = "uniform", min = 0.5e-3, '
                         'max = 0.8e-3 }\nseed = 3\nvelocity = [0.0, 0.0, -0.1]\n',
                         'file = "bed.csv"\n')
            + "\n[materials.steel]\ndensity = 7800.0\nyoungs_modulus = 2.0e7\n"
              "poisson_ratio = 0.28\nrestitution = 0.7\nfriction = 0.3\n")
    text = text.replace('model = "hertz"', 'model = "hertz"\ntypes = ["glass", "steel"]\n'
                                           'wall_material = "steel"')
    scene = read_scene(write(tmp_path, text))
    again = parse_scene(scene.to_toml(), tmp_path / "elsewhere" / "copy.toml")
    again.config["output"]["directory"] = scene.config["output"]["directory"]
    assert again.config == scene.config
    np.testing.assert_array_equal(again.particles.types, types)
    sim = scene.build_simulation()
    assert [m.density for m in sim.materials] == [2500.0, 7800.0]
    assert sim.wall_material.density == 7800.0


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_particle_file_round_trip_is_exact(tmp_path, suffix):
    rng = np.random.default_rng(1)
    n = 50
    data = dict(positions=rng.random((n, 3)), radii=rng.uniform(0.1, 0.2, n),
                velocities=rng.normal(size=(n, 3)), angular_velocities=rng.normal(size=(n, 3)),
                types=rng.integers(0, 3, n))
    path = save_particles(tmp_path / f"p{suffix}", **data)
    loaded = load_particles(path)
    np.testing.assert_array_equal(loaded.positions, data["positions"])
    np.testing.assert_array_equal(loaded.radii, data["radii"])
    np.testing.assert_array_equal(loaded.velocities, data["velocities"])
    np.testing.assert_array_equal(loaded.angular_velocities, data["angular_velocities"])
    np.testing.assert_array_equal(loaded.types, data["types"])


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_loaded_particle_file_runs_like_python_arrays(tmp_path, suffix):
    """The same particles from a file and from Python give the same run, bit for bit."""
    scene = parse_scene(BASE)
    p = scene.particles
    rng = np.random.default_rng(7)
    velocities = rng.normal(0.0, 0.3, p.positions.shape)
    save_particles(tmp_path / f"bed{suffix}", p.positions, p.radii, velocities=velocities)
    text = BASE.replace('count = 60\nradius = { distribution = "uniform", min = 0.5e-3, '
                        'max = 0.8e-3 }\nseed = 3\nvelocity = [0.0, 0.0, -0.1]\n',
                        f'file = "bed{suffix}"\n')
    from_file = grainsim.load_scene(write(tmp_path, text))
    material = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                                 restitution=0.5, friction=0.5)
    in_python = grainsim.Simulation.from_arrays(
        p.positions, p.radii, velocities=velocities, box=((0, 0, 0), (0.01, 0.01, 0.02)),
        walls=("x-", "x+", "y-", "y+", "z-"), material=material, model="hertz",
        grid="center", skin=0.2e-3, dt=1e-5, gravity=(0.0, 0.0, -9.81))
    touched = []
    in_python.add_writer(lambda sim: touched.append(len(sim.contacts()[0])), grainsim.Periodic(10))
    from_file.run(200)
    in_python.run(200)
    assert from_file.step_count == in_python.step_count == 200
    assert max(touched) > 0, "no contact: the comparison would be weak"
    for x, y in zip(final_state(from_file), final_state(in_python)):
        np.testing.assert_array_equal(x, y)


def test_generated_particles_follow_the_spec():
    scene = parse_scene(BASE)
    p = scene.particles
    assert len(p) == 60
    assert p.radii.min() >= 0.5e-3 and p.radii.max() <= 0.8e-3
    np.testing.assert_array_equal(p.velocities, np.tile([0.0, 0.0, -0.1], (60, 1)))
    # Lattice arrangement: no two spheres touch, none touches the box.
    d = np.linalg.norm(p.positions[:, None] - p.positions[None], axis=-1)
    r = p.radii[:, None] + p.radii[None]
    np.fill_diagonal(d, np.inf)
    assert (d > r).all()
    assert ((p.positions - p.radii[:, None]) > 0).all()
    # The same seed, the same particles; another seed, others.
    np.testing.assert_array_equal(parse_scene(BASE).particles.positions, p.positions)
    other = parse_scene(BASE.replace("seed = 3", "seed = 4")).particles
    assert not np.array_equal(other.radii, p.radii)


def _digest(*arrays) -> str:
    digest = hashlib.sha256()
    for array in arrays:
        digest.update(np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<")).tobytes())
    return digest.hexdigest()


def test_settle_example_particles_are_unchanged():
    """The particles examples/settle.toml generates, bit for bit (digest of issue 12's code)."""
    p = read_scene(Path(__file__).parent.parent / "examples" / "settle.toml").particles
    assert len(p) == 3000 and p.angular_velocities is None
    assert p.positions[0].tolist() == [0.0013213627302060963, 0.0013296605072681779,
                                       0.0014457007916337133]
    assert _digest(p.positions, p.radii, p.velocities, p.types) == \
        "dee110b5a24844c5ec3fd5daf288717335c88a7ad39e580dce92095c968cbe63"


def test_time_and_intervals_in_seconds():
    text = BASE.replace("steps = 40", "time = 0.0004").replace("every = 10", "interval = 1e-4")
    scene = parse_scene(text)
    assert scene.total_steps(1e-5) == 40
    assert scene.every("log", 1e-5) == 10
    assert scene.every("vtk", 1e-5) == 0


# ---- bad scene files -------------------------------------------------------------------
def edit(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


BAD_SCENES = {
    # name: (text, key named, pattern of the line named or None, words in the message)
    "unknown table": (BASE + "\n[solver]\nx = 1\n", "solver", r"^\[solver\]", "unknown key"),
    "unknown key": (edit("walls = [", "wals = 3\nwalls = ["), "box.wals", r"^wals", "unknown"),
    "unknown material key": (edit("density = 2500.0", "densty = 2500.0"),
                             "materials.glass.densty", r"^densty", "unknown key"),
    "unknown inline key": (edit("max = 0.8e-3", "maxi = 0.8e-3"), "particles.radius.maxi",
                           r"^radius", "unknown key"),
    "wrong type vector": (edit("lo = [0.0, 0.0, 0.0]", 'lo = "origin"'), "box.lo", r"^lo =",
                          "3 numbers"),
    "wrong type int": (edit("count = 60", "count = 60.5"), "particles.count", r"^count",
                       "integer"),
    "wrong type string": (edit("steps = 40", 'steps = "40"'), "run.steps", r"^steps",
                          "integer"),
    "wrong type bool": (BASE + '\n[output.vtk]\nevery = 10\ncontacts = "yes"\n',
                        "output.vtk.contacts", r'^contacts = "yes"', "boolean"),
    "wrong type number": (edit("friction = 0.5", "friction = true"),
                          "materials.glass.friction", r"^friction", "number"),
    "missing box": (BASE.replace("[box]\nlo = [0.0, 0.0, 0.0]\nhi = [0.01, 0.01, 0.02]\n"
                                 'walls = ["x-", "x+", "y-", "y+", "z-"]\n', ""),
                    "", None, "box"),
    "missing box.hi": (edit("hi = [0.01, 0.01, 0.02]\n", ""), "box", r"^\[box\]", "box.hi"),
    "missing run length": (edit("steps = 40\n", ""), "run", r"^\[run\]", "run.steps"),
    "missing friction": (edit("friction = 0.5\n", ""), "materials.glass",
                         r"^\[materials.glass\]", "friction"),
    "missing radius": (edit('radius = { distribution = "uniform", min = 0.5e-3, '
                            'max = 0.8e-3 }\n', ""), "particles", r"^\[particles\]",
                       "radius"),
    "both steps and time": (edit("steps = 40", "steps = 40\ntime = 1.0"), "run", r"^\[run\]",
                            "exactly one"),
    "lo not below hi": (edit("hi = [0.01, 0.01, 0.02]", "hi = [0.01, 0.0, 0.02]"), "box.hi",
                        r"^hi = \[0.01, 0.0", "lo < hi"),
    "region outside box": (edit("seed = 3", "seed = 3\nregion = { lo = [0.0, 0.0, 0.0], "
                                            "hi = [0.01, 0.01, 0.5] }"),
                           "particles.region", r"^region", "not inside the box"),
    "too many particles": (edit("count = 60", "count = 6000"), "particles.count", r"^count",
                           "do not fit"),
    "min above max": (edit("min = 0.5e-3", "min = 0.9e-3"), "particles.radius.min",
                      r"^radius", "exceeds"),
    "unknown model": (edit('model = "hertz"', 'model = "hertzz"'), "physics.model", r"^model",
                      "unknown value"),
    "unknown wall": (edit('"z-"]', '"z-", "top"]'), "box.walls[5]", r"^walls", "unknown"),
    "unknown grid": (edit('kind = "center"', 'kind = "octree"'), "grid.kind", r"^kind",
                     "unknown value"),
    "bad restitution": (edit("restitution = 0.5", "restitution = 1.5"),
                        "materials.glass.restitution", r"^restitution", "restitution"),
    "negative skin": (edit("skin = 0.2e-3", "skin = -1.0"), "grid.skin", r"^skin", ">= 0"),
    "unknown type material": (edit('model = "hertz"', 'model = "hertz"\ntypes = ["steel"]'),
                              "physics.types[0]", r"^types", "unknown value"),
    "several materials, no types": (BASE + "\n[materials.steel]\ndensity = 7800.0\n"
                                           "youngs_modulus = 2e7\npoisson_ratio = 0.3\n"
                                           "restitution = 0.5\nfriction = 0.3\n",
                                    "physics.types", r"^\[physics\]", "several materials"),
    "linear without stiffness": (edit('model = "hertz"', 'model = "linear"'),
                                 "materials.glass", r"^\[materials.glass\]", "normal_stiffness"),
    "file and count": (edit("count = 60", 'file = "x.csv"\ncount = 60'), "particles.count",
                       r"^count", "not both"),
    "not toml": (edit("seed = 3", "seed = = 3"), None, r"^seed", "not valid TOML"),
    "wall on a periodic axis": (edit("walls = [", 'periodic = ["x"]\nwalls = ['),
                                "box.walls[0]", r"^walls", "periodic axis 'x'"),
    "unknown periodic axis": (edit("walls = [", 'periodic = ["w"]\nwalls = ['),
                              "box.periodic[0]", r"^periodic", "'w'"),
}


@pytest.mark.parametrize("name", sorted(BAD_SCENES))
def test_bad_scene_names_key_file_and_line(tmp_path, name):
    text, key, line_pattern, words = BAD_SCENES[name]
    path = write(tmp_path, text)
    with pytest.raises(SceneError) as info:
        read_scene(path)
    error = info.value
    message = str(error)
    assert str(path) in message
    assert words in message, message
    if key:
        assert error.key == key, message
        assert key in message
    if line_pattern is not None:
        assert error.line == line_of(text, line_pattern), message
        assert f":{error.line}:" in message


def test_engine_rejection_is_a_scene_error_before_running(tmp_path):
    """Overlaps beyond max_overlap (random arrangement, dense) fail before any step."""
    text = edit("seed = 3", 'seed = 3\narrangement = "random"').replace("count = 60",
                                                                        "count = 400")
    scene = read_scene(write(tmp_path, text))
    with pytest.raises(SceneError, match="overlap"):
        scene.build_simulation()


# ---- bad particle files ----------------------------------------------------------------
GOOD_CSV = "x,y,z,radius,vx,vy,vz,type\n" + "".join(
    f"{0.002 + 0.002 * k},0.005,0.005,0.0008,0.0,0.0,0.0,0\n" for k in range(4))

BAD_CSV = {
    "missing column": (GOOD_CSV.replace("radius,", "r,"), "r", 1, "unknown column"),
    "missing required": ("x,y,z\n1,2,3\n", "radius", 1, "missing required column"),
    "partial group": (GOOD_CSV.replace(",vy,", ",wy,"), "vy", 1, "go together"),
    "nan": (GOOD_CSV.replace("0.006,0.005,0.005,0.0008", "0.006,nan,0.005,0.0008"), "y", 4,
            "not a finite"),
    "inf": (GOOD_CSV.replace("0.004,0.005,0.005,0.0008,0.0", "0.004,0.005,0.005,0.0008,inf"),
            "vx", 3, "not a finite"),
    "not a number": (GOOD_CSV.replace("0.008,0.005", "0.008,abc"), "y", 5, "not a number"),
    "negative radius": (GOOD_CSV.replace("0.004,0.005,0.005,0.0008",
                                         "0.004,0.005,0.005,-0.0008"), "radius", 3, "positive"),
    "short row": (GOOD_CSV + "0.001,0.002\n", None, 6, "values for"),
    "fractional type": (GOOD_CSV.replace("0.0,0.0,0.0,0\n", "0.0,0.0,0.0,0.5\n", 1), "type", 2,
                        "integer"),
    "outside box": (GOOD_CSV.replace("0.006,0.005,0.005", "0.006,0.5,0.005"), None, 4,
                    "outside the box"),
    "unknown type": (GOOD_CSV.replace("0.0,0.0,0.0,0\n", "0.0,0.0,0.0,2\n", 1), None, 2,
                     "physics.types"),
    "empty": ("# nothing\n", None, None, "empty"),
}


def file_scene(name: str) -> str:
    return BASE.replace('count = 60\nradius = { distribution = "uniform", min = 0.5e-3, '
                        'max = 0.8e-3 }\nseed = 3\nvelocity = [0.0, 0.0, -0.1]\n',
                        f'file = "{name}"\n')


@pytest.mark.parametrize("name", sorted(BAD_CSV))
def test_bad_csv_names_file_line_and_column(tmp_path, name):
    content, column, line, words = BAD_CSV[name]
    (tmp_path / "bed.csv").write_text(content)
    with pytest.raises(SceneError) as info:
        read_scene(write(tmp_path, file_scene("bed.csv")))
    error = info.value
    assert error.path == tmp_path / "bed.csv", str(error)
    assert words in str(error), str(error)
    assert error.line == line, str(error)
    if column is not None:
        assert error.key == column, str(error)
        assert f"{column}: " in str(error)


def test_good_csv_loads(tmp_path):
    (tmp_path / "bed.csv").write_text(GOOD_CSV)
    scene = read_scene(write(tmp_path, file_scene("bed.csv")))
    assert len(scene.particles) == 4


@pytest.mark.parametrize("case", ["missing", "nan", "ragged", "unknown"])
def test_bad_npz_names_file_and_column(tmp_path, case):
    columns = {"x": np.full(3, 0.005), "y": np.full(3, 0.005), "z": [0.002, 0.005, 0.008],
               "radius": np.full(3, 0.001)}
    expected = {"missing": "radius", "nan": "z", "ragged": "y", "unknown": "colour"}[case]
    if case == "missing":
        del columns["radius"]
    elif case == "nan":
        columns["z"] = [0.002, np.nan, 0.008]
    elif case == "ragged":
        columns["y"] = np.full(2, 0.005)
    else:
        columns["colour"] = np.zeros(3)
    np.savez(tmp_path / "bed.npz", **columns)
    with pytest.raises(SceneError) as info:
        read_scene(write(tmp_path, file_scene("bed.npz")))
    assert info.value.path == tmp_path / "bed.npz"
    assert info.value.key == expected, str(info.value)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(SceneError, match="scene file not found"):
        read_scene(tmp_path / "nope.toml")
    with pytest.raises(SceneError, match="particle file not found") as info:
        read_scene(write(tmp_path, file_scene("nope.csv")))
    assert info.value.path == tmp_path / "nope.csv"


def test_examples_are_valid_scenes():
    examples = sorted((Path(__file__).parent.parent / "examples").glob("*.toml"))
    assert examples, "no example scenes"
    for path in examples:
        scene = read_scene(path)
        assert scene.total_steps(1e-5) > 0
        text = path.read_text()
        assert text.count("#") >= 10, f"{path.name} should be commented"
