"""Run folders, resume and the command-line options under hostile use (issue 23, items 8-10).

Each test reproduces one way grainsim lost a result, mixed two runs' outputs or
misled about an option; it failed on the code before the fix.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numba
import numpy as np
import pytest
from grainsim.mesh import cylinder
from test_mesh_io import SCENE as MESH_SCENE
from test_output_safety import one_line_error, pvd_files
from test_run_checkpoint import log_without_timings, make_scene

from grainsim.base.threads import max_threads
from grainsim.cli import main
from grainsim.io import OutputFolderError, SceneError, read_checkpoint, resume_run, run_scene
from grainsim.study import SweepOptions, run_sweep
from grainsim.study.cases import validate_options


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file in ``folder`` with its bytes."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A run stopped at step 60 of 120 (``run1``) and a finished run of the same scene."""
    root = tmp_path_factory.mktemp("folders")
    scene = make_scene(root, (4, 4, 4), steps=120, vtk_every=25, log_every=10)
    run_scene(scene, directory=root / "whole", quiet=True, checkpoint_every=30)
    run_scene(scene, directory=root / "run1", quiet=True, stop_at=60, checkpoint_every=30)
    return root, scene


# ---- item 8: a foreign checkpoint resumed in a folder holding another run ---------------
def test_a_foreign_checkpoint_is_not_resumed_over_another_runs_outputs(runs, tmp_path, capsys):
    root, scene = runs
    other = tmp_path / "other"
    another = make_scene(tmp_path, (3, 4, 4), steps=50, vtk_every=25, log_every=10)
    run_scene(another, directory=other, quiet=True, checkpoint_every=0)
    # another run's outputs, no checkpoint.npz; a checkpoint of run1 dropped beside them
    assert not (other / "checkpoint.npz").exists()
    shutil.copyfile(root / "run1" / "checkpoint.npz", other / "foreign.npz")
    before = snapshot(other)
    with pytest.raises(OutputFolderError, match="another run") as error:
        resume_run(other / "foreign.npz", quiet=True)
    assert "log.csv" in str(error.value) and "--out" in str(error.value)
    assert snapshot(other) == before
    assert main(["run", "--resume", str(other / "foreign.npz"), "--quiet"]) == 2
    assert "another run" in one_line_error(capsys.readouterr())
    assert snapshot(other) == before
    # Into another folder it runs, and the folder it came from stays as it was.
    assert resume_run(other / "foreign.npz", directory=tmp_path / "fresh",
                      quiet=True).step == 120
    assert snapshot(other) == before


def test_a_copy_of_the_runs_own_checkpoint_resumes_in_place(runs, tmp_path):
    """The outputs beside a checkpoint of another name are its own run's: it continues."""
    root, _ = runs
    folder = tmp_path / "run1"
    shutil.copytree(root / "run1", folder)
    (folder / "checkpoint.npz").rename(folder / "backup.npz")
    result = resume_run(folder / "backup.npz", quiet=True)
    assert result.step == 120
    assert log_without_timings(folder / "log.csv") == \
        log_without_timings(root / "whole" / "log.csv")
    assert [p.name for p in pvd_files(folder)] == [p.name for p in pvd_files(root / "whole")]


# ---- item 9: a finished run resumed ---------------------------------------------------
def test_resuming_a_finished_run_writes_nothing(runs, tmp_path, capsys):
    root, _ = runs
    folder = tmp_path / "whole"
    shutil.copytree(root / "whole", folder)
    before = snapshot(folder)
    assert "120 of 120" in before["summary.txt"].decode()
    result = resume_run(folder / "checkpoint.npz", quiet=True)
    assert result.status == "finished" and result.steps_run == 0 and result.step == 120
    assert result.summary == before["summary.txt"].decode()
    assert snapshot(folder) == before
    assert main(["run", "--resume", str(folder / "checkpoint.npz")]) == 0
    captured = capsys.readouterr()
    assert "already finished" in captured.err and "nothing" in captured.err
    assert "Traceback" not in captured.err
    assert snapshot(folder) == before
    # into another folder too: nothing is created
    assert main(["run", "--resume", str(folder / "checkpoint.npz"), "--out",
                 str(tmp_path / "copy"), "--quiet"]) == 0
    assert not (tmp_path / "copy").exists()


