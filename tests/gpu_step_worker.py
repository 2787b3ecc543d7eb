"""Runs scenes of tests/gpu_step_scenes.py with grainsim.gpu.step.DeviceStep; saves state dicts.

Usage: ``python gpu_step_worker.py OUT.npz STEPS CASE [CASE ...]``, under
``NUMBA_ENABLE_CUDASIM=1 NUMBA_DISABLE_JIT=1`` (numba-cuda's simulator, the
shared physics functions as plain Python), from tests/test_gpu_step.py.  The
case :data:`gpu_step_scenes.FAILING` runs until its step fails; the step and
particle of the error are saved with the state it kept.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from gpu_step_scenes import FAILING, make_failing, make_sim

from grainsim import SimulationError
from grainsim.gpu.step import DeviceStep


def main(out: str, steps: int, cases: list[str]) -> None:
    arrays = {}
    for case in cases:
        t0 = time.perf_counter()
        device = DeviceStep(make_failing() if case == FAILING else make_sim(case),
                            threads_per_block=32)
        try:
            device.run(steps)
        except SimulationError as error:
            arrays[f"{case}/error"] = np.array([error.step, error.particle])
        sim = device.download()
        for key, value in sim.state_dict().items():
            if not key.startswith("seconds_"):
                arrays[f"{case}/{key}"] = np.asarray(value)
        print(f"{case}: {sim.step_count} steps, {sim.rebuilds} builds, {sim.left} left, "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
    np.savez(out, **arrays)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3:])
