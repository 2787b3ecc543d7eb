"""No result is ever lost (issue 17): output folders, resume, concurrent runs, clear errors.

Each test reproduces one way grainsim used to lose or mislead about a user's
files; it failed on the code before the fix.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from test_run_checkpoint import log_without_timings, make_scene, start_run, wait_for_rows

import grainsim
from grainsim.cli import main
from grainsim.io import (
    OutputFolderError,
    SceneError,
    load_particles,
    read_checkpoint,
    resume_run,
    run_scene,
)
from grainsim.io.files import atomic_path
from grainsim.io.output_folder import LOCK_NAME, FolderLock, OutputNames, claim_output_folder
from grainsim.io.runner import SCENE_NAME
from grainsim.study import SweepOptions, expand_cases, run_sweep
from grainsim.study.cases import grid_variants
from grainsim.study.errors import ContactMismatchError
from grainsim.study.results import COLUMNS


def pvd_files(folder: Path) -> list[Path]:
    """Every file the .pvd indices in ``folder`` list."""
    listed = []
    for pvd in sorted(folder.glob("*.pvd")):
        listed += [folder / d.get("file") for d in ET.parse(pvd).getroot().iter("DataSet")]
    return listed


def one_line_error(captured) -> str:
    """The CLI's error: one ``grainsim: error`` line ending stderr, no traceback.

    (``grainsim compare`` announces its sweep on the line before.)
    """
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert "Traceback" not in captured.err, captured.err
    assert lines and lines[-1].startswith("grainsim: error: "), captured.err
    assert sum(line.startswith("grainsim: ") for line in lines) == 1, captured.err
    return lines[-1]


# ---- 1. re-running a scene must not destroy the previous run ------------------------
def test_rerun_refuses_a_folder_holding_a_previous_run(tmp_path, capsys):
    scene = make_scene(tmp_path, (4, 4, 4), steps=40, vtk_every=20, log_every=10)
    out = tmp_path / "out"
    first = run_scene(scene, directory=out, quiet=True, stop_at=20, checkpoint_every=10)
    assert first.status == "interrupted"
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 2
    line = one_line_error(capsys.readouterr())
    for name in ("checkpoint.npz", "log.csv", "particles.pvd"):
        assert name in line
    assert "--overwrite" in line and f"--resume {out / 'checkpoint.npz'}" in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    assert read_checkpoint(out / "checkpoint.npz").simulation.step_count == 20
    # the API refuses the same way
    with pytest.raises(OutputFolderError, match="checkpoint.npz") as error:
        run_scene(scene, directory=out, quiet=True)
    assert "log.csv" in error.value.files


def test_overwrite_replaces_the_previous_run_whole(tmp_path):
    scene = make_scene(tmp_path, (4, 4, 4), steps=40, vtk_every=10, log_every=10)
    out = tmp_path / "out"
    run_scene(scene, directory=out, quiet=True, checkpoint_every=40)
    assert (out / "particles_000040.vtu").exists()
    shorter = tmp_path / "short.toml"
    shorter.write_text(scene.read_text().replace("steps = 40", "steps = 20"))
    assert main(["run", str(shorter), "--out", str(out), "--quiet", "--overwrite",
                 "--checkpoint-every", "10"]) == 0
    # no frame of the first run is left beside the second run's index
    assert sorted(p.name for p in out.glob("particles_*.vtu")) == \
        [f"particles_{s:06d}.vtu" for s in (0, 10, 20)]
    assert read_checkpoint(out / "checkpoint.npz").simulation.step_count == 20


# ---- 2. compare --resume with other options -----------------------------------------
SWEEP = SweepOptions(rmin=(0.25, 0.5, 1.0), rmax=(1.0,), n=50, steps=1, scene="detect",
                     distributions=("uniform",), readings=("ratio",))


def fake_case(mismatch: set[str] = frozenset()):
    """A stand-in for run_case: rows of the right shape, at once (no kernels)."""
    calls = []

    def run(case, variants, threads):
        calls.append(case.case_id)
        rows = []
        for v in variants:
            row = {k: "" for k in COLUMNS}
            bad = case.case_id in mismatch and v.label != variants[0].label
            row.update(case_id=case.case_id, case_index=case.index, reading=case.reading,
                       scene=case.scene, distribution=case.distribution, rmin_m=case.rmin,
                       rmax_m=case.rmax, ratio=case.ratio, n=case.n, grid=v.grid,
                       grid_label=v.label, reference_grid=variants[0].label, threads=1,
                       host="here", threading_layer="omp", contacts_match=not bad,
                       mismatched_pairs=1 if bad else 0, ns_per_particle_step=1.0)
            rows.append(row)
        return rows

    run.calls = calls
    return run


@pytest.mark.parametrize("change, named", [
    (dict(grids=("center",)), "grids"),
    (dict(grids=("center", "overlap", "brute")), "grids"),
    (dict(n=60), "n 50 -> 60"),
    (dict(seed=3, skin=0.1), "seed"),
])
def test_compare_resume_refuses_other_options(tmp_path, change, named):
    run_sweep(SWEEP, tmp_path, progress=False, report=False, run=fake_case())
    before = (tmp_path / "results.csv").read_bytes()
    stored = (tmp_path / "sweep.json").read_bytes()
    other = SweepOptions(**{**SWEEP.__dict__, **change})
    run = fake_case()
    with pytest.raises(OutputFolderError, match="other options") as error:
        run_sweep(other, tmp_path, resume=True, progress=False, report=False, run=run)
    assert named in str(error.value)
    assert run.calls == []
    assert (tmp_path / "results.csv").read_bytes() == before
    assert (tmp_path / "sweep.json").read_bytes() == stored


def test_compare_resume_accepts_the_same_sweep_written_differently(tmp_path):
    run_sweep(SWEEP, tmp_path, progress=False, report=False, run=fake_case())
    same = SweepOptions(**{**SWEEP.__dict__, "rmin": (1.0, 0.25, 0.5),
                           "solid_fraction": SWEEP.resolved_solid_fraction()})
    run = fake_case()
    result = run_sweep(same, tmp_path, resume=True, progress=False, report=False, run=run)
    assert run.calls == [] and len(result.skipped) == len(expand_cases(SWEEP))


def test_compare_resume_never_deletes_rows(tmp_path):
    """A case whose grids disagreed keeps its rows; resume runs the others and reports it."""
    cases = expand_cases(SWEEP)
    bad = cases[0].case_id
    with pytest.raises(ContactMismatchError):
        run_sweep(SWEEP, tmp_path, progress=False, report=False, run=fake_case({bad}))
    first = (tmp_path / "results.csv").read_text()
    run = fake_case()
    with pytest.raises(ContactMismatchError, match=bad):
        run_sweep(SWEEP, tmp_path, resume=True, progress=False, report=False, run=run)
    assert run.calls == [c.case_id for c in cases[1:]]
    final = (tmp_path / "results.csv").read_text()
    assert final.startswith(first)  # append-only
    with open(tmp_path / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == len(cases) * len(grid_variants(SWEEP))


def test_compare_refuses_a_previous_sweep_and_overwrite_replaces_it(tmp_path, capsys):
    (tmp_path / "report.md").write_text("my notes\n")
    with pytest.raises(OutputFolderError, match="report.md"):
        run_sweep(SWEEP, tmp_path, progress=False, report=False, run=fake_case())
    assert (tmp_path / "report.md").read_text() == "my notes\n"
    run_sweep(SWEEP, tmp_path, progress=False, report=False, run=fake_case(), overwrite=True)
    assert not (tmp_path / "report.md").exists() and (tmp_path / "results.csv").exists()
    with pytest.raises(ValueError, match="not both"):
        run_sweep(SWEEP, tmp_path, resume=True, overwrite=True, report=False)


# ---- 3. resume writes where the checkpoint is ---------------------------------------
def stop_at_60(scene: Path, out: Path) -> None:
    run_scene(scene, directory=out, quiet=True, stop_at=60, checkpoint_every=30)


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A run stopped at step 60 of 120 (checkpoint) in ``run1``, the whole run in ``whole``."""
    root = tmp_path_factory.mktemp("moved")
    scene = make_scene(root, (4, 4, 4), steps=120, vtk_every=25, log_every=10)
    run_scene(scene, directory=root / "whole", quiet=True)
    stop_at_60(scene, root / "run1")
    return root, scene