def test_resume_refuses_to_stop_before_the_checkpoint(runs, tmp_path):
    root, _ = runs
    folder = tmp_path / "run1"
    shutil.copytree(root / "run1", folder)
    before = snapshot(folder)
    with pytest.raises(ValueError, match=r"stop_at 30 .*\(step 60\)"):
        resume_run(folder / "checkpoint.npz", quiet=True, stop_at=30)
    assert snapshot(folder) == before


# ---- item 10: the scene's mesh file moved ---------------------------------------------
def test_a_checkpoint_resumes_with_its_own_mesh_once_the_file_moved(tmp_path, capsys):
    cylinder(0.02, 0.01, segments=24, axis=(0, 1, 0)).to_file(tmp_path / "drum.stl")
    path = tmp_path / "drum.toml"
    path.write_text(MESH_SCENE.replace("MESH", 'file = "drum.stl"\nmaterial = "steel"'))
    whole = run_scene(path, directory=tmp_path / "whole", quiet=True)
    first = run_scene(path, directory=tmp_path / "split", quiet=True, stop_at=30)
    assert whole.step == 60 and first.status == "interrupted"
    (tmp_path / "drum.stl").rename(tmp_path / "drum-moved.stl")
    assert main(["run", "--resume", str(first.checkpoint), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "grainsim: warning: " in err and "drum.stl" in err and "Traceback" not in err
    assert log_without_timings(tmp_path / "split" / "log.csv") == \
        log_without_timings(tmp_path / "whole" / "log.csv")
    from grainsim.base.notices import GrainsimWarning

    with pytest.warns(GrainsimWarning, match="drum.stl.*not found.*checkpoint's copy"):
        loaded = read_checkpoint(first.checkpoint)
    for name in ("vertices", "triangles"):
        np.testing.assert_array_equal(getattr(loaded.simulation.meshes[0], name),
                                      getattr(whole.simulation.meshes[0], name))


# ---- misleading messages --------------------------------------------------------------
def test_a_zero_byte_checkpoint_is_called_empty(tmp_path, capsys):
    empty = tmp_path / "checkpoint.npz"
    empty.write_bytes(b"")
    with pytest.raises(SceneError, match="empty") as error:
        read_checkpoint(empty)
    assert "text file" not in str(error.value)
    assert main(["run", "--resume", str(empty), "--quiet"]) == 2
    line = one_line_error(capsys.readouterr())
    assert "empty" in line and "text file" not in line


def test_threads_follow_one_rule():
    from grainsim.base.notices import GrainsimWarning
    from grainsim.base.threads import resolve_threads

    top = max_threads()
    for bad in (-1, -5, 1.5, True, "2"):
        with pytest.raises(ValueError, match=r"threads must be an integer >= 0 \(0: all"):
            resolve_threads(bad)
    assert resolve_threads(None) is None and resolve_threads(0) == top
    assert resolve_threads(top) == top
    with pytest.warns(GrainsimWarning, match=f"999 threads asked for, more than the {top}"):
        assert resolve_threads(999) == top


@pytest.mark.parametrize("command", ["run", "detect", "compare"])
def test_cli_threads_refuse_negative_and_warn_above_the_cores(runs, tmp_path, capsys, command):
    root, scene = runs
    top = max_threads()
    base = {"run": ["run", str(scene), "--quiet"],
            "detect": ["detect", "--n", "300", "--grids", "center"],
            "compare": ["compare", "--scene", "detect", "--n", "50", "--steps", "1", "--rmin",
                        "0.5", "--rmax", "1", "--distributions", "uniform", "--readings",
                        "ratio", "--repeats", "1"]}[command]
    out = ["--out", str(tmp_path / "bad")] if command != "detect" else []
    assert main([*base, *out, "--threads", "-1"]) == 2
    line = one_line_error(capsys.readouterr())
    assert "threads must be an integer >= 0" in line and f"[1, {top}]" not in line
    assert not (tmp_path / "bad").exists()
    out = ["--out", str(tmp_path / "many")] if command != "detect" else []
    before = numba.get_num_threads()
    assert main([*base, *out, "--threads", "999"]) == 0
    err = capsys.readouterr().err
    assert f"grainsim: warning: 999 threads asked for, more than the {top}" in err
    assert numba.get_num_threads() == before


@pytest.mark.parametrize("command", ["run", "demo", "compare", "resume"])
def test_an_empty_out_is_refused(runs, tmp_path, monkeypatch, capsys, command):
    root, scene = runs
    monkeypatch.chdir(tmp_path)
    args = {"run": ["run", str(scene)], "demo": ["demo"],
            "compare": ["compare", "--quick"],
            "resume": ["run", "--resume", str(root / "run1" / "checkpoint.npz")]}[command]
    assert main([*args, "--out", "", "--quiet"] if command != "compare"
                else [*args, "--out", ""]) == 2
    assert "empty" in one_line_error(capsys.readouterr())
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OutputFolderError, match="empty"):
        run_scene(scene, directory="", quiet=True)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("n", [0, 1, -3])
def test_compare_n_names_its_real_minimum(n, capsys):
    with pytest.raises(ValueError, match=f"n must be an integer >= 2, got {n}"):
        validate_options(SweepOptions(n=n))
    assert main(["compare", "--n", str(n)]) == 2
    assert f"n must be an integer >= 2, got {n}" in one_line_error(capsys.readouterr())


@pytest.mark.parametrize("distributions", [["uniform"], ["uniform", "volume", "lognormal"]])
def test_large_fraction_without_bidisperse_is_refused(distributions, tmp_path, capsys):
    assert main(["compare", "--quick", "--distributions", *distributions, "--large-fraction",
                 "0.3", "--out", str(tmp_path / "out")]) == 2
    line = one_line_error(capsys.readouterr())
    assert "--large-fraction" in line and "bidisperse" in line
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError, match="large fraction .* bidisperse"):
        validate_options(SweepOptions(distributions=tuple(distributions), large_fraction=0.3))


