"""Issue-13 benchmark: how dense and how fast ``grainsim.packing.dense_packing`` packs.

Cases (radii from :func:`grainsim.packing.random_radii`, seed = the run's seed):

* ``mono``: equal spheres, radius 1;
* ``uniform-5``: radii uniform by number on [1, 5];
* ``powerlaw-20``: the ``"volume"`` distribution on [1, 20], number density ~ r^-3.

Each case is packed in a closed cube (walls on all six faces) sized for the
case's box solid fraction (``--fractions``; total sphere volume / box volume),
at N = 10,000 and 100,000, for each thread count, ``--repeats`` times with
seeds 0, 1, ...  Reported per row: the median wall time of ``dense_packing``
(validation to result), its iterations and neighbour searches, the worst
overlap (a box too small for its spheres reads ``jammed k/n``: ``k`` of the
``n`` seeds raised :class:`~grainsim.packing.PackingError`), and the **bulk
solid fraction**: the solid volume inside the cube
shrunk by ``3 d`` on every face, over that region's volume, where ``d`` is the
Sauter mean diameter ``sum d^3 / sum d^2`` (the diameter for equal spheres).
The solid volume is computed per sphere: ``4/3 pi r^3`` for spheres wholly
inside the region, and for spheres that cross its faces the integral over z of
the exact area of the disc / rectangle intersection, by Gauss-Legendre
quadrature (16 panels of 8 nodes; error below 1e-5 of the sphere's volume,
checked at start-up against the exact spherical cap).  Overlaps (at most
``max_overlap`` = 0.005 of the smaller radius) are counted twice, which
overstates the fraction by less than 1e-4.

Run by hand (not part of the test suite)::

    python benchmarks/packing.py                           # N = 10,000 and 100,000
    python benchmarks/packing.py --sizes 10000 --repeats 1 --threads 1
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba  # noqa: E402

import grainsim  # noqa: E402
from grainsim.packing import PackingError, cube_side, dense_packing, random_radii  # noqa: E402

#: name -> (rmin, rmax, random_radii distribution)
CASES = {"mono": (1.0, 1.0, "uniform"), "uniform-5": (1.0, 5.0, "uniform"),
         "powerlaw-20": (1.0, 20.0, "volume")}
#: Box solid fraction of each case (default of ``--fractions``).
FRACTIONS = {"mono": 0.60, "uniform-5": 0.62, "powerlaw-20": 0.64}
#: Bulk region: this many Sauter mean diameters from every wall.
BULK_DIAMETERS = 3.0

# ---- solid volume inside a box ---------------------------------------------------------
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(8)
_PANELS = 16


def _segment(u: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Area of the disc of radius ``rho`` (centre 0) where x >= u."""
    u = np.clip(u, -rho, rho)
    ratio = np.divide(u, rho, out=np.zeros_like(u), where=rho > 0)
    return rho * rho * np.arccos(ratio) - u * np.sqrt(np.maximum(rho * rho - u * u, 0.0))