def test_resume_of_a_moved_folder_continues_in_it(interrupted, tmp_path):
    root, scene = interrupted
    stop_at_60(scene, tmp_path / "run1")
    moved = tmp_path / "run1-moved"
    os.rename(tmp_path / "run1", moved)
    result = resume_run(moved / "checkpoint.npz", quiet=True)
    assert not (tmp_path / "run1").exists()
    assert result.directory == moved.resolve() and result.step == 120
    listed = pvd_files(moved)
    assert listed and all(p.is_file() for p in listed)
    assert [p.name for p in listed] == [p.name for p in pvd_files(root / "whole")]
    assert log_without_timings(moved / "log.csv") == \
        log_without_timings(root / "whole" / "log.csv")


def test_resume_into_another_folder_carries_the_frames(interrupted, tmp_path):
    root, _ = interrupted
    other = tmp_path / "elsewhere"
    assert main(["run", "--resume", str(root / "run1" / "checkpoint.npz"), "--out",
                 str(other), "--quiet"]) == 0
    listed = pvd_files(other)
    assert listed and all(p.is_file() for p in listed)
    assert {p.name for p in listed} == {p.name for p in pvd_files(root / "whole")}
    for name in ("particles_000000.vtu", "particles_000050.vtu", "particles_000120.vtu"):
        assert (other / name).read_bytes() == (root / "whole" / name).read_bytes()
    # the run it came from is as it was: 60 steps, frames up to 50
    assert read_checkpoint(root / "run1" / "checkpoint.npz").simulation.step_count == 60
    assert max(p.name for p in (root / "run1").glob("particles_*.vtu")) == \
        "particles_000050.vtu"