def test_large_fraction_with_bidisperse_is_accepted():
    validate_options(SweepOptions(distributions=("uniform", "bidisperse"), large_fraction=0.3))
    validate_options(SweepOptions(distributions=("uniform",)))  # the default is no choice


@pytest.mark.parametrize("made", [False, True])
def test_compare_resume_of_an_empty_folder_is_refused(tmp_path, capsys, made):
    out = tmp_path / "sweep"
    if made:
        out.mkdir()
    calls = []

    def run(case, variants, threads):  # pragma: no cover - must not run
        calls.append(case)
        return []

    options = SweepOptions(scene="detect", n=50, steps=1, rmin=(0.5,), rmax=(1.0,),
                           distributions=("uniform",), readings=("ratio",), repeats=1)
    with pytest.raises(OutputFolderError, match="nothing to resume in"):
        run_sweep(options, out, resume=True, progress=False, report=False, run=run)
    assert not calls
    assert main(["compare", "--scene", "detect", "--n", "50", "--steps", "1", "--rmin", "0.5",
                 "--rmax", "1", "--distributions", "uniform", "--readings", "ratio",
                 "--out", str(out), "--resume"]) == 2
    assert f"nothing to resume in {out}" in one_line_error(capsys.readouterr())
    assert out.exists() == made and (not made or list(out.iterdir()) == [])


def test_warnings_of_the_cli_are_one_line(capsys, monkeypatch):
    """A GrainsimWarning raised under the CLI is printed once as ``grainsim: warning: ...``."""
    from grainsim import cli
    from grainsim.base.notices import GrainsimWarning

    def warn(args):
        warnings.warn("something to know", GrainsimWarning, stacklevel=2)
        warnings.warn("something to know", GrainsimWarning, stacklevel=2)
        return 0

    monkeypatch.setattr(cli, "_detect", warn)
    assert main(["detect"]) == 0
    assert capsys.readouterr().err == "grainsim: warning: something to know\n"