def _chord_integral(x: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Antiderivative of sqrt(rho^2 - x^2)."""
    ratio = np.clip(np.divide(x, rho, out=np.zeros_like(x), where=rho > 0), -1.0, 1.0)
    return 0.5 * (x * np.sqrt(np.maximum(rho * rho - x * x, 0.0)) + rho * rho * np.arcsin(ratio))


def _quadrant(u: np.ndarray, v: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Area of the disc where x >= u and y >= v (any signs), by reflection to u, v >= 0."""
    au, av = np.abs(u), np.abs(v)
    w = np.sqrt(np.maximum(rho * rho - av * av, 0.0))
    ue = np.minimum(au, w)
    q = np.where(au < w, np.maximum(_chord_integral(w, rho) - _chord_integral(ue, rho)
                                    - av * (w - ue), 0.0), 0.0)
    return np.where(u >= 0, np.where(v >= 0, q, _segment(u, rho) - q),
                    np.where(v >= 0, _segment(v, rho) - q,
                             _segment(u, rho) - (_segment(-v, rho) - q)))


def volume_in_box(centres: np.ndarray, radii: np.ndarray, lo, hi) -> np.ndarray:
    """Volume of each sphere inside the box ``[lo, hi]``, shape (N,)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    out = np.zeros(radii.shape[0])
    inside = np.all((centres - radii[:, None] >= lo) & (centres + radii[:, None] <= hi), axis=1)
    out[inside] = 4.0 / 3.0 * np.pi * radii[inside] ** 3
    crossing = ~inside & np.all((centres + radii[:, None] > lo)
                                & (centres - radii[:, None] < hi), axis=1)
    k_all = np.flatnonzero(crossing)
    for first in range(0, k_all.size, 4096):
        k = k_all[first:first + 4096]
        c, r = centres[k], radii[k]
        za, zb = np.maximum(c[:, 2] - r, lo[2]), np.minimum(c[:, 2] + r, hi[2])
        h = (zb - za) / _PANELS
        z = za[:, None, None] + h[:, None, None] * (np.arange(_PANELS)[None, :, None] + 0.5
                                                     + 0.5 * _NODES[None, None, :])
        rho = np.sqrt(np.maximum(r[:, None, None] ** 2 - (z - c[:, 2, None, None]) ** 2, 0.0))
        u0, u1 = lo[0] - c[:, 0, None, None], hi[0] - c[:, 0, None, None]
        v0, v1 = lo[1] - c[:, 1, None, None], hi[1] - c[:, 1, None, None]
        area = (_quadrant(u0, v0, rho) - _quadrant(u1, v0, rho) - _quadrant(u0, v1, rho)
                + _quadrant(u1, v1, rho))
        out[k] = (area * _WEIGHTS).sum(axis=(1, 2)) * 0.5 * h
    return out


def _check_volume() -> None:
    """The quadrature against exact caps, an octant and a finer quadrature."""
    global _PANELS
    for zc in (-0.5, 0.0, 0.3, 0.9):
        cap = np.pi * (1 + zc) ** 2 * (3 - (1 + zc)) / 3
        got = volume_in_box(np.array([[0.0, 0.0, zc]]), np.ones(1), [-5, -5, 0], [5, 5, 5])[0]
        assert abs(got - cap) < 1e-12, (zc, got, cap)
    octant = volume_in_box(np.zeros((1, 3)), np.ones(1), [0, 0, 0], [5, 5, 5])[0]
    assert abs(octant - np.pi / 6) < 1e-12
    rng = np.random.default_rng(0)
    c, r = rng.uniform(-0.5, 1.5, (500, 3)), rng.uniform(0.2, 0.6, 500)
    coarse = volume_in_box(c, r, [0, 0, 0], [1, 1, 1])
    _PANELS, keep = 512, _PANELS
    fine = volume_in_box(c, r, [0, 0, 0], [1, 1, 1])
    _PANELS = keep
    assert np.max(np.abs(coarse - fine) / (4 / 3 * np.pi * r ** 3)) < 1e-5


def bulk_fraction(positions: np.ndarray, radii: np.ndarray, lo: np.ndarray,
                  hi: np.ndarray) -> tuple[float, float]:
    """Solid fraction of the box shrunk by 3 Sauter diameters; and that region's side / d_max."""
    d = 2.0 * float(np.sum(radii ** 3) / np.sum(radii ** 2))
    a, b = lo + BULK_DIAMETERS * d, hi - BULK_DIAMETERS * d
    solid = float(np.sum(volume_in_box(positions, radii, a, b)))
    return solid / float(np.prod(b - a)), float(np.min(b - a)) / (2.0 * float(radii.max()))


# ---- the runs --------------------------------------------------------------------------
def run_case(name: str, n: int, fraction: float, seed: int) -> dict:
    rmin, rmax, distribution = CASES[name]
    radii = random_radii(n, rmin, rmax, distribution, seed=seed)
    side = cube_side(radii, fraction)
    lo, hi = np.zeros(3), np.full(3, side)
    try:  # the packer's own stats["seconds"] time the call
        positions, stats = dense_packing(radii, (lo, hi), seed=seed, return_stats=True)
    except PackingError as error:     # jammed: the row says so
        return dict(error.stats, bulk=float("nan"), region=float("nan"), failed=True)
    bulk, region = bulk_fraction(positions, radii, lo, hi)
    return dict(stats, bulk=bulk, region=region, failed=False)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--threads", type=int, nargs="+", default=[2])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--fractions", type=float, nargs="+",
                        help="box solid fraction per case, in the order of --cases")
    parser.add_argument("--markdown", action="store_true", help="table as markdown")
    args = parser.parse_args(argv)
    fractions = dict(zip(args.cases, args.fractions)) if args.fractions else FRACTIONS

    _check_volume()
    dense_packing(np.ones(300), ((0, 0, 0), (14, 14, 14)))   # JIT warm-up
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# grainsim {grainsim.__version__}, numba {numba.__version__}, "
          f"{platform.machine()}, {os.cpu_count()} cores, load average {load:.1f} at start; "
          f"closed cube, max_overlap 0.005, median of {args.repeats} runs (seeds 0..)")
    cols = ["case", "N", "threads", "box phi", "bulk phi", "bulk/dmax", "seconds",
            "iterations", "searches", "worst overlap"]
    if args.markdown:
        print("| " + " | ".join(cols) + " |")
        print("|" + "|".join("---" for _ in cols) + "|")
    else:
        print(f"{cols[0]:<12} {cols[1]:>7} {cols[2]:>7} {cols[3]:>7} {cols[4]:>8} "
              f"{cols[5]:>9} {cols[6]:>8} {cols[7]:>10} {cols[8]:>8} {cols[9]:>13}")
    for n in args.sizes:
        for threads in args.threads:
            with grainsim.base.threads.threads(threads):
                for name in args.cases:
                    runs = [run_case(name, n, fractions[name], seed)
                            for seed in range(args.repeats)]
                    med = {k: float(np.median([r[k] for r in runs]))
                           for k in ("seconds", "bulk", "region", "iterations", "searches",
                                     "worst_overlap")}
                    failed = sum(r["failed"] for r in runs)
                    spread = (f"{min(r['bulk'] for r in runs):.3f}-"
                              f"{max(r['bulk'] for r in runs):.3f}")
                    bulk = f"{med['bulk']:.3f}"
                    if failed:
                        reached = max(r.get("reached_fraction", 0.0) for r in runs)
                        bulk = f"jammed {failed}/{len(runs)} (at {reached:.3f})"
                        spread = "PackingError"
                    row = [name, f"{n:,}", str(threads), f"{fractions[name]:.2f}",
                           bulk, f"{med['region']:.1f}",
                           f"{med['seconds']:.1f}", f"{med['iterations']:.0f}",
                           f"{med['searches']:.0f}", f"{med['worst_overlap']:.4f}"]
                    if args.markdown:
                        print("| " + " | ".join(row) + " |", flush=True)
                    else:
                        print(f"{row[0]:<12} {row[1]:>7} {row[2]:>7} {row[3]:>7} {row[4]:>8} "
                              f"{row[5]:>9} {row[6]:>8} {row[7]:>10} {row[8]:>8} {row[9]:>13}"
                              f"   (bulk {spread})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
