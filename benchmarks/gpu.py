#!/usr/bin/env python
"""The GPU backend measured: ``find_contacts(device="cuda")`` against the CPU grids.

``python benchmarks/gpu.py OUTDIR`` (on a machine with an NVIDIA GPU and
``pip install ".[gpu]"``) writes ``OUTDIR/gpu.json`` and ``OUTDIR/gpu.md``:

- the device, driver and library versions;
- bit equality: GPU vs CPU (same grid and ``brute``-independent CPU grids) and
  GPU run to run, on every case;
- ``find_contacts`` on the GPU, ns per particle, with host transfers (NumPy in,
  ``Contacts`` out, wall time) and without (device arrays in, results left on
  the device, ``keep_on_device=True``, timed with CUDA events), against the CPU
  ``center`` and ``overlap`` grids (wall time, all threads), at N = 10^5 and
  10^6 (``--sizes``).

Cases: N spheres, centres uniform in a cube sized for solid fraction 0.3, radii
uniform in [0.45, 0.55] (a settled-bed-like density), margin 0.05 (a skin).
Times are the median of ``--repeats`` runs after one warm-up (compilation).
The DEM-step measurements of issue 16 (settle-scene bit equality, ns per
particle-step by phase at N = 10^5, 10^6, 4·10^6, bandwidth against a
device-to-device copy) plug into :func:`step_benchmarks`, a marked hook.
Sized to finish within 5 minutes on one H100.  Without a GPU it stops at once
with the error naming what is missing.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import grainsim
from grainsim.gpu import CudaUnavailableError, require_cuda

GRIDS = ("center", "overlap")
MARGIN = 0.05


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="folder for gpu.json and gpu.md")
    parser.add_argument("--sizes", type=float, nargs="+", default=[1e5, 1e6],
                        help="particle counts (default: 1e5 1e6)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per row (default 5)")
    return parser.parse_args(argv)


def _version(query: Any) -> str:
    try:
        return ".".join(map(str, query()))
    except Exception:  # noqa: BLE001 - e.g. under the simulator; informative only
        return "unknown"


def versions() -> dict[str, Any]:
    """Device, driver and library versions."""
    import numba
    from numba import cuda

    device = cuda.get_current_device()
    name = getattr(device, "name", "numba-cuda simulator")
    info: dict[str, Any] = {
        "device": name.decode() if isinstance(name, bytes) else str(name),
        "compute_capability": list(getattr(device, "compute_capability", (0, 0))),
        "driver": _version(lambda: cuda.cudadrv.driver.driver.get_version()),
        "runtime": _version(lambda: cuda.runtime.get_version()),
        "python": platform.python_version(), "numpy": np.__version__,
        "numba": numba.__version__, "grainsim": grainsim.__version__,
        "cpu": platform.processor() or platform.machine(), "threads": numba.get_num_threads(),
    }
    try:
        from importlib.metadata import version

        info["numba_cuda"] = version("numba-cuda")
    except Exception:  # noqa: BLE001 - metadata is informative only
        info["numba_cuda"] = "unknown"
    try:
        import cupy

        info["cupy"] = cupy.__version__
    except ImportError:
        info["cupy"] = "not installed (NumPy sort/scan on the host)"
    return info


def scene(n: int, seed: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """``n`` spheres of radius 0.45-0.55 in a cube at solid fraction 0.3."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.45, 0.55, n)
    side = (float(np.sum(4.0 / 3.0 * np.pi * r**3)) / 0.3) ** (1.0 / 3.0)
    return rng.uniform(0.0, side, (n, 3)), r


def same_bits(a: Any, b: Any) -> bool:
    """Whether two Contacts agree in pairs, offsets and distance bits."""
    return (np.array_equal(a.pairs, b.pairs) and np.array_equal(a.offsets, b.offsets)
            and np.array_equal(a.distances.view(np.int64), b.distances.view(np.int64)))


def median_seconds(run: Any, repeats: int) -> float:
    run()  # warm-up: compilation, allocation pools
    return statistics.median(run() for _ in range(repeats))


