"""Checkpoints: resume identical to the bit, SIGINT and SIGKILL leave valid files, the CLI."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from grainsim.cli import main
from grainsim.io import load_checkpoint, read_checkpoint, resume_run, run_scene, save_particles

SCENE = """\
[box]
lo = [0.0, 0.0, 0.0]
hi = {hi}
walls = ["x-", "x+", "y-", "y+", "z-", "z+"]

[particles]
file = "bed.npz"

[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5

[grid]
kind = "{grid}"
skin = 0.1e-3
reorder_every = 1

[run]
steps = {steps}
threads = 1

[output.vtk]
every = {vtk_every}
contacts = true

[output.log]
every = {log_every}
"""

TIMING_COLUMNS = ("seconds_", "wall_seconds")


def compressed_bed(shape, seed=0):
    """Spheres on a lattice slightly tighter than their diameters: thousands of contacts."""
    rng = np.random.default_rng(seed)
    spacing = 1.98e-3
    index = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1)
    positions = spacing * (index.reshape(-1, 3)[:, ::-1] + 0.5)
    n = len(positions)
    radii = rng.uniform(0.97e-3, 1.0e-3, n)
    velocities = rng.normal(0.0, 0.05, (n, 3))
    hi = [spacing * s for s in shape[::-1]]
    return positions, radii, velocities, hi


def make_scene(folder: Path, shape, steps, vtk_every, log_every, grid="center") -> Path:
    positions, radii, velocities, hi = compressed_bed(shape)
    save_particles(folder / "bed.npz", positions, radii, velocities=velocities)
    path = folder / "scene.toml"
    path.write_text(SCENE.format(hi=hi, steps=steps, vtk_every=vtk_every, log_every=log_every,
                                 grid=grid))
    return path


def engine_state(sim):
    pairs, history = sim.contacts()
    return {"positions": sim.positions, "velocities": sim.velocities,
            "angular_velocities": sim.angular_velocities, "forces": sim.forces,
            "torques": sim.torques, "wall_history": sim.wall_history, "pairs": pairs,
            "history": history, "active": sim.active,
            "counters": np.array([sim.step_count, sim.time, sim.rebuilds, sim.reorders,
                                  sim.left])}


def assert_same_state(a, b):
    sa, sb = engine_state(a), engine_state(b)
    for name in sa:
        np.testing.assert_array_equal(sa[name], sb[name], err_msg=name)
    assert a.energy() == b.energy()


def log_without_timings(path: Path):
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    return [{k: v for k, v in row.items() if not k.startswith(TIMING_COLUMNS)} for row in rows]


def vtu_bytes_equal(a: Path, b: Path) -> bool:
    return a.read_bytes() == b.read_bytes()


@pytest.fixture(scope="module")
def checkpoint_runs(tmp_path_factory):
    """An uninterrupted run, and the same run stopped at a checkpoint then resumed."""
    root = tmp_path_factory.mktemp("resume")
    scene = make_scene(root, (15, 15, 14), steps=240, vtk_every=60, log_every=20)
    whole = run_scene(scene, directory=root / "whole", quiet=True)
    first = run_scene(scene, directory=root / "split", quiet=True, stop_at=130,
                      checkpoint_every=65)
    checkpoint = read_checkpoint(first.checkpoint)
    resumed = resume_run(first.checkpoint, quiet=True)
    return whole, first, checkpoint, resumed, root


def test_checkpoint_is_taken_in_a_demanding_state(checkpoint_runs):
    whole, first, checkpoint, resumed, root = checkpoint_runs
    assert first.status == "interrupted" and first.step == 130
    sim = checkpoint.simulation
    assert sim.step_count == 130
    pairs, history = sim.contacts()
    sliding = np.linalg.norm(history, axis=1) > 0
    assert len(pairs) >= 2000, len(pairs)
    assert sliding.sum() >= 2000, "thousands of contacts with non-zero tangential history"
    assert np.abs(sim.wall_history).max() > 0
    # A rebuild is pending: particles have moved since the last build, less than half the skin.
    state = sim.state_dict()
    moved = np.linalg.norm(state["positions"] - state["verlet_reference"], axis=1).max()
    assert 0.0 < moved < 0.5 * sim.skin
    assert sim.reorders >= 1 and not np.array_equal(state["internal_order"], np.arange(sim.n)), \
        "internal order should differ from input order"
    assert resumed.simulation.rebuilds > sim.rebuilds, "rebuilds should follow the checkpoint"


def test_resume_is_identical_to_the_bit(checkpoint_runs):
    whole, first, checkpoint, resumed, root = checkpoint_runs
    assert resumed.status == "completed" and resumed.step == 240
    assert resumed.steps_run == 110
    assert_same_state(whole.simulation, resumed.simulation)


def test_resume_writes_the_same_outputs(checkpoint_runs):
    whole, first, checkpoint, resumed, root = checkpoint_runs
    assert log_without_timings(root / "whole" / "log.csv") == \
        log_without_timings(root / "split" / "log.csv")
    names = sorted(p.name for p in (root / "whole").glob("*.vtu"))
    assert names == sorted(p.name for p in (root / "split").glob("*.vtu"))
    assert len(names) == 10  # particles and contacts at 0, 60, 120, 180, 240
    for name in names + ["particles.pvd", "contacts.pvd"]:
        assert vtu_bytes_equal(root / "whole" / name, root / "split" / name), name


def test_resume_without_tangential_history_would_differ(checkpoint_runs):
    """Control: the bit-exact test above is sensitive to the tangential springs."""
    whole, first, checkpoint, resumed, root = checkpoint_runs
    broken = load_checkpoint(first.checkpoint)
    state = broken.state_dict()
    state["pair_springs"][:] = 0.0
    broken.load_state_dict(state).run(110)
    assert not np.array_equal(broken.positions, whole.simulation.positions)


def wait_for_rows(log: Path, rows: int, process: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError(f"run ended early: {process.communicate()}")
        if log.exists() and len(log.read_text().splitlines()) > rows:
            return
        time.sleep(0.1)
    process.kill()
    raise AssertionError("the run wrote no log rows in time")


def check_outputs_readable(out: Path) -> int:
    """Every file listed in the .pvd indices exists and VTK reads it; returns its last step."""
    vtk = pytest.importorskip("vtk")
    with open(out / "log.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert rows and all(len(r) == len(rows[0]) and None not in r.values() for r in rows)
    last = 0
    for kind in ("particles", "contacts"):
        for data_set in ET.parse(out / f"{kind}.pvd").getroot().iter("DataSet"):
            reader = vtk.vtkXMLUnstructuredGridReader()
            reader.SetFileName(str(out / data_set.get("file")))
            reader.Update()
            assert reader.GetOutput().GetNumberOfPoints() > 0
            last = max(last, int(data_set.get("file").split("_")[1].split(".")[0]))
    return last


def start_run(scene: Path, out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "grainsim.cli", "run", str(scene), "--out",
                             str(out), "--quiet", *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def test_sigint_leaves_a_valid_checkpoint_and_outputs(tmp_path):
    scene = make_scene(tmp_path, (8, 8, 8), steps=200_000, vtk_every=50, log_every=25)
    out = tmp_path / "out"
    process = start_run(scene, out, "--checkpoint-every", "100")
    wait_for_rows(out / "log.csv", 6, process, timeout=120)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "--resume" in stderr
    step = load_checkpoint(out / "checkpoint.npz").step_count
    assert step >= 125
    assert check_outputs_readable(out) <= step
    with open(out / "log.csv") as handle:
        assert int(list(csv.DictReader(handle))[-1]["step"]) <= step
    # The interrupted run continues exactly like one never interrupted.
    target = step + 60
    resumed = resume_run(out / "checkpoint.npz", quiet=True, stop_at=target)
    straight = run_scene(scene, directory=tmp_path / "straight", quiet=True, stop_at=target)
    assert resumed.step == straight.step == target
    assert_same_state(resumed.simulation, straight.simulation)


def test_sigkill_leaves_the_last_checkpoint_and_outputs_readable(tmp_path):
    scene = make_scene(tmp_path, (6, 6, 6), steps=200_000, vtk_every=40, log_every=20)
    out = tmp_path / "out"
    process = start_run(scene, out, "--checkpoint-every", "20")
    wait_for_rows(out / "log.csv", 8, process, timeout=120)
    process.send_signal(signal.SIGKILL)
    process.communicate(timeout=60)
    checkpointed = load_checkpoint(out / "checkpoint.npz")
    assert checkpointed.step_count % 20 == 0 and checkpointed.step_count > 0
    last_vtu = check_outputs_readable(out)
    assert last_vtu > 0
    # The killed run still continues from its last checkpoint.
    resumed = resume_run(out / "checkpoint.npz", quiet=True,
                         stop_at=checkpointed.step_count + 20)
    assert resumed.step == checkpointed.step_count + 20


def test_cli_run_and_resume(tmp_path, capsys):
    scene = make_scene(tmp_path, (4, 4, 4), steps=40, vtk_every=20, log_every=10)
    assert main(["run", str(scene), "--out", str(tmp_path / "a"), "--quiet",
                 "--checkpoint-every", "20", "--threads", "1"]) == 0
    assert load_checkpoint(tmp_path / "a" / "checkpoint.npz").step_count == 40
    assert main(["run", str(scene), "--out", str(tmp_path / "b")]) == 0
    captured = capsys.readouterr()
    assert "Loop time of" in captured.out and f"outputs in {tmp_path / 'b'}" in captured.out
    assert main(["run"]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text(scene.read_text().replace("steps = 40", "steps = -4"))
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "run.steps" in err and f"{bad}:" in err


def test_demo_runs_end_to_end(tmp_path, capsys):
    start = time.perf_counter()
    assert main(["demo", "--out", str(tmp_path / "demo"), "--quiet"]) == 0
    elapsed = time.perf_counter() - start
    out = capsys.readouterr().out
    assert str(tmp_path / "demo") in out and "particles.pvd" in out
    assert check_outputs_readable(tmp_path / "demo") > 0
    assert (tmp_path / "demo" / "checkpoint.npz").exists()
    print(f"demo took {elapsed:.1f} s")


def test_the_last_checkpoint_holds_the_last_outputs(tmp_path):
    """Last step a multiple of the checkpoint interval only: the outputs still come first."""
    scene = make_scene(tmp_path, (3, 3, 3), steps=60, vtk_every=25, log_every=7)
    result = run_scene(scene, directory=tmp_path / "out", quiet=True, checkpoint_every=30)
    log = (tmp_path / "out" / "log.csv").read_text()
    saved = read_checkpoint(result.checkpoint).runner
    assert saved["log"] == log
    assert [s for _, s in saved["vtk_entries"]] == [0, 25, 50, 60]
    # Resuming a finished run runs nothing and writes nothing again.
    again = resume_run(result.checkpoint, quiet=True)
    assert again.steps_run == 0
    assert (tmp_path / "out" / "log.csv").read_text() == log
    assert [int(r["step"]) for r in csv.DictReader(log.splitlines())][-2:] == [56, 60]