def test_resume_in_place_refuses_to_replace_another_checkpoint(interrupted, tmp_path):
    root, _ = interrupted
    folder = tmp_path / "copy"
    folder.mkdir()
    backup = folder / "backup.npz"
    backup.write_bytes((root / "run1" / "checkpoint.npz").read_bytes())
    later = folder / "checkpoint.npz"
    later.write_bytes(b"a later checkpoint")
    with pytest.raises(OutputFolderError, match="another checkpoint"):
        resume_run(backup, quiet=True)
    assert later.read_bytes() == b"a later checkpoint"
    with pytest.raises(OutputFolderError, match="delete the run being resumed"):
        resume_run(root / "run1" / "checkpoint.npz", overwrite=True, quiet=True)


# ---- 4. two runs into one folder ----------------------------------------------------
def test_temporary_names_are_unique_per_writer(tmp_path):
    target = tmp_path / "table.csv"
    with atomic_path(target) as first:
        first.write_text("first\n")
        with atomic_path(target) as second:  # a second writer of the same file meanwhile
            assert second != first
            second.write_text("second\n")
    assert target.read_text() == "first\n"  # the last to finish wins, nobody crashes
    assert [p.name for p in tmp_path.iterdir()] == ["table.csv"]


def test_a_second_run_into_a_busy_folder_is_refused(tmp_path, capsys):
    scene = make_scene(tmp_path, (6, 6, 6), steps=200_000, vtk_every=50, log_every=25)
    short = tmp_path / "short.toml"
    short.write_text(scene.read_text().replace("steps = 200000", "steps = 10"))
    out = tmp_path / "out"
    process = start_run(scene, out, "--checkpoint-every", "100")
    try:
        wait_for_rows(out / "log.csv", 4, process, timeout=120)
        lock = (out / LOCK_NAME).read_text().split()
        assert int(lock[0]) == process.pid
        rows = len((out / "log.csv").read_text().splitlines())
        assert main(["run", str(short), "--out", str(out), "--quiet", "--overwrite"]) == 2
        line = one_line_error(capsys.readouterr())
        assert f"in use by grainsim process {process.pid}" in line
        wait_for_rows(out / "log.csv", rows + 2, process, timeout=120)  # it runs on
    finally:
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=120)
    assert process.returncode == 130
    assert not (out / LOCK_NAME).exists()  # released on Ctrl-C
    with open(out / "log.csv") as handle:
        assert all(None not in row.values() for row in csv.DictReader(handle))
    assert b"\0" not in (out / "log.csv").read_bytes()


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).write_text(f"{dead.pid} {os.uname().nodename}\n")
    scene = make_scene(tmp_path, (3, 3, 3), steps=10, vtk_every=10, log_every=5)
    assert run_scene(scene, directory=out, quiet=True).status == "completed"
    assert not (out / LOCK_NAME).exists()


