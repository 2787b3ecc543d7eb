"""Periodic boundaries in the Simulation: wrapping, image counters, forces across faces."""

import numpy as np
import pytest

import grainsim
from grainsim.io import parse_scene
from grainsim.io.checkpoint import load_checkpoint, save_checkpoint

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)


def test_a_free_particle_crosses_the_faces_and_keeps_moving():
    box = ([0.0, 0.0, 0.0], [0.02, 0.02, 0.02])
    v = [3.0, -2.0, 0.0]
    sim = grainsim.Simulation.from_arrays([[0.019, 0.001, 0.01]], [1e-3], velocities=[v],
                                          box=box, periodic=("x", "y"), material=MAT,
                                          gravity=(0, 0, 0), dt=1e-5)
    assert sim.box.walls == ("z-", "z+")
    sim.run(2000)   # 6 cm along x, 4 cm along y: three and two box lengths
    np.testing.assert_array_equal(sim.velocities, [v])   # no force, no change
    x = sim.positions[0]
    assert np.all((x[:2] >= 0.0) & (x[:2] < 0.02)) and x[2] == 0.01
    assert sim.images.tolist() == [[3, -2, 0]]
    expected = np.array([0.019, 0.001, 0.01]) + 2000 * 1e-5 * np.array(v)
    np.testing.assert_allclose(sim.unwrapped_positions[0], expected, rtol=0, atol=1e-15)


def _pair(offset_x, box_length=1.0):
    """Two spheres of radius 1/16 overlapping along x, at exactly representable places."""
    x = np.array([[offset_x + 7.0 / 128, 0.5, 0.5], [offset_x - 1.0 / 16, 0.5, 0.5]])
    return x


@pytest.mark.parametrize("grid", ["center", "overlap", "hierarchical", "brute"])
def test_a_pair_across_the_face_feels_what_it_feels_in_the_middle(grid):
    """Bit for bit at the first evaluation (the separations are exact); to rounding later."""
    box = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    kw = dict(box=box, material=MAT, gravity=(0, 0, 0), grid=grid, dt=2e-5,
              velocities=[[-0.25, 0.125, 0.0625], [0.5, -0.25, 0.0]],
              angular_velocities=[[1.0, 2.0, -4.0], [0.0, 8.0, 0.0]])
    across = _pair(0.0) % 1.0   # sphere 1 at 1 - 1/16, its image at -1/16
    middle = _pair(0.5)
    a = grainsim.Simulation.from_arrays(across, [1 / 16, 1 / 16], periodic=("x",),
                                        walls=(), **kw)
    b = grainsim.Simulation.from_arrays(middle, [1 / 16, 1 / 16], walls=(), **kw)
    fa, fb = a.contact_forces(), b.contact_forces()
    assert fa.shifts.tolist() == [[-1, 0, 0]] and fb.shifts.tolist() == [[0, 0, 0]]
    for name in ("normal", "tangential", "overlap", "branch"):
        np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name), err_msg=name)
    np.testing.assert_array_equal(a.forces, b.forces)
    np.testing.assert_array_equal(a.torques, b.torques)
    assert a.energy()["elastic"] == b.energy()["elastic"] > 0
    a.run(300)
    b.run(300)
    # Coordinates near 0 and near 0.5 round differently: equal within rounding.
    np.testing.assert_allclose(a.velocities, b.velocities, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.unwrapped_positions - [[0, 0, 0], [1.0, 0, 0]],
                               b.positions - [[0.5, 0, 0], [0.5, 0, 0]], rtol=0, atol=1e-13)


def _gas(n=300, seed=1, axes=("x", "y", "z"), side=0.03):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.6e-3, 1e-3, n)
    # A jittered lattice (no initial overlaps) filling the periodic box.
    k = int(np.ceil(n ** (1 / 3)))
    idx = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    x = (idx + 0.5) * (side / k) + rng.uniform(-2e-4, 2e-4, (n, 3))
    v = rng.normal(0.0, 0.5, (n, 3))
    return x, r, v, ([0.0] * 3, [side] * 3)


