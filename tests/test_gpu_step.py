"""The DEM step's CUDA kernels: bit equality with the CPU under numba-cuda's simulator, PTX.

No GPU is needed.  The simulator runs in a subprocess (``NUMBA_ENABLE_CUDASIM=1``
and ``NUMBA_DISABLE_JIT=1``: the shared ``@njit`` physics functions run as plain
Python inside the simulated kernels), so the rest of the suite stays compiled;
the CPU reference runs here, compiled.  The PTX test compiles every kernel for
compute capability 9.0 without a driver.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from unittest import mock

import numpy as np
import pytest

pytest.importorskip("numba_cuda", reason="numba-cuda is not installed")

import grainsim  # noqa: E402
from grainsim.gpu.step import DeviceStep  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from gpu_step_scenes import CASES, FAILING, make_failing, make_sim  # noqa: E402

STEPS = 20


def _bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    """Same dtype, shape and bytes (so -0.0 differs from 0.0, and NaNs compare)."""
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.fixture(scope="module")
def device_states(tmp_path_factory) -> np.lib.npyio.NpzFile:
    """State dicts of every scene after :data:`STEPS` device steps, from the simulator."""
    out = tmp_path_factory.mktemp("gpu_step") / "states.npz"
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1", NUMBA_DISABLE_JIT="1")
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")])
    worker = Path(__file__).with_name("gpu_step_worker.py")
    run = subprocess.run([sys.executable, str(worker), str(out), str(STEPS), *CASES, FAILING],
                         env=env, capture_output=True, text=True, timeout=600,
                         cwd=worker.parent)
    assert run.returncode == 0, run.stdout + run.stderr
    return np.load(out)


@pytest.mark.parametrize("case", list(CASES) + [FAILING])
def test_device_step_is_bit_identical_to_the_cpu(device_states, case):
    if case == FAILING:
        sim = make_failing()
        with pytest.raises(grainsim.SimulationError) as error:
            sim.run(STEPS)
        assert device_states[f"{case}/error"].tolist() == [error.value.step,
                                                          error.value.particle]
        assert 1 < sim.step_count < STEPS
    else:
        sim = make_sim(case).run(STEPS)
        assert f"{case}/error" not in device_states.files
        # The scene reaches what it is for: contacts with history, rebuilds with
        # reorders, particles leaving, and (periodic) particles wrapping.
        state = sim.state_dict()
        assert sim.rebuilds > 2 and sim.reorders > 0 and sim.left > 0
        assert np.count_nonzero(state["pair_springs"]) > 100
        assert np.count_nonzero(state["wall_springs"]) > 20
        assert (np.count_nonzero(state["images"]) > 0) == ("periodic" in case)
    state = sim.state_dict()
    differing = [key for key, value in state.items() if not key.startswith("seconds_")
                 and not _bits_equal(np.asarray(value), device_states[f"{case}/{key}"])]
    assert differing == []


def test_device_step_refuses_what_is_not_on_the_device():
    sim = make_sim("hooke_cdt", n_side=3)
    with pytest.raises(ValueError, match="threads_per_block"):
        DeviceStep(sim, threads_per_block=0)
    with pytest.raises(ValueError, match="must be a Simulation"):
        DeviceStep(object())
    sim.add_outlet(grainsim.Outlet(((0.0, 0.0, 0.0), (1e-3, 1e-3, 1e-3))))
    with pytest.raises(NotImplementedError, match="outlets"):
        DeviceStep(sim)


# ---- PTX for compute capability 9.0, without a GPU or driver -------------------------
def _signatures() -> dict[str, tuple]:
    """Each kernel's argument types as :class:`~grainsim.gpu.step.DeviceStep` launches it."""
    from numba import types as t

    f1, f2, f3 = t.float64[::1], t.float64[:, ::1], t.float64[:, :, ::1]
    i1, i2, b1, b2 = t.int64[::1], t.int64[:, ::1], t.boolean[::1], t.boolean[:, ::1]
    real, integer, flag = t.float64, t.int64, t.boolean
    return {
        "kick_drift": (f2, f2, f2, f2, f2, f1, f1, b1, real, f1, f1, b2, f2, f2, f2, f2, b1, b1,
                       f1, i2, i2, i2, real, i1),
        "walls": (integer, f2, f2, f2, f1, f1, i1, b1, f1, f1, i1, b1, f3, real, flag, b1, f3,
                  b1, f3, f2, f2, f1, integer),
        "pairs": (integer, i1, i1, f2, f2, f2, f1, f1, i1, b1, f3, real, flag, f2, f2, f2, i2,
                  f1, integer),
        "gather": (i1, i1, f2, f2, f2, f2, f1, f1, f1, b1, i1, b1, f2, f2, f1, f1, real, flag,
                   real, f2, f2, f2, f2, i1),
        "carry": (i1, i1, f2, i1, i1, i1, i1, f2),
    }


def _ptx(name: str, no_fma: bool) -> str:
    from numba import cuda
    from numba.cuda import dispatcher

    from grainsim.gpu import step_kernels

    class _Device:  # numba-cuda asks the current device for the target of device functions
        compute_capability = (9, 0)

    with mock.patch.object(dispatcher, "get_current_device", lambda: _Device()):
        if no_fma:
            with step_kernels.no_fma():
                ptx, _ = cuda.compile_ptx(step_kernels.KERNELS[name], _signatures()[name],
                                          cc=(9, 0))
        else:
            ptx, _ = cuda.compile_ptx(step_kernels.KERNELS[name], _signatures()[name],
                                      cc=(9, 0))
    return ptx


def test_signatures_cover_every_kernel():
    from grainsim.gpu.step_kernels import KERNELS

    assert set(_signatures()) == set(KERNELS)


@pytest.mark.parametrize("name", ["kick_drift", "walls", "pairs", "gather", "carry"])
def test_kernel_compiles_to_ptx_without_fma(name):
    ptx = _ptx(name, no_fma=True)
    assert ".entry" in ptx and "sm_90" in ptx
    assert "fma.rn.f64" not in ptx


def test_ptx_check_sees_fma_when_it_is_on():
    # The check above can fail: NVVM contracts the kick's v + dtf * F * (1/m) by default.
    assert "fma.rn.f64" in _ptx("kick_drift", no_fma=False)