def test_the_lock_is_released_however_the_block_ends(tmp_path):
    names = OutputNames(names=("a.txt",))
    with pytest.raises(KeyboardInterrupt):
        with claim_output_folder(tmp_path, names) as folder:
            assert (folder / LOCK_NAME).exists()
            with pytest.raises(OutputFolderError, match=f"in use by grainsim process "
                                                        f"{os.getpid()}"):
                FolderLock(folder).acquire()  # a second holder, even in this process
            raise KeyboardInterrupt
    assert not (tmp_path / LOCK_NAME).exists()
    with FolderLock(tmp_path) as lock:
        assert lock.held


# ---- 5. outputs never overwrite the user's own files --------------------------------
def test_out_beside_the_scene_keeps_the_users_scene_file(tmp_path, monkeypatch):
    scene = make_scene(tmp_path, (3, 3, 3), steps=10, vtk_every=10, log_every=5)
    text = "# my notes on this scene\n" + scene.read_text()
    scene.write_text(text)
    monkeypatch.chdir(tmp_path)
    assert main(["run", "scene.toml", "--out", ".", "--quiet"]) == 0
    assert scene.read_text() == text
    assert (tmp_path / SCENE_NAME).exists()
    assert "my notes" not in (tmp_path / SCENE_NAME).read_text()


def test_foreign_files_of_the_names_a_run_needs_are_refused(tmp_path, monkeypatch, capsys):
    scene = make_scene(tmp_path, (3, 3, 3), steps=10, vtk_every=10, log_every=5)
    mine = tmp_path / "log.csv"
    mine.write_text("my own log\n")
    monkeypatch.chdir(tmp_path)
    assert main(["run", "scene.toml", "--out", ".", "--quiet"]) == 2
    assert "log.csv" in one_line_error(capsys.readouterr())
    assert mine.read_text() == "my own log\n"
    # a scene named like the copy is never written over, even with --overwrite
    used = tmp_path / SCENE_NAME
    used.write_text(scene.read_text())
    mine.unlink()
    assert main(["run", SCENE_NAME, "--out", ".", "--quiet", "--overwrite"]) == 2
    assert "input" in one_line_error(capsys.readouterr())
    assert used.read_text() == scene.read_text()


def test_an_empty_output_directory_is_refused(tmp_path):
    scene = make_scene(tmp_path, (3, 3, 3), steps=10, vtk_every=10, log_every=5)
    scene.write_text(scene.read_text() + '\n[output]\ndirectory = ""\n')
    with pytest.raises(SceneError, match="output.directory"):
        grainsim.io.read_scene(scene)


# ---- 6. an unreachable or missing Dask ----------------------------------------------
COMPARE = ["compare", "--scene", "detect", "--n", "50", "--steps", "1", "--rmin", "0.5",
           "--rmax", "1", "--distributions", "uniform", "--readings", "ratio"]


def test_unreachable_scheduler_fails_fast_and_creates_nothing(tmp_path, capsys):
    out = tmp_path / "sweep"
    start = time.monotonic()
    assert main([*COMPARE, "--out", str(out), "--scheduler", "tcp://127.0.0.1:1",
                 "--scheduler-timeout", "2"]) == 1
    assert time.monotonic() - start < 10
    line = one_line_error(capsys.readouterr())
    assert "tcp://127.0.0.1:1" in line and "cannot reach" in line
    assert not out.exists()


def test_missing_distributed_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now fails
    out = tmp_path / "sweep"
    assert main([*COMPARE, "--out", str(out), "--scheduler", "tcp://127.0.0.1:8786"]) == 1
    line = one_line_error(capsys.readouterr())
    assert "pip install 'grainsim[dask]'" in line
    assert not out.exists()