def test_momentum_is_conserved_in_a_periodic_gas():
    x, r, v, box = _gas()
    sim = grainsim.Simulation.from_arrays(x, r, velocities=v, box=box,
                                          periodic=("x", "y", "z"), material=MAT,
                                          gravity=(0, 0, 0), dt=2e-6)
    assert sim.box.walls == ()
    p0 = (sim.masses[:, None] * sim.velocities).sum(axis=0)
    scale = float(np.sum(sim.masses * np.linalg.norm(sim.velocities, axis=1)))
    crossed = 0
    for _ in range(10):
        sim.run(200)
        f = sim.contact_forces()
        crossed += int(np.count_nonzero(f.shifts.any(axis=1)))
    p1 = (sim.masses[:, None] * sim.velocities).sum(axis=0)
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-12 * scale)
    assert crossed > 0                         # collisions through the faces happened
    assert np.abs(sim.images).sum() > 20      # and particles went around
    assert sim.stats["contacts"] >= 0 and sim.n_active == len(r)


def _chute(**kw):
    """A small chute: periodic x and y, a frozen rough base, gravity tilted 26 degrees."""
    rng = np.random.default_rng(7)
    side, height = 0.012, 0.016
    base_k = 12
    bx, by = np.meshgrid((np.arange(base_k) + 0.5) * side / base_k,
                         (np.arange(base_k) + 0.5) * side / base_k, indexing="ij")
    base = np.stack([bx.ravel(), by.ravel(), np.full(bx.size, 0.5e-3)], axis=1)
    k = 8
    idx = np.stack(np.meshgrid(np.arange(k), np.arange(k), np.arange(6), indexing="ij"),
                   -1).reshape(-1, 3)
    flow = (idx + 0.5) * [side / k, side / k, 1.6e-3] + [0, 0, 1.05e-3]
    flow += rng.uniform(-1e-4, 1e-4, flow.shape)
    x = np.concatenate([base, flow])
    r = np.concatenate([np.full(len(base), 0.5e-3), rng.uniform(0.55e-3, 0.7e-3, len(flow))])
    frozen = np.arange(len(x)) < len(base)
    v = np.where(frozen[:, None], 0.0, [[0.5, 0.0, -0.5]])   # thrown onto the base
    g = 9.81 * np.array([np.sin(np.radians(26)), 0.0, -np.cos(np.radians(26))])
    options = dict(box=([0, 0, 0], [side, side, height]), periodic=("x", "y"),
                   walls=("z-",), material=MAT, frozen=frozen, gravity=g, dt=5e-6,
                   velocities=v)
    options.update(kw)
    return x, r, options


def _run_chute(steps, **kw):
    x, r, options = _chute(**kw)
    return grainsim.Simulation.from_arrays(x, r, **options).run(steps)


def test_a_chute_flows_and_is_deterministic_across_grids_threads_and_skins():
    ref = _run_chute(1500, grid="center", threads=1)
    assert ref.images[:, 0].max() >= 0 and ref.box.walls == ("z-",)
    frozen = ref.frozen
    assert np.all(ref.velocities[frozen] == 0.0)
    assert ref.velocities[~frozen, 0].mean() > 0.0   # downhill along x
    assert np.count_nonzero(ref.contact_forces().shifts.any(axis=1)) > 0
    for kw in (dict(grid="overlap", threads=2), dict(grid="hierarchical", skin=0.05e-3),
               dict(grid="auto", skin=0.3e-3, reorder_every=1), dict(grid="brute")):
        other = _run_chute(1500, **kw)
        for name in ("positions", "velocities", "angular_velocities", "images"):
            np.testing.assert_array_equal(getattr(other, name), getattr(ref, name),
                                          err_msg=f"{kw} {name}")


def test_resumed_periodic_run_is_bit_identical(tmp_path):
    whole = _run_chute(1200)
    half = _run_chute(600)
    state = half.state_dict()
    assert state["format"] == 2 and state["images"].shape == (half.n, 3)
    assert state["pair_shifts"].shape == (len(state["pairs"]), 3)
    assert np.abs(state["pair_shifts"]).max() == 1
    again = grainsim.Simulation.from_state_dict(state, **half.config()).run(600)
    path = tmp_path / "chute.npz"
    save_checkpoint(path, half)
    from_file = load_checkpoint(path).run(600)
    for sim in (again, from_file, half.run(600)):
        for name in ("positions", "velocities", "angular_velocities", "images", "forces"):
            np.testing.assert_array_equal(getattr(sim, name), getattr(whole, name), err_msg=name)
        assert sim.stats["rebuilds"] == whole.stats["rebuilds"]


