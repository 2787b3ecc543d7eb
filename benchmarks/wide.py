"""Issue-6 benchmark: contact detection on wide radius distributions.

The distributions where the seed's 1-Particle:1-Cell grid degrades:

* ``bidisperse-10``, ``-20``, ``-50``: radii 1 and 10, 20 or 50, 1% large
  particles by number (2,000 large ones at N = 200,000);
* ``powerlaw-50``: truncated power law, number density ~ r^-3 on [1, 50]
  (equal solid volume per equal-width radius class);

and the monodisperse reference ``mono``.  Centres are uniform random in a cube
sized for a solid fraction (sum of sphere volumes / box volume) of 0.5, as in
the design notes' peer table.  For each distribution, N and thread count, every
grid runs ``find_contacts`` (build + query + sorted output) with a JIT warm-up
first and then ``--repeats`` times, interleaved so that machine drift hits all
grids alike; the median time per particle is reported with its ratio to the
monodisperse ``center`` cost at the same N and thread count and to the best
grid for the case.  All grids return the same pairs (checked on every run).

Run by hand (not part of the test suite)::

    python benchmarks/wide.py                      # N = 200,000 and 1,000,000
    python benchmarks/wide.py --sizes 200000 --repeats 5 --threads 2

Other benchmarks may import :data:`DISTRIBUTIONS` and :func:`make_scene`.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba  # noqa: E402

import grainsim  # noqa: E402

RadiusGenerator = Callable[[int, np.random.Generator], np.ndarray]


def bidisperse(ratio: float, large_fraction: float = 0.01) -> RadiusGenerator:
    """Radii 1 and ``ratio``, a ``large_fraction`` of them large (by number)."""
    def radii(n: int, rng: np.random.Generator) -> np.ndarray:
        r = np.ones(n)
        r[: int(round(large_fraction * n))] = ratio
        rng.shuffle(r)
        return r
    return radii


def power_law(ratio: float) -> RadiusGenerator:
    """Radii on [1, ratio] with number density ~ r^-3 (inverse-CDF sampling)."""
    def radii(n: int, rng: np.random.Generator) -> np.ndarray:
        u = rng.random(n)
        return (1.0 - u * (1.0 - ratio**-2.0)) ** -0.5
    return radii


#: Radius generators by name: ``f(n, rng) -> radii``.
DISTRIBUTIONS: dict[str, RadiusGenerator] = {
    "mono": lambda n, rng: np.ones(n),
    "bidisperse-10": bidisperse(10.0),
    "bidisperse-20": bidisperse(20.0),
    "bidisperse-50": bidisperse(50.0),
    "powerlaw-50": power_law(50.0),
}


def make_scene(name: str, n: int, solid_fraction: float = 0.5,
               seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) uniform in a cube and radii (n,) of distribution ``name``."""
    rng = np.random.default_rng(seed)
    radii = DISTRIBUTIONS[name](n, rng)
    side = (4.0 / 3.0 * np.pi * float(np.sum(radii**3)) / solid_fraction) ** (1.0 / 3.0)
    return rng.random((n, 3)) * side, radii


GRIDS = ("center", "overlap", "hierarchical", "auto")


def time_case(positions: np.ndarray, radii: np.ndarray, grids: tuple[str, ...],
              repeats: int) -> dict[str, dict]:
    """Median seconds of ``find_contacts`` per grid, runs interleaved; checks equal pairs."""
    times: dict[str, list[float]] = {g: [] for g in grids}
    info: dict[str, dict] = {}
    reference = None
    for g in grids:
        # One untimed run per grid and case: the first run of a large case in a
        # process is slower (overlap at N = 1,000,000: 1038 ms, then 166-237 ms)
        # and would otherwise land on whichever grid runs first.
        grainsim.find_contacts(positions, radii, grid=g)
    for _ in range(repeats):
        for g in grids:
            t0 = time.perf_counter()
            c = grainsim.find_contacts(positions, radii, grid=g)
            times[g].append(time.perf_counter() - t0)
            if reference is None:
                reference = c.pairs
            elif not np.array_equal(reference, c.pairs):
                raise AssertionError(f"grid {g} disagrees with {grids[0]}")
            info[g] = dict(c.stats, pairs=len(c))
            del c
    return {g: {"seconds": float(np.median(times[g])), "stats": info[g]} for g in grids}


def describe(grid: str, stats: dict) -> str:
    if grid == "auto":
        chosen = stats.get("chosen", "?")
        if chosen == "hierarchical":
            return f"-> hierarchical, {stats.get('levels')} levels"
        return f"-> {chosen}"
    if grid == "hierarchical":
        sizes = ", ".join(f"{c:.3g}" for c in stats.get("level_cell_sizes", []))
        return f"{stats.get('levels')} levels, cells [{sizes}]"
    if grid in ("center", "overlap"):
        return f"cell {stats.get('cell_size', float('nan')):.3g}"
    return ""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[200_000, 1_000_000])
    parser.add_argument("--threads", type=int, nargs="+", default=[2, 1])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--distributions", nargs="+", default=list(DISTRIBUTIONS))
    parser.add_argument("--grids", nargs="+", default=list(GRIDS))
    parser.add_argument("--solid-fraction", type=float, default=0.5)
    args = parser.parse_args(argv)
    grids = tuple(args.grids)
    if "mono" not in args.distributions:
        args.distributions = ["mono"] + list(args.distributions)

    # JIT warm-up (compiles or loads every kernel) on a small wide case.
    for name in ("mono", "powerlaw-50"):
        pos, rad = make_scene(name, 20_000, args.solid_fraction, seed=1)
        for g in grids:
            grainsim.find_contacts(pos, rad, grid=g)

    print(f"# grainsim {grainsim.__version__}, numba {numba.__version__}, "
          f"{platform.machine()}, {numba.config.NUMBA_NUM_THREADS} cores visible; "
          f"solid fraction {args.solid_fraction}, median of {args.repeats} runs of "
          f"find_contacts (build + query + sorted output), runs interleaved")
    print("# ns/particle; x mono = ratio to mono 'center' at the same N and threads; "
          "x best = ratio to the fastest grid of the row's case")
    header = (f"{'distribution':<14} {'N':>9} {'thr':>3} {'grid':<13} {'ns/particle':>11} "
              f"{'x mono':>7} {'x best':>7}  {'pairs/N':>7}  settings")
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        for threads in args.threads:
            numba.set_num_threads(threads)
            mono_center = None
            for name in args.distributions:
                pos, rad = make_scene(name, n, args.solid_fraction)
                result = time_case(pos, rad, grids, args.repeats)
                if name == "mono" and "center" in result:
                    mono_center = result["center"]["seconds"]
                best = min(r["seconds"] for r in result.values())
                for g in grids:
                    s = result[g]["seconds"]
                    st = result[g]["stats"]
                    pairs = st.get("pairs", None)
                    x_mono = s / mono_center if mono_center else float("nan")
                    print(f"{name:<14} {n:>9} {threads:>3} {g:<13} {s / n * 1e9:>11.0f} "
                          f"{x_mono:>7.2f} {s / best:>7.2f}  "
                          f"{(pairs if pairs is not None else 0) / n:>7.2f}  {describe(g, st)}",
                          flush=True)
                del pos, rad, result
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