# ---- 7. unwritable output folders ---------------------------------------------------
@pytest.mark.parametrize("command", ["run", "demo", "compare"])
def test_an_output_folder_that_is_a_file_is_one_line(tmp_path, capsys, command):
    scene = make_scene(tmp_path, (3, 3, 3), steps=10, vtk_every=10, log_every=5)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder\n")
    argv = {"run": ["run", str(scene)], "demo": ["demo"], "compare": COMPARE}[command]
    for out, message in ((blocker, "is a file"), (blocker / "sub", "cannot create")):
        assert main([*argv, "--out", str(out), "--quiet"] if command != "compare"
                    else [*argv, "--out", str(out)]) == 2
        assert message in one_line_error(capsys.readouterr())
    assert blocker.read_text() == "not a folder\n"
    with pytest.raises(OutputFolderError):  # --debug shows the traceback instead
        main(["--debug", *argv, "--out", str(blocker)])


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_output_folder_is_one_line(tmp_path, capsys):
    scene = make_scene(tmp_path, (3, 3, 3), steps=10, vtk_every=10, log_every=5)
    locked = tmp_path / "ro"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        assert main(["run", str(scene), "--out", str(locked), "--quiet"]) == 2
        assert "not writable" in one_line_error(capsys.readouterr())
    finally:
        locked.chmod(0o755)