def test_periodic_stress_counts_contacts_across_faces_once():
    sim = _run_chute(800)
    whole = sim.stress()
    f = sim.contact_forces()
    assert np.count_nonzero(f.shifts.any(axis=1)) > 0
    manual = np.einsum("ki,kj->ij", f.force, f.branch) / whole.volume
    walls = sim.wall_forces()
    assert walls.contacts[0] >= 0
    # Regions tiling the box split every contact, those through the faces included.
    lo, hi = sim.box.lo, sim.box.hi
    cuts = [np.linspace(lo[a], hi[a], 3) for a in range(3)]
    total = np.zeros((3, 3))
    for i in range(2):
        for j in range(2):
            for k in range(2):
                region = ([cuts[0][i], cuts[1][j], cuts[2][k]],
                          [cuts[0][i + 1], cuts[1][j + 1], cuts[2][k + 1]])
                part = sim.stress(region)
                total += part.contact * part.volume
    np.testing.assert_allclose(total / whole.volume, whole.contact, rtol=1e-9,
                               atol=1e-9 * np.abs(whole.contact).max())
    # The pair part of the whole box is the plain sum over contacts (weights 1).
    pairs_only = whole.contact - _wall_stress(sim, whole.volume)
    np.testing.assert_allclose(pairs_only, manual, rtol=1e-9,
                               atol=1e-9 * np.abs(manual).max())


def _wall_stress(sim, volume):
    engine = sim.engine
    particles = engine.particles
    forces, touch = engine.walls.contacts_now(particles, engine.model_code, engine.dt)
    out = np.zeros((3, 3))
    order = particles.internal_index()
    for w in range(len(sim.box.walls)):
        rows = np.flatnonzero(touch[w][order])
        x = particles["x"][order][rows]
        points = engine.walls.points(w, particles["x"])[order][rows]
        out += np.einsum("ki,kj->ij", forces[w][order][rows], x - points) / volume
    return out


def test_bad_periodic_settings_are_clear_errors():
    x, r, options = _chute()
    with pytest.raises(ValueError, match=r"wall 'x-' is on the periodic axis 'x'"):
        grainsim.Simulation.from_arrays(x, r, **{**options, "walls": ("x-", "z-")})
    with pytest.raises(ValueError, match=r"along x.*at least 0\.00299\d* long"):
        grainsim.Simulation.from_arrays(x, r, **{**options, "skin": 0.1e-3,
                                                 "box": ([0, 0, 0], [0.0029, 0.012, 0.016])})
    with pytest.raises(ValueError, match="need box"):
        grainsim.Simulation.from_arrays(x, r, **{**options, "box": None})
    with pytest.raises(ValueError, match="axis names"):
        grainsim.Simulation.from_arrays(x, r, **{**options, "periodic": ("q",)})


def test_initial_positions_are_wrapped_with_their_images():
    sim = grainsim.Simulation.from_arrays([[0.025, 0.01, 0.01], [-0.005, 0.01, 0.005]],
                                          [1e-3, 1e-3], box=([0, 0, 0], [0.02, 0.02, 0.02]),
                                          periodic="x", material=MAT, gravity=(0, 0, 0))
    np.testing.assert_allclose(sim.positions, [[0.005, 0.01, 0.01], [0.015, 0.01, 0.005]])
    assert sim.images.tolist() == [[1, 0, 0], [-1, 0, 0]]
    np.testing.assert_allclose(sim.unwrapped_positions, [[0.025, 0.01, 0.01],
                                                         [-0.005, 0.01, 0.005]])


def test_format_1_states_are_still_read():
    x, r, options = _chute()
    options = {**options, "periodic": (), "walls": None, "box": ([0, 0, 0], [0.012] * 2 + [0.016])}
    sim = grainsim.Simulation.from_arrays(x, r, **options).run(50)
    state = sim.state_dict()
    old = {k: v for k, v in state.items()
           if k not in ("images", "verlet_reference_images", "pair_shifts")}
    old["format"] = 1
    again = grainsim.Simulation.from_state_dict(old, **sim.config()).run(50)
    np.testing.assert_array_equal(again.positions, sim.run(50).positions)


