"""Issue-13 benchmark: poured beds (``grainsim.packing.poured_packing``): speed and structure.

Cases (radii from :func:`grainsim.packing.random_radii`, seed = the run's seed):
``mono`` (equal spheres), ``uniform-5`` and ``uniform-50`` (uniform by number on
[1, 5] and [1, 50]), ``powerlaw-20`` and ``powerlaw-50`` (the ``"volume"``
distribution: number density ~ r^-3).  Each case is poured into the cube
``grainsim compare``'s settle scene uses (solid fraction 0.2 of the cube: the
bed fills about its lower 40 %), at N = 10,000 and 100,000, ``--repeats`` times
with seeds 0, 1, ...  Reported per row, as the median over the seeds:

* ``seconds``: wall time of the call (validation, pouring, the check by an
  independent contact search), after a JIT warm-up;
* ``events``: path pieces per sphere (falls, rolls, new contacts);
* ``contacts/particle``: ``2 * touching pairs / N`` (walls not counted), and
  ``no sphere contact``: the fraction touching no other sphere (on the floor);
* ``bulk phi``: solid fraction of the region 3 Sauter diameters from the side
  walls and the floor and below 70 % of the bed's height (spheres crossing its
  faces counted exactly: ``benchmarks/packing.py``'s ``volume_in_box``);
* ``worst overlap``: in units of the smaller radius (``max_overlap`` 0.005:
  contacts are made at 0.0025).

Run by hand (not part of the test suite)::

    python benchmarks/poured.py --markdown
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numba  # noqa: E402
from packing import volume_in_box  # noqa: E402

import grainsim  # noqa: E402
from grainsim.packing import cube_side, poured_packing, random_radii  # noqa: E402

#: name -> (rmin, rmax, random_radii distribution)
CASES = {"mono": (1.0, 1.0, "uniform"), "uniform-5": (1.0, 5.0, "uniform"),
         "uniform-50": (1.0, 50.0, "uniform"), "powerlaw-20": (1.0, 20.0, "volume"),
         "powerlaw-50": (1.0, 50.0, "volume")}
BOX_FRACTION = 0.2
BULK_DIAMETERS = 3.0


def run_case(name: str, n: int, seed: int) -> dict:
    rmin, rmax, distribution = CASES[name]
    radii = random_radii(n, rmin, rmax, distribution, seed=seed)
    side = cube_side(radii, BOX_FRACTION)
    positions, stats = poured_packing(radii, ((0, 0, 0), (side,) * 3), seed=seed,
                                      return_stats=True)
    d = 2.0 * float(np.sum(radii ** 3) / np.sum(radii ** 2))
    a = np.array([BULK_DIAMETERS * d] * 3)
    b = np.array([side - BULK_DIAMETERS * d, side - BULK_DIAMETERS * d, 0.7 * stats["height"]])
    bulk = float("nan")
    if np.all(b > a):
        bulk = float(np.sum(volume_in_box(positions, radii, a, b))) / float(np.prod(b - a))
    return dict(stats, bulk=bulk, alone=stats["without_contact"] / n)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--markdown", action="store_true", help="table as markdown")
    args = parser.parse_args(argv)
    poured_packing(np.ones(300), ((0, 0, 0), (14, 14, 40)))   # JIT warm-up
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# grainsim {grainsim.__version__}, numba {numba.__version__}, "
          f"{platform.machine()}, {os.cpu_count()} cores, load average {load:.1f} at start; "
          f"cube at box solid fraction {BOX_FRACTION}, median of {args.repeats} runs")
    cols = ["case", "N", "seconds", "events", "contacts/particle", "no sphere contact",
            "bulk phi", "worst overlap"]
    if args.markdown:
        print("| " + " | ".join(cols) + " |")
        print("|" + "|".join("---" for _ in cols) + "|")
    for n in args.sizes:
        for name in args.cases:
            runs = [run_case(name, n, seed) for seed in range(args.repeats)]
            med = {k: float(np.median([r[k] for r in runs]))
                   for k in ("seconds", "events", "contacts_per_particle", "alone", "bulk",
                             "worst_overlap")}
            row = [name, f"{n:,}", f"{med['seconds']:.2f}", f"{med['events']:.1f}",
                   f"{med['contacts_per_particle']:.2f}", f"{med['alone']:.1%}",
                   f"{med['bulk']:.3f}", f"{med['worst_overlap']:.4f}"]
            print(("| " + " | ".join(row) + " |") if args.markdown else "  ".join(row),
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