# ---- 8. grainsim detect validates its options ---------------------------------------
def test_detect_brute_grid_runs(capsys):
    assert main(["detect", "--n", "300", "--grids", "brute", "center", "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert "brute" in out and "all grids found the same contacts" in out


@pytest.mark.parametrize("option, value", [("--n", "0"), ("--ratio", "0"), ("--ratio", "0.5"),
                                           ("--rmax", "inf"), ("--rmax", "0"),
                                           ("--solid-fraction", "5"),
                                           ("--solid-fraction", "nan")])
def test_detect_bad_options_are_one_line(capsys, option, value):
    assert main(["detect", option, value]) == 2
    assert option in one_line_error(capsys.readouterr())


# ---- 9. Contacts.partners with negative or out-of-range indices ---------------------
def test_partners_follow_pythons_index_convention():
    # particle 1 touches 2 and 3, particle 2 touches 3: the last pairs matter here
    positions = np.array([[0.0, 0, 0], [5.0, 0, 0], [5.9, 0, 0], [5.5, 0.8, 0]])
    contacts = grainsim.find_contacts(positions, np.full(4, 0.5))
    n = 4
    expected = {i: sorted(j for a, j in contacts.pairs.tolist() if a == i) for i in range(n)}
    assert expected[1] == [2, 3] and expected[2] == [3]
    for i in range(n):
        assert contacts.partners(i).tolist() == expected[i]
        assert contacts.partners(i - n).tolist() == expected[i]
        assert contacts.partners(np.int64(i)).tolist() == expected[i]
    for bad in (n, -n - 1, 10**6):
        with pytest.raises(IndexError, match="out of range"):
            contacts.partners(bad)
    with pytest.raises(TypeError):
        contacts.partners(1.0)
    with pytest.raises(TypeError):
        contacts.partners(True)


# ---- 10. messages that name the file and say what is wrong --------------------------
def test_a_non_utf8_scene_names_file_and_line(tmp_path, capsys):
    scene = make_scene(tmp_path, (3, 3, 3), steps=10, vtk_every=10, log_every=5)
    raw = scene.read_bytes().split(b"\n")
    raw[2] = raw[2] + b"  # caf\xe9"  # Latin-1, as some editors save it
    scene.write_bytes(b"\n".join(raw))
    with pytest.raises(SceneError, match="line 3: not UTF-8") as error:
        grainsim.io.read_scene(scene)
    assert str(scene) in str(error.value)
    assert main(["run", str(scene), "--quiet"]) == 2
    assert str(scene) in one_line_error(capsys.readouterr())


@pytest.mark.parametrize("name", ["scene.toml", "bed.csv", "noise.npz"])
def test_resume_from_a_file_that_is_no_checkpoint(tmp_path, capsys, name):
    scene = make_scene(tmp_path, (3, 3, 3), steps=10, vtk_every=10, log_every=5)
    wrong = tmp_path / name
    if name == "bed.csv":
        wrong.write_text("x,y,z,radius\n0,0,0,1\n")
    elif name == "noise.npz":
        wrong.write_bytes(bytes(range(256)))
    else:
        assert wrong == scene
    assert main(["run", "--resume", str(wrong), "--quiet"]) == 2
    line = one_line_error(capsys.readouterr())
    assert str(wrong) in line and "not a grainsim checkpoint" in line
    assert "pickle" not in line.lower()
    if name != "noise.npz":
        assert "text file" in line


@pytest.mark.parametrize("meta, message", [
    ("not json", "not valid JSON"),
    ("[1, 2]", "not a JSON object"),
    (json.dumps({"format": 3}), "no 'state'"),
    (json.dumps({"format": 3, "state": [], "config": {}}), "meta.state must be dict"),
    (json.dumps({"format": 3, "state": {}, "config": {}}), "state is refused"),
    (np.arange(3), "not text"),
])
def test_a_hand_made_checkpoint_with_a_bad_meta_is_named(tmp_path, meta, message):
    path = tmp_path / "hand.npz"
    np.savez(path, meta=np.array(meta))
    with pytest.raises(SceneError, match=message) as error:
        read_checkpoint(path)
    assert str(path) in str(error.value)


def test_a_damaged_scene_inside_a_checkpoint_is_named(interrupted, tmp_path):
    root, _ = interrupted
    with np.load(root / "run1" / "checkpoint.npz") as archive:
        data = {k: archive[k] for k in archive.files}
    meta = json.loads(str(data["meta"]))
    meta["scene_toml"] = meta["scene_toml"].replace("[run]", "[rnu]")
    data["meta"] = np.array(json.dumps(meta))
    path = tmp_path / "damaged.npz"
    np.savez(path, **data)
    with pytest.raises(SceneError, match="scene is refused") as error:
        read_checkpoint(path)
    assert str(path) in str(error.value)


def test_a_particle_file_holding_objects_is_refused_without_pickle_advice(tmp_path):
    path = tmp_path / "objects.npz"
    np.savez(path, x=np.array([0.0]), y=np.array([0.0]), z=np.array([0.0]),
             radius=np.array([{"r": 1.0}], dtype=object))
    with pytest.raises(SceneError, match="Python objects") as error:
        load_particles(path)
    assert str(path) in str(error.value) and "allow_pickle" not in str(error.value)


# ---- 11. numbers are numbers; a byte-order mark is no column ------------------------
@pytest.mark.parametrize("value", [True, "2500", "2500.0"])
def test_material_takes_only_real_numbers(value):
    good = dict(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5,
                friction=0.5)
    for key in good:
        with pytest.raises(ValueError, match=f"{key} must be a real number"):
            grainsim.Material(**{**good, key: value})
    assert grainsim.Material(**{**good, "density": np.float32(2500)}).density == 2500.0


@pytest.mark.parametrize("option", ["cell_size", "skin", "dt", "max_overlap"])
def test_simulation_options_refuse_strings(option):
    material = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                                 restitution=0.5, friction=0.5)
    with pytest.raises(ValueError, match=f"{option} must be a real number"):
        grainsim.Simulation.from_arrays([[0.5, 0.5, 0.5]], [0.1], box=([0, 0, 0], [1, 1, 1]),
                                        material=material, **{option: "0.1"})
    with pytest.raises(ValueError, match="gravity"):
        grainsim.Simulation.from_arrays([[0.5, 0.5, 0.5]], [0.1], box=([0, 0, 0], [1, 1, 1]),
                                        material=material, gravity=("0", "0", "-9.81"))
    with pytest.raises(ValueError, match="cell_size must be a real number"):
        grainsim.find_contacts([[0.0, 0, 0], [1.0, 0, 0]], [0.6, 0.6], cell_size="1.0")


def test_a_csv_with_a_byte_order_mark_is_read(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes("x,y,z,radius\n0.5,0.5,0.5,0.1\n".encode("utf-8-sig"))
    particles = load_particles(path)
    assert particles.positions.tolist() == [[0.5, 0.5, 0.5]] and particles.radii[0] == 0.1
    latin = tmp_path / "latin.csv"
    latin.write_bytes(b"x,y,z,radius\n# caf\xe9\n0.5,0.5,0.5,0.1\n")
    with pytest.raises(SceneError, match="line 2: not UTF-8"):
        load_particles(latin)


@pytest.mark.parametrize("make", [
    lambda: grainsim.Insertion(region=([0, 0, 0], [1, 1, 1]), radius=0.1, rate="5"),
    lambda: grainsim.Insertion(region=([0, 0, 0], [1, 1, 1]), radius="0.1", rate=5.0),
    lambda: grainsim.Insertion(region=([0, 0, 0], [1, 1, 1]), radius=0.1, rate=5.0,
                               start="0"),
    lambda: grainsim.Insertion(region=([0, 0, 0], [1, 1, 1]), radius=0.1, rate=5.0,
                               velocity=(True, False, True)),
    lambda: grainsim.Outlet(region=(["0", "0", "0"], [1, 1, 1])),
    lambda: grainsim.PeriodicTime("0.01", 1e-4),
    lambda: grainsim.packing.random_radii(5, 0.1, float("inf")),
    lambda: grainsim.packing.random_radii(5, 0.1, "1"),
    lambda: run_sweep(SweepOptions(**{**SWEEP.__dict__, "steps": True}), "never-created",
                      report=False, progress=False, run=fake_case()),
    lambda: run_sweep(SweepOptions(**{**SWEEP.__dict__, "solid_fraction": "0.2"}),
                      "never-created", report=False, progress=False, run=fake_case()),
    lambda: run_sweep(SweepOptions(**{**SWEEP.__dict__, "solid_fraction": 5.0}),
                      "never-created", report=False, progress=False, run=fake_case()),
])
def test_elsewhere_strings_and_booleans_are_not_numbers(make, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError):
        make()
    assert not (tmp_path / "never-created").exists()


def test_a_results_table_that_is_not_utf8_is_named(tmp_path):
    from grainsim.study.results import ResultsFormatError, read_rows

    path = tmp_path / "results.csv"
    path.write_bytes(b"case_id,\xff\xfe\n")
    with pytest.raises(ResultsFormatError, match="not a results table"):
        read_rows(path)


def test_without_flock_the_recorded_pid_decides(tmp_path, monkeypatch):
    """File systems without flock: a live recorded process holds the lock, a dead one not."""
    import errno

    import grainsim.io.output_folder as output_folder

    def no_flock(fd, operation):
        raise OSError(errno.ENOLCK, "no locks available")

    monkeypatch.setattr(output_folder.fcntl, "flock", no_flock)
    host = output_folder.socket.gethostname()
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (tmp_path / LOCK_NAME).write_text(f"{alive.pid} {host}\n")
        with pytest.raises(OutputFolderError, match=f"process {alive.pid}.*delete"):
            FolderLock(tmp_path).acquire()
    finally:
        alive.kill()
        alive.wait()
    with FolderLock(tmp_path) as lock:  # now the recorded process is dead: taken over
        assert (tmp_path / LOCK_NAME).read_text().split()[0] == str(os.getpid())
        assert lock.held
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_folder_given_as_scene_or_checkpoint_is_named(tmp_path, capsys):
    assert main(["run", "--resume", str(tmp_path), "--quiet"]) == 2
    assert f"{tmp_path / 'checkpoint.npz'}" in one_line_error(capsys.readouterr())
    assert main(["run", str(tmp_path), "--quiet"]) == 2
    assert "is a folder, not a scene file" in one_line_error(capsys.readouterr())


def test_a_port_where_no_scheduler_answers_is_one_line(tmp_path):
    """Something else listens there (a web server, the dashboard): one line, no traceback."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()

    def serve():
        while True:
            try:
                client, _ = server.accept()
            except OSError:
                return
            client.sendall(b"HTTP/1.1 200 OK\r\n\r\n" + b"\xff" * 64)
            time.sleep(3)
            client.close()

    threading.Thread(target=serve, daemon=True).start()
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    try:
        done = subprocess.run([sys.executable, "-m", "grainsim.cli", *COMPARE, "--out",
                               str(tmp_path / "sweep"), "--scheduler", address,
                               "--scheduler-timeout", "2"], capture_output=True, text=True,
                              timeout=120)
    finally:
        server.close()
    assert done.returncode == 1
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith(
        f"grainsim: error: cannot connect to the Dask scheduler at {address}")
    assert not (tmp_path / "sweep").exists()