def test_scene_file_periodic_box_and_vtk_positions_are_wrapped(tmp_path):
    text = """
[box]
lo = [0.0, 0.0, 0.0]
hi = [0.01, 0.01, 0.02]
periodic = ["x", "y"]
walls = ["z-"]

[particles]
count = 40
radius = 0.6e-3
seed = 3
velocity = [0.5, 0.3, 0.0]

[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5

[physics]
gravity = [0.0, 0.0, -9.81]

[run]
steps = 400
dt = 1.0e-5
threads = 1
"""
    scene = parse_scene(text, tmp_path / "periodic.toml")
    assert scene.config["box"]["periodic"] == ["x", "y"]
    sim = grainsim.Simulation.from_arrays(scene.particles.positions, scene.particles.radii,
                                          velocities=scene.particles.velocities,
                                          **scene.simulation_options())
    assert sim.box.periodic == ("x", "y") and sim.box.walls == ("z-",)
    sim.run(400)
    assert np.abs(sim.images).sum() > 0
    pytest.importorskip("meshio")
    from grainsim.io.vtk import particle_mesh
    points = particle_mesh(sim).points
    assert np.all((points[:, :2] >= 0.0) & (points[:, :2] < 0.01))
    np.testing.assert_array_equal(points, sim.positions)
    # The round trip through TOML keeps the periodic axes.
    again = parse_scene(scene.to_toml(), tmp_path / "again.toml")
    assert again.config["box"]["periodic"] == ["x", "y"]


def test_insertion_checks_overlaps_across_periodic_faces():
    """Particles sit at the upper x face; a region at the lower face fills around their images."""
    box = ([0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    yz = np.stack(np.meshgrid(np.linspace(1e-3, 9e-3, 5), np.linspace(1e-3, 9e-3, 5),
                              indexing="ij"), -1).reshape(-1, 2)
    x = np.column_stack([np.full(len(yz), 0.0096), yz])
    insertion = grainsim.Insertion(region=([0.0, 0.0, 0.0], [0.002, 0.01, 0.01]),
                                   rate=1e7, count=60, radius=0.5e-3, seed=4)
    sim = grainsim.Simulation.from_arrays(x, np.full(len(x), 0.8e-3), box=box,
                                          periodic=("x",), material=MAT, gravity=(0, 0, 0),
                                          dt=1e-6, skin=0.1e-3, insertions=[insertion])
    assert sim.n > len(x)
    found = grainsim.find_contacts(sim.positions, sim.radii, box=box, periodic=("x",))
    assert len(found) == 0    # nothing placed on an image of the particles at x = 9.6 mm
    plain = grainsim.find_contacts(sim.positions, sim.radii)
    assert len(plain) == 0
    near_face = sim.positions[len(x):, 0] < 0.8e-3
    assert near_face.any()    # some were placed where the images reach


ROLLING = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                            restitution=0.5, friction=0.5, rolling_friction=0.1,
                            normal_stiffness=500.0, normal_damping=3000.0)


@pytest.mark.parametrize("model", ["hertz", "hooke"])
def test_periodic_chute_with_rolling_resistance_resumes_bit_identically(model, tmp_path):
    # The features together: periodic faces (pair shifts), a frozen base (infinite m*),
    # EPSD2 rolling history (6 history columns) and either model, through a checkpoint
    # and across thread counts.
    whole = _run_chute(900, material=ROLLING, model=model, rolling_model="epsd2", threads=1)
    assert np.abs(whole.state_dict()["pair_rolling"]).max() > 0.0   # rolling torques held
    half = _run_chute(450, material=ROLLING, model=model, rolling_model="epsd2", threads=2)
    path = tmp_path / "chute.npz"
    save_checkpoint(path, half)
    resumed = load_checkpoint(path).run(450)
    for name in ("positions", "velocities", "angular_velocities", "images", "forces"):
        np.testing.assert_array_equal(getattr(resumed, name), getattr(whole, name),
                                      err_msg=name)
    plain = _run_chute(900, material=ROLLING, model=model, rolling_model="none", threads=1)
    assert not np.array_equal(plain.angular_velocities, whole.angular_velocities)
