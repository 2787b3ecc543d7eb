#!/usr/bin/env python
"""Where the center grid's time goes, and search variants that did not pay.

``python benchmarks/search_variants.py`` reproduces the measurements behind
"Results, where the time goes, and what did not pay" in ``benchmarks/README.md``.
It builds one :class:`grainsim.contact.center.CenterGrid` per case (the cases
of ``contacts.py``) and times, alone and in the same run, at 1 and 2 threads:

- ``search``: the grid's own search kernel (``center._search``);
- ``count only``: the same loops with every store removed (the cost of the loop
  structure);
- ``blocks B``: each run of candidates tested in fixed blocks of B lanes, lanes
  past the run masked (B = 2 and 8);
- ``x-sorted sweep``: rows of cells sorted by x, each particle tested against a
  window ``[x - W, x + W]`` of 5 rows kept by monotone pointers (plus the
  per-row sort, timed apart as ``row sort``);
- ``flat loop``: the runs of a chunk compacted into segments, then walked in
  one loop with conditional moves;
- ``gather floor`` / ``scatter floor``: the bare random gather of positions
  into cell order and scatter of the pairs into input order.

Every variant's pairs are checked against the grid's own before timing.
``--end-to-end`` also times :func:`grainsim.find_contacts` 15 times and prints
median, min, max and the system time per particle (page faults): run it once
as is and once with ``MALLOC_MMAP_THRESHOLD_=1000000000
MALLOC_TRIM_THRESHOLD_=4000000000`` to see what fresh mappings cost.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba  # noqa: E402
from contacts import make_case  # noqa: E402
from numba import njit, prange  # noqa: E402

import grainsim  # noqa: E402
from grainsim.contact.center import CHUNK, CenterGrid, _search, cell_coordinate  # noqa: E402
from grainsim.contact.pairs import PairBuffer  # noqa: E402


@njit(cache=True, inline="always")
def _row(iy, iz, row):
    """Cell row ``row`` of the half stencil: own row, then (dz, dy) = (0, 1), (1, -1..1)."""
    return iy + (1 if row == 1 else (row - 3 if row > 1 else 0)), iz + (1 if row > 1 else 0)


def _blocks(width: int, store: bool):
    """Search with every run tested in masked blocks of ``width`` lanes."""

    @njit(parallel=True)
    def search(xyzr, order, cell_start, origin, size, nx, ny, nz, chunk, first, second, d2out,
               out_start, out_count):
        n = order.shape[0]
        last = n - 1
        xs, ys, zs, rs = xyzr[0], xyzr[1], xyzr[2], xyzr[3]
        for c in prange(-(-n // chunk)):
            write = out_start[c]
            for p in range(c * chunk, min((c + 1) * chunk, n)):
                ix = cell_coordinate(xs[p], origin[0], size, nx)
                iy = cell_coordinate(ys[p], origin[1], size, ny)
                iz = cell_coordinate(zs[p], origin[2], size, nz)
                x0 = max(ix - 1, 0)
                x1 = min(ix + 1, nx - 1)
                a = order[p]
                for row in range(5):
                    jy, jz = _row(iy, iz, row)
                    if jy < 0 or jy >= ny or jz >= nz:
                        continue
                    base = (jz * ny + jy) * nx
                    lo = p + 1 if row == 0 else cell_start[base + x0]
                    hi = cell_start[base + x1 + 1]
                    while True:
                        for k in range(width):
                            q = min(lo + k, last)  # in bounds; masked below
                            dx = xs[q] - xs[p]
                            dy = ys[q] - ys[p]
                            dz = zs[q] - zs[p]
                            d2 = dx * dx + dy * dy + dz * dz
                            cut = rs[p] + rs[q]
                            if store:
                                b = order[q]
                                first[write] = min(a, b)
                                second[write] = max(a, b)
                                d2out[write] = d2
                            write += (lo + k < hi) & (d2 < cut * cut)
                        lo += width
                        if lo >= hi:
                            break
            out_count[c] = write - out_start[c]

    return search


def _plain(store: bool):
    """The grid's loops; ``store=False`` removes every store (counts only)."""

    @njit(parallel=True)
    def search(xyzr, order, cell_start, origin, size, nx, ny, nz, chunk, first, second, d2out,
               out_start, out_count):
        n = order.shape[0]
        xs, ys, zs, rs = xyzr[0], xyzr[1], xyzr[2], xyzr[3]
        for c in prange(-(-n // chunk)):
            write = out_start[c]
            for p in range(c * chunk, min((c + 1) * chunk, n)):
                ix = cell_coordinate(xs[p], origin[0], size, nx)
                iy = cell_coordinate(ys[p], origin[1], size, ny)
                iz = cell_coordinate(zs[p], origin[2], size, nz)
                x0 = max(ix - 1, 0)
                x1 = min(ix + 1, nx - 1)
                a = order[p]
                for row in range(5):
                    jy, jz = _row(iy, iz, row)
                    if jy < 0 or jy >= ny or jz >= nz:
                        continue
                    base = (jz * ny + jy) * nx
                    lo = p + 1 if row == 0 else cell_start[base + x0]
                    for q in range(lo, cell_start[base + x1 + 1]):
                        dx = xs[q] - xs[p]
                        dy = ys[q] - ys[p]
                        dz = zs[q] - zs[p]
                        d2 = dx * dx + dy * dy + dz * dz
                        cut = rs[p] + rs[q]
                        if store:
                            b = order[q]
                            first[write] = min(a, b)
                            second[write] = max(a, b)
                            d2out[write] = d2
                        write += d2 < cut * cut
            out_count[c] = write - out_start[c]

    return search


@njit(parallel=True)
def _flat(xyzr, order, cell_start, origin, size, nx, ny, nz, chunk, first, second, d2out,
          out_start, out_count, seg_lo, seg_hi, seg_p):
    """Runs compacted into segments, then one branch-free loop over all candidates."""
    n = order.shape[0]
    xs, ys, zs, rs = xyzr[0], xyzr[1], xyzr[2], xyzr[3]
    for c in prange(-(-n // chunk)):
        k0 = c * chunk * 5
        k = k0
        total = 0
        for p in range(c * chunk, min((c + 1) * chunk, n)):
            ix = cell_coordinate(xs[p], origin[0], size, nx)
            iy = cell_coordinate(ys[p], origin[1], size, ny)
            iz = cell_coordinate(zs[p], origin[2], size, nz)
            x0 = max(ix - 1, 0)
            x1 = min(ix + 1, nx - 1)
            for row in range(5):
                jy, jz = _row(iy, iz, row)
                ok = (jy >= 0) & (jy < ny) & (jz < nz)
                base = (jz * ny + jy) * nx
                lo = p + 1 if row == 0 else cell_start[base + x0 if ok else 0]
                hi = cell_start[base + x1 + 1 if ok else 0]
                seg_lo[k] = lo
                seg_hi[k] = hi
                seg_p[k] = p
                nonempty = hi > lo
                total += (hi - lo) if nonempty else 0
                k += nonempty
        last = k - 1
        write = out_start[c]
        if k > k0:
            k = k0
            q = seg_lo[k]
            hi = seg_hi[k]
            p = seg_p[k]
            for _ in range(total):
                dx = xs[q] - xs[p]
                dy = ys[q] - ys[p]
                dz = zs[q] - zs[p]
                d2 = dx * dx + dy * dy + dz * dz
                cut = rs[p] + rs[q]
                a = order[p]
                b = order[q]
                first[write] = min(a, b)
                second[write] = max(a, b)
                d2out[write] = d2
                write += d2 < cut * cut
                q += 1
                step = q >= hi
                k += step
                kk = min(k, last)
                q = seg_lo[kk] if step else q
                hi = seg_hi[kk] if step else hi
                p = seg_p[kk]
        out_count[c] = write - out_start[c]


@njit(parallel=True)
def _sort_rows_by_x(row_start, xyzr, order, out, out_order):
    """Each row of cells (already in x-cell order) insertion-sorted by x."""
    for row in prange(row_start.shape[0] - 1):
        lo = row_start[row]
        for k in range(lo, row_start[row + 1]):
            for c in range(4):
                out[c, k] = xyzr[c, k]
            out_order[k] = order[k]
        for k in range(lo + 1, row_start[row + 1]):
            x, y, z, radius, o = out[0, k], out[1, k], out[2, k], out[3, k], out_order[k]
            m = k
            while m > lo and out[0, m - 1] > x:
                for c in range(4):
                    out[c, m] = out[c, m - 1]
                out_order[m] = out_order[m - 1]
                m -= 1
            out[0, m], out[1, m], out[2, m], out[3, m], out_order[m] = x, y, z, radius, o


@njit(parallel=True)
def _sweep(xyzr, order, row_start, ny, nz, window, first, second, d2out, out_start, out_count):
    """Rows sorted by x: 5 sweeps per row with monotone window pointers."""
    xs, ys, zs, rs = xyzr[0], xyzr[1], xyzr[2], xyzr[3]
    for row in prange(ny * nz):
        iz = row // ny
        iy = row - iz * ny
        write = out_start[row]
        for s in range(5):
            jy, jz = _row(iy, iz, s)
            if jy < 0 or jy >= ny or jz >= nz:
                continue
            other = jz * ny + jy
            end = row_start[other + 1]
            lo = row_start[other]
            hi = lo
            for p in range(row_start[row], row_start[row + 1]):
                xp, yp, zp, rp = xs[p], ys[p], zs[p], rs[p]
                if s == 0:
                    lo = p + 1
                    hi = max(hi, lo)
                else:
                    while lo < end and xs[lo] - xp <= -window:
                        lo += 1
                while hi < end and xs[hi] - xp < window:
                    hi += 1
                a = order[p]
                for q in range(lo, hi):
                    dx = xs[q] - xp
                    dy = ys[q] - yp
                    dz = zs[q] - zp
                    d2 = dx * dx + dy * dy + dz * dz
                    cut = rp + rs[q]
                    b = order[q]
                    first[write] = min(a, b)
                    second[write] = max(a, b)
                    d2out[write] = d2
                    write += d2 < cut * cut
        out_count[row] = write - out_start[row]


@njit(parallel=True)
def _gather_floor(positions, radii, order, out):
    for p in prange(order.shape[0]):
        i = order[p]
        out[0, p] = positions[i, 0]
        out[1, p] = positions[i, 1]
        out[2, p] = positions[i, 2]
        out[3, p] = radii[i]


@njit(parallel=True)
def _scatter_floor(first, second, d2, destination, pairs, distances):
    for k in prange(first.shape[0]):
        w = destination[k]
        pairs[w, 0] = first[k]
        pairs[w, 1] = second[k]
        distances[w] = np.sqrt(d2[k])


def _sorted_pairs(first, second, start, count) -> np.ndarray:
    rows = np.concatenate([np.stack([first[s:s + c], second[s:s + c]], 1)
                           for s, c in zip(start, count)])
    return rows[np.lexsort((rows[:, 1], rows[:, 0]))]


def measure(n: int, ratio: float, repeats: int, threads: list[int]) -> None:
    case = make_case(n, ratio)
    x, r = case.positions, case.radii
    grid = CenterGrid(x, r)
    if not grid.dense or grid.margin != 0.0:
        raise SystemExit("the variants assume a dense grid without margin")
    nx, ny, nz = grid.layout.shape
    xyzr, order, cell_start = grid.sorted_xyzr, grid.order, grid.cell_start
    origin, size = grid.layout.origin, grid.layout.cell_size
    chunks = -(-n // CHUNK)
    candidates = np.zeros(chunks, np.int64)
    own = PairBuffer.allocate(np.full(chunks, 8 * CHUNK + 64, np.int64))

    def search():
        _search(xyzr, grid.sorted_keys, order, cell_start, True, origin, size, nx, ny, nz,
                0.0, CHUNK, own.chunks, own.first, own.second, own.squared_distance,
                own.start, own.capacity, own.count, candidates)

    search()
    reference = _sorted_pairs(own.first, own.second, own.start, own.count)
    first, second = np.empty_like(own.first), np.empty_like(own.second)
    d2 = np.empty_like(own.squared_distance)
    count = np.zeros(chunks, np.int64)
    seg = [np.empty(chunks * CHUNK * 5, np.int64) for _ in range(3)]
    row_start = cell_start[::nx].copy()
    rows = ny * nz
    row_count = np.zeros(rows, np.int64)
    row_capacity = 8 * np.diff(row_start) + 64
    row_out = np.zeros(rows, np.int64)
    np.cumsum(row_capacity[:-1], out=row_out[1:])
    row_buffers = [np.empty(int(row_capacity.sum()), dt)
                   for dt in (np.int64, np.int64, np.float64)]
    by_x, by_x_order = np.empty_like(xyzr), np.empty_like(order)
    window = 2.0 * float(r.max()) * (1.0 + 1e-12)
    grid_args = (xyzr, order, cell_start, origin, size, nx, ny, nz, CHUNK, first, second, d2,
                 own.start, count)
    count_only, blocks_2, blocks_8 = _plain(False), _blocks(2, True), _blocks(8, True)
    variants: dict[str, tuple[Callable[[], object], Callable[[], np.ndarray] | None]] = {
        "search": (search, None),
        "count only": (lambda: count_only(*grid_args), None),
        "blocks 2": (lambda: blocks_2(*grid_args),
                     lambda: _sorted_pairs(first, second, own.start, count)),
        "blocks 8": (lambda: blocks_8(*grid_args),
                     lambda: _sorted_pairs(first, second, own.start, count)),
        "flat loop": (lambda: _flat(*grid_args, *seg),
                      lambda: _sorted_pairs(first, second, own.start, count)),
        "row sort": (lambda: _sort_rows_by_x(row_start, xyzr, order, by_x, by_x_order), None),
        "x-sorted sweep": (lambda: _sweep(by_x, by_x_order, row_start, ny, nz, window,
                                          *row_buffers, row_out, row_count),
                           lambda: _sorted_pairs(row_buffers[0], row_buffers[1], row_out,
                                                 row_count)),
    }
    m = len(reference)
    rng = np.random.default_rng(0)
    destination = rng.permutation(m).astype(np.int64)
    pairs_out, distances_out = np.empty((m, 2), np.int64), np.empty(m)
    gathered = np.empty_like(xyzr)
    variants["gather floor"] = (lambda: _gather_floor(x, r, order, gathered), None)
    variants["scatter floor"] = (lambda: _scatter_floor(reference[:, 0], reference[:, 1],
                                                        own.squared_distance[:m], destination,
                                                        pairs_out, distances_out), None)
    for name, (run, pairs) in variants.items():
        run()
        if pairs is not None and not np.array_equal(pairs(), reference):
            raise SystemExit(f"{name}: pairs differ from the grid's own")
    count_only(*grid_args)
    if int(count.sum()) != m:
        raise SystemExit("count only: contact count differs")
    print(f"\n{case.name}, N = {n:,}: {int(candidates.sum()) / n:.1f} candidates and "
          f"{m / n:.2f} contacts per particle; ns per particle, median of {repeats}")
    print(f"{'kernel':16s}" + "".join(f"{f'{t}T':>9s}" for t in threads))
    results: dict[str, list[float]] = {name: [] for name in variants}
    for t in threads:
        numba.set_num_threads(t)
        # Round-robin over the variants, so that a noisy moment hits them all alike.
        times: dict[str, list[float]] = {name: [] for name in variants}
        for _ in range(repeats):
            for name, (run, _check) in variants.items():
                t0 = time.perf_counter()
                run()
                times[name].append(time.perf_counter() - t0)
        for name in variants:
            results[name].append(float(np.median(times[name])) * 1e9 / n)
    for name, values in results.items():
        print(f"{name:16s}" + "".join(f"{v:9.1f}" for v in values))


def end_to_end(n: int, threads: list[int]) -> None:
    case = make_case(n, 1.0)
    grainsim.find_contacts(case.positions, case.radii)
    print(f"\nfind_contacts end to end, ratio 1, N = {n:,}, 15 calls:")
    for t in threads:
        numba.set_num_threads(t)
        before = resource.getrusage(resource.RUSAGE_SELF)
        times = []
        for _ in range(15):
            t0 = time.perf_counter()
            grainsim.find_contacts(case.positions, case.radii)
            times.append((time.perf_counter() - t0) * 1e9 / n)
        after = resource.getrusage(resource.RUSAGE_SELF)
        system = (after.ru_stime - before.ru_stime) / 15 * 1e9 / n
        print(f"  {t}T: median {np.median(times):.0f}, min {min(times):.0f}, "
              f"max {max(times):.0f} ns per particle; system time {system:.1f} ns per particle")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=200_000)
    parser.add_argument("--ratios", type=float, nargs="+", default=[1.0, 10.0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--end-to-end", action="store_true")
    args = parser.parse_args(argv)
    for ratio in args.ratios:
        measure(args.n, ratio, args.repeats, args.threads)
    if args.end_to_end:
        end_to_end(args.n, args.threads)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