def contact_rows(n: int, repeats: int) -> list[dict[str, Any]]:
    """One row per grid: CPU, GPU with and without transfers, equality flags."""
    from numba import cuda

    x, r = scene(n)
    x_dev, r_dev = cuda.to_device(x), cuda.to_device(r)
    rows = []
    for grid in GRIDS:
        cpu = grainsim.find_contacts(x, r, grid=grid, margin=MARGIN)
        gpu = grainsim.find_contacts(x, r, grid=grid, margin=MARGIN, device="cuda")
        again = grainsim.find_contacts(x_dev, r_dev, grid=grid, margin=MARGIN, device="cuda",
                                       keep_on_device=True).to_host()

        def wall(device: str, grid: str = grid) -> float:
            t0 = time.perf_counter()
            grainsim.find_contacts(x, r, grid=grid, margin=MARGIN, device=device)
            return time.perf_counter() - t0

        def events(grid: str = grid) -> float:
            start, stop = cuda.event(), cuda.event()
            start.record()
            grainsim.find_contacts(x_dev, r_dev, grid=grid, margin=MARGIN, device="cuda",
                                   keep_on_device=True)
            stop.record()
            stop.synchronize()
            return start.elapsed_time(stop) / 1e3  # ms

        cpu_s = median_seconds(lambda: wall("cpu"), repeats)
        gpu_s = median_seconds(lambda: wall("cuda"), repeats)
        dev_s = median_seconds(events, repeats)
        rows.append({"n": n, "grid": grid, "contacts": len(cpu),
                     "cpu_ns": cpu_s / n * 1e9, "gpu_transfers_ns": gpu_s / n * 1e9,
                     "gpu_device_ns": dev_s / n * 1e9,
                     "gpu_equals_cpu": same_bits(gpu, cpu),
                     "gpu_run_to_run": same_bits(gpu, again),
                     "sort_backend": gpu.stats.get("sort_backend")})
        print(rows[-1], flush=True)
    return rows


def step_benchmarks(out: Path) -> list[dict[str, Any]]:
    """HOOK (issue 16, the DEM step on the GPU): its rows, once ``device="cuda"`` runs it.

    To be filled by the step's kernels: settle-scene bit equality GPU vs CPU and
    run to run (N = 20,000, 200 steps); ns per particle-step by phase (CUDA
    events) on a settled bed at N = 10^5, 10^6, 4·10^6; effective memory
    bandwidth against a device-to-device copy.  Returns no rows until then.
    """
    return []


def markdown(info: dict[str, Any], rows: list[dict[str, Any]],
             steps: list[dict[str, Any]]) -> str:
    lines = [f"GPU: {info['device']} (cc {'.'.join(map(str, info['compute_capability']))}), "
             f"driver {info['driver']}, numba-cuda {info['numba_cuda']}, "
             f"CuPy {info['cupy']}; CPU {info['cpu']}, {info['threads']} threads", "",
             "| N | grid | contacts | CPU ns/particle | GPU ns/particle (with transfers) "
             "| GPU ns/particle (on device) | GPU = CPU bits | GPU run-to-run |",
             "|---:|---|---:|---:|---:|---:|---|---|"]
    for row in rows:
        lines.append(f"| {row['n']:,} | {row['grid']} | {row['contacts']} | "
                     f"{row['cpu_ns']:.1f} | {row['gpu_transfers_ns']:.1f} | "
                     f"{row['gpu_device_ns']:.2f} | {row['gpu_equals_cpu']} | "
                     f"{row['gpu_run_to_run']} |")
    if not steps:
        lines += ["", "DEM step on the GPU: not measured yet (hook `step_benchmarks`)."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    try:
        require_cuda("benchmarks/gpu.py")
    except CudaUnavailableError as error:
        print(error, file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    info = versions()
    rows = [row for n in args.sizes for row in contact_rows(int(n), args.repeats)]
    steps = step_benchmarks(args.out)
    (args.out / "gpu.json").write_text(json.dumps({"versions": info, "find_contacts": rows,
                                                   "step": steps}, indent=2))
    (args.out / "gpu.md").write_text(markdown(info, rows, steps))
    print(markdown(info, rows, steps))
    ok = all(row["gpu_equals_cpu"] and row["gpu_run_to_run"] for row in rows)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
