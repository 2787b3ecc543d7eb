#!/usr/bin/env python
"""Contact detection: grainsim's two grids against scipy, vesin and freud.

``python benchmarks/contacts.py`` prints one table, every number measured in the
same run on the same machine (these machines are shared and noisy, so compare
ratios within a run, not absolute times across runs).

Cases: N random spheres, centres uniform in a cube sized for solid fraction 0.5,
radii uniform in ``[rmax / ratio, rmax]`` for each ratio, plus a bidisperse case
(size ratio 10, 1 % large spheres by number).  Rows:

- ``grainsim center`` / ``grainsim overlap``: :func:`grainsim.find_contacts` with
  default settings, timed end to end (validation, build, query, sorted output).
- ``grainsim overlap best``: the overlap grid at the fastest of a few cell sizes
  (for information; the cell size is picked in this run, at 2 threads).
- ``cKDTree raw``: ``cKDTree(x).query_pairs(2 rmax, output_type="ndarray")``,
  tree build included; its count is candidates, not contacts.
- ``cKDTree``, ``vesin``, ``freud``: the peer's cutoff search at 2 rmax, then the
  pairs filtered to ``|x_i - x_j| < r_i + r_j`` (unique unordered pairs).

Every filtered row must find the same number of contacts (and, unless
``--no-verify``, the very same pairs) as grainsim; a ``MISMATCH`` is printed
otherwise.  Times are the median of the repeats, in ns per particle (wall time
divided by N), with 1 thread and with 2.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

import grainsim

SEED = 20240607
SOLID_FRACTION = 0.5
RMAX = 1.0
#: Candidate pairs filtered per numpy chunk (bounds the filter's temporaries).
FILTER_CHUNK = 1 << 16
#: Target bonds per freud query chunk (freud has no half list, and its full
#: NeighborList costs ~28 bytes per bond; chunking the query points bounds memory).
FREUD_CHUNK_BONDS = 30_000_000
#: Stop repeating one measurement once its repeats have taken this long (s).
TIME_CAP = 30.0
#: Overlap-grid cell sizes tried for the "best" row, in units of 2 rmax.
OVERLAP_FACTORS = (0.1, 0.15, 0.25, 0.35, 0.5, 0.75, 1.0)
#: Cell sizes whose expected entries per particle exceed this are not tried.
MAX_ENTRIES_PER_PARTICLE = 30.0
#: Relative inflation of the peers' cutoff so that no pair in contact can be
#: lost to the peer's own rounding (freud works in float32); the exact float64
#: filter removes the extra candidates.
CUTOFF_SLACK = {"cKDTree": 0.0, "vesin": 1e-9, "freud": 1e-4}


# --------------------------------------------------------------------------- data

@dataclass
class Case:
    name: str
    n: int
    positions: np.ndarray
    radii: np.ndarray
    box: float
    other_cpu: float = 0.0

    @property
    def rmax(self) -> float:
        return float(self.radii.max())


def make_wide_case(n: int, name: str, seed: int = SEED) -> Case:
    """A case of issue 6's wide distributions (see ``benchmarks/wide.py``)."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from wide import make_scene

    positions, radii = make_scene(name, n, SOLID_FRACTION, seed)
    scale = RMAX / float(radii.max())  # the largest radius is RMAX, as in the other cases
    positions, radii = positions * scale, radii * scale
    return Case(name, n, positions, radii, float(np.ptp(positions)))


def make_case(n: int, ratio: float | None, seed: int = SEED) -> Case:
    """Spheres in a cube at solid fraction 0.5; ``ratio=None`` gives the bidisperse case."""
    rng = np.random.default_rng([seed, n, 0 if ratio is None else int(ratio * 1000)])
    if ratio is None:
        radii = np.full(n, RMAX / 10.0)
        n_large = max(1, round(0.01 * n))
        radii[rng.permutation(n)[:n_large]] = RMAX
        name = "bidisperse 10:1, 1% large"
    else:
        radii = rng.uniform(RMAX / ratio, RMAX, n) if ratio != 1 else np.full(n, RMAX)
        name = f"ratio {ratio:g}"
    volume = float(np.sum(4.0 / 3.0 * np.pi * radii ** 3))
    side = (volume / SOLID_FRACTION) ** (1.0 / 3.0)
    positions = rng.uniform(0.0, side, (n, 3))
    return Case(name, n, positions, radii, side)


# ------------------------------------------------------------------------ filters

def filter_contacts(i: np.ndarray, j: np.ndarray, positions: np.ndarray,
                    radii: np.ndarray, *, half: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Keep candidate pairs in contact, exactly as grainsim decides it.

    ``dx*dx + dy*dy + dz*dz < (r_i + r_j)**2`` in float64, numpy, single thread,
    in chunks small enough to stay in cache (and below glibc's mmap threshold, so
    the temporaries do not page-fault).  ``half=True`` first keeps only ``i < j``
    (for full lists that report every pair twice).  Returns the kept pairs ordered
    as ``(min, max)``, unsorted.
    """
    # Gathering from contiguous columns is ~5x faster than rows of an (N, 3) array.
    x, y, z = (np.ascontiguousarray(positions[:, k]) for k in range(3))
    out_i, out_j = [], []
    for s in range(0, len(i), FILTER_CHUNK):
        a = i[s:s + FILTER_CHUNK].astype(np.int64)
        b = j[s:s + FILTER_CHUNK].astype(np.int64)
        if half:
            keep = a < b
            a, b = a[keep], b[keep]
        dx = x[a] - x[b]
        dy = y[a] - y[b]
        dz = z[a] - z[b]
        d2 = dx * dx + dy * dy + dz * dz
        rs = radii[a] + radii[b]
        keep = d2 < rs * rs
        out_i.append(a[keep])
        out_j.append(b[keep])
    a = np.concatenate(out_i) if out_i else np.empty(0, np.int64)
    b = np.concatenate(out_j) if out_j else np.empty(0, np.int64)
    return np.minimum(a, b), np.maximum(a, b)


def filter_by_distance(pairs: np.ndarray, distances: np.ndarray,
                       radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep pairs with the peer's own float64 distance ``d < r_i + r_j`` (vesin)."""
    out_i, out_j = [], []
    for s in range(0, len(pairs), FILTER_CHUNK):
        a = pairs[s:s + FILTER_CHUNK, 0].astype(np.int64)
        b = pairs[s:s + FILTER_CHUNK, 1].astype(np.int64)
        keep = distances[s:s + FILTER_CHUNK] < radii[a] + radii[b]
        out_i.append(a[keep])
        out_j.append(b[keep])
    a = np.concatenate(out_i) if out_i else np.empty(0, np.int64)
    b = np.concatenate(out_j) if out_j else np.empty(0, np.int64)
    return np.minimum(a, b), np.maximum(a, b)


# -------------------------------------------------------------------------- peers

def run_ckdtree(case: Case, threads: int, raw: dict) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial import cKDTree
    t0 = time.perf_counter()
    tree = cKDTree(case.positions)
    pairs = tree.query_pairs(2.0 * case.rmax, output_type="ndarray")
    raw["seconds"] = time.perf_counter() - t0
    raw["candidates"] = len(pairs)
    del tree
    return filter_contacts(pairs[:, 0], pairs[:, 1], case.positions, case.radii)


def run_vesin(case: Case, threads: int, raw: dict) -> tuple[np.ndarray, np.ndarray]:
    import vesin
    cutoff = 2.0 * case.rmax * (1.0 + CUTOFF_SLACK["vesin"])
    t0 = time.perf_counter()
    nl = vesin.NeighborList(cutoff=cutoff, full_list=False, n_threads=threads)
    pairs, distances = nl.compute(case.positions, np.zeros((3, 3)), periodic=False,
                                  quantities="Pd", copy=False)
    raw["seconds"] = time.perf_counter() - t0
    raw["candidates"] = len(pairs)
    result = filter_by_distance(pairs, distances, case.radii)
    del pairs, distances, nl
    return result


def run_freud(case: Case, threads: int, raw: dict) -> tuple[np.ndarray, np.ndarray]:
    import freud
    freud.parallel.set_num_threads(threads)
    r_max = 2.0 * case.rmax * (1.0 + CUTOFF_SLACK["freud"])
    # freud has no non-periodic pair query ("Pair queries in a non-periodic box are
    # not implemented"): use a periodic box padded so no image is within r_max.
    side = case.box + 2.5 * r_max
    points = case.positions - 0.5 * case.box
    density = case.n / case.box ** 3
    per_point = max(1.0, density * 4.0 / 3.0 * np.pi * r_max ** 3)
    chunk = int(max(1024, min(case.n, FREUD_CHUNK_BONDS / per_point)))
    query_args = dict(mode="ball", r_max=r_max, exclude_ii=True)
    out_i, out_j = [], []
    raw_seconds = filter_seconds = 0.0
    candidates = 0
    t0 = time.perf_counter()
    aabb = freud.locality.AABBQuery(freud.box.Box(side, side, side, is2D=False), points)
    for s in range(0, case.n, chunk):
        nlist = aabb.query(points[s:s + chunk], query_args).toNeighborList()
        qi = nlist.query_point_indices.astype(np.int64) + s
        pj = nlist.point_indices
        t1 = time.perf_counter()
        raw_seconds += t1 - t0
        candidates += len(qi)
        a, b = filter_contacts(qi, pj, case.positions, case.radii, half=True)
        out_i.append(a)
        out_j.append(b)
        del nlist, qi, pj
        t0 = time.perf_counter()
        filter_seconds += t0 - t1
    raw["seconds"] = raw_seconds
    raw["candidates"] = candidates // 2
    raw["chunks"] = -(-case.n // chunk)
    return np.concatenate(out_i), np.concatenate(out_j)


PEERS: dict[str, Callable] = {"cKDTree": run_ckdtree, "vesin": run_vesin, "freud": run_freud}
#: Peers with no thread knob: measured once, the same number in both columns.
SINGLE_THREADED = {"cKDTree"}


# ----------------------------------------------------------------------- timing

@dataclass
class Row:
    method: str
    ns: dict = field(default_factory=dict)        # threads -> ns/particle (median)
    contacts: int | None = None
    candidates: int | None = None                 # raw rows: candidate pairs
    is_peer: bool = False
    is_raw: bool = False
    note: str = ""
    stats: dict = field(default_factory=dict)      # threads -> grainsim stats (median run)
    pairs_ok: bool | None = None


def median_run(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    """Run ``fn`` ``repeats`` times (fewer once TIME_CAP is spent); median time, the
    result of the run closest to the median."""
    times, results = [], []
    spent = 0.0
    for _ in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        res = fn()
        dt = time.perf_counter() - t0
        times.append(dt)
        results.append(res)
        spent += dt
        if spent > TIME_CAP:
            break
    med = statistics.median(times)
    k = min(range(len(times)), key=lambda t: abs(times[t] - med))
    return med, results[k], len(times)


def grainsim_run(case: Case, grid: str, cell_size: float | None = None):
    c = grainsim.find_contacts(case.positions, case.radii, grid=grid, cell_size=cell_size)
    return c


def pick_overlap_cell(case: Case, default_cell: float) -> tuple[float, list[str]]:
    """Fastest overlap cell size of a few (one run each, 2 threads)."""
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    sizes = sorted({f * 2.0 * case.rmax for f in OVERLAP_FACTORS} | {default_cell})
    best, best_t, log = default_cell, float("inf"), []
    sample = case.radii[:: max(1, case.n // 20000)]
    for size in sizes:
        # Expected cells per particle of a randomly placed box of side 2r.
        per_particle = float(np.mean((2.0 * sample / size + 1.0) ** 3))
        if per_particle > MAX_ENTRIES_PER_PARTICLE and size != default_cell:
            log.append(f"{size:.3g}: skipped (~{per_particle:.0f} entries/p)")
            continue
        try:
            t0 = time.perf_counter()
            grainsim_run(case, "overlap", size)
            dt = time.perf_counter() - t0
        except (ValueError, MemoryError) as exc:
            log.append(f"{size:.3g}: {type(exc).__name__}")
            continue
        log.append(f"{size:.3g}: {dt * 1e9 / case.n:.0f}")
        if dt < best_t:
            best, best_t = size, dt
        gc.collect()
    return best, log


def sorted_keys(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    return np.sort(a * n + b)


def bench_case(case: Case, threads_list: list[int], repeats: int, verify: bool,
               peers: list[str], log: Callable[[str], None]) -> list[Row]:
    rows: list[Row] = []
    n = case.n
    reference = None

    # grainsim: warm (JIT is compiled at start-up; this warms pages and caches).
    grainsim_run(case, "center")
    default_overlap = grainsim_run(case, "overlap")
    default_cell = float(default_overlap.stats["cell_size"])
    del default_overlap
    best_cell, sweep = pick_overlap_cell(case, default_cell)
    log(f"  overlap cell sweep (size: ns/particle @2T): {', '.join(sweep)}")

    for label, grid, cell in (("grainsim center", "center", None),
                              ("grainsim overlap", "overlap", None),
                              ("grainsim overlap best", "overlap", best_cell),
                              ("grainsim hierarchical", "hierarchical", None),
                              ("grainsim auto", "auto", None)):
        row = Row(label)
        if cell is not None:
            row.note = f"cell {cell:.3g} (default {default_cell:.3g})"
        for t in threads_list:
            numba.set_num_threads(t)
            # The closure runs within this iteration: its loop variables are current.
            med, c, k = median_run(lambda: grainsim_run(case, grid, cell), repeats)  # noqa: B023
            row.ns[t] = med * 1e9 / n
            st = dict(c.stats)
            st["total_seconds"] = med
            st["repeats"] = k
            row.stats[t] = st
            if row.contacts is None:
                row.contacts = len(c)
            elif row.contacts != len(c):
                row.note += f" MISMATCH between thread counts ({row.contacts} vs {len(c)})"
            if reference is None:
                reference = c.pairs[:, 0] * n + c.pairs[:, 1]   # already sorted by (i, j)
            elif verify:
                same = np.array_equal(reference, c.pairs[:, 0] * n + c.pairs[:, 1])
                row.pairs_ok = same if row.pairs_ok is None else (row.pairs_ok and same)
            del c
            gc.collect()
        if cell is not None and cell != default_cell:
            default_row = rows[-1]
            t2 = threads_list[-1]
            if default_row.ns[t2] <= row.ns[t2]:
                # The one-shot sweep is noisy: when its pick is slower than the
                # default once repeated, the default is the best size we know.
                row = Row(label, ns=dict(default_row.ns), contacts=default_row.contacts,
                          stats=default_row.stats, pairs_ok=default_row.pairs_ok,
                          note=f"sweep pick {cell:.3g} was slower than the default "
                               f"{default_cell:.3g} when repeated: default kept")
        rows.append(row)
        log(f"  {label}: " + ", ".join(f"{t}T {row.ns[t]:.0f} ns" for t in threads_list))

    for name in peers:
        row = Row(name, is_peer=True)
        raw_row = Row(f"{name} raw", is_peer=True, is_raw=True) if name == "cKDTree" else None
        raw_ns = {}
        thread_counts = threads_list[:1] if name in SINGLE_THREADED else threads_list
        for t in thread_counts:
            raws: list[dict] = []

            def once(name=name, t=t, raws=raws):
                raw: dict = {}
                res = PEERS[name](case, t, raw)
                raws.append(raw)
                return res

            try:
                med, (a, b), k = median_run(once, repeats)
            except (MemoryError, RuntimeError, ValueError) as exc:
                row.note = f"failed: {type(exc).__name__}: {exc}"
                break
            raw_med = statistics.median(r["seconds"] for r in raws)
            raw_ns[t] = raw_med * 1e9 / n
            row.ns[t] = med * 1e9 / n
            row.candidates = raws[-1]["candidates"]
            if row.contacts is None:
                row.contacts = len(a)
            elif row.contacts != len(a):
                row.note += f" MISMATCH between thread counts ({row.contacts} vs {len(a)})"
            if verify and reference is not None:
                same = np.array_equal(reference, sorted_keys(a, b, n))
                row.pairs_ok = same if row.pairs_ok is None else (row.pairs_ok and same)
            extra = f", {raws[-1]['chunks']} query chunks" if "chunks" in raws[-1] else ""
            row.note = (row.note + f" raw {raw_ns[t]:.0f} ns @{t}T{extra};").strip()
            del a, b
            gc.collect()
            log(f"  {name} {t}T: {row.ns[t]:.0f} ns/particle (raw {raw_ns[t]:.0f}), "
                f"{row.candidates} candidates, {k} repeats")
        if name in SINGLE_THREADED and row.ns:
            for t in threads_list[1:]:
                row.ns[t] = row.ns[threads_list[0]]
            row.note = "single-threaded (no knob): same run in both columns; " + row.note
        if raw_row is not None and raw_ns:
            raw_row.ns = {t: raw_ns[thread_counts[0]] for t in threads_list}
            raw_row.candidates = row.candidates
            raw_row.note = "query_pairs only (tree build included); count = candidates"
            rows.append(raw_row)
        rows.append(row)
    return rows


# ----------------------------------------------------------------------- report

def fastest_peer(rows: list[Row], t: int) -> tuple[str, float] | None:
    peers = [(r.method, r.ns[t]) for r in rows if r.is_peer and not r.is_raw and t in r.ns]
    return min(peers, key=lambda p: p[1]) if peers else None


def format_table(results: list[tuple[Case, list[Row]]], threads_list: list[int],
                 markdown: bool) -> str:
    t1, t2 = threads_list[0], threads_list[-1]
    head = ["case", "N", "method", f"ns/p {t1}T", f"ns/p {t2}T", "contacts",
            f"vs fastest peer {t2}T", f"vs fastest peer {t1}T"]
    body = []
    for case, rows in results:
        fp2, fp1 = fastest_peer(rows, t2), fastest_peer(rows, t1)
        ref = rows[0].contacts
        for r in rows:
            if r.is_raw:
                count = f"({r.candidates} cand.)"
            else:
                count = "-" if r.contacts is None else str(r.contacts)
                if r.contacts is not None and r.contacts != ref:
                    count += " MISMATCH"
                if r.pairs_ok is False:
                    count += " PAIRS DIFFER"
            s2 = f"{fp2[1] / r.ns[t2]:.2f}x" if fp2 and t2 in r.ns else "-"
            s1 = f"{fp1[1] / r.ns[t1]:.2f}x" if fp1 and t1 in r.ns else "-"
            body.append([case.name, f"{case.n:,}", r.method,
                         f"{r.ns[t1]:.0f}" if t1 in r.ns else "-",
                         f"{r.ns[t2]:.0f}" if t2 in r.ns else "-", count, s2, s1])
    if markdown:
        lines = ["| " + " | ".join(head) + " |",
                 "|" + "|".join("---" if k < 3 else "---:" for k in range(len(head))) + "|"]
        lines += ["| " + " | ".join(b) + " |" for b in body]
        return "\n".join(lines)
    widths = [max(len(head[k]), *(len(b[k]) for b in body)) for k in range(len(head))]
    def fmt(cells):
        return "  ".join(c.ljust(w) if k < 3 else c.rjust(w)
                         for k, (c, w) in enumerate(zip(cells, widths)))
    lines = [fmt(head), "  ".join("-" * w for w in widths)]
    prev = None
    for b in body:
        if prev is not None and b[0:2] != prev:
            lines.append("")
        prev = b[0:2]
        lines.append(fmt(b))
    return "\n".join(lines)


def format_details(results, threads_list) -> str:
    lines = []
    for case, rows in results:
        lines.append(f"{case.name}, N={case.n:,} (cube side {case.box:.4g}, rmax {case.rmax:g}; "
                     f"other processes used {100 * case.other_cpu:.0f}% of CPU time"
                     f"{' <- DISTURBED' if case.other_cpu > 0.05 else ''}):")
        for r in rows:
            if r.stats:
                for t in threads_list:
                    st = r.stats[t]
                    tot = st["total_seconds"]
                    other = tot - st["build_seconds"] - st["query_seconds"]
                    enc = (f", encounters/p {st['encounters'] / case.n:.1f}"
                           if "encounters" in st else "")
                    lines.append(
                        f"  {r.method:22s} {t}T: total {tot * 1e3:7.1f} ms = build "
                        f"{st['build_seconds'] * 1e3:6.1f} + query {st['query_seconds'] * 1e3:6.1f}"
                        f" + other {other * 1e3:5.1f}; cell {st['cell_size']:.3g}, cells "
                        f"{st['cells']:,}, occupied {st['occupied_cells']:,}, entries/p "
                        f"{st['entries'] / case.n:.2f}, candidates/p "
                        f"{st['candidates'] / case.n:.1f}{enc}, contacts/p "
                        f"{r.contacts / case.n:.2f}, memory {st['memory_bytes'] / 2**20:.1f} MiB"
                        f" [{st['repeats']} rep]")
                if r.note:
                    lines.append(f"  {'':22s} {r.note}")
            elif r.is_peer and not r.is_raw:
                cand = f"; candidates/p {r.candidates / case.n:.1f}" if r.candidates else ""
                lines.append(f"  {r.method:22s} {r.note.rstrip(';')}{cand}")
    return "\n".join(lines)


def verdicts(results, threads_list) -> list[str]:
    t1, t2 = threads_list[0], threads_list[-1]
    out = []
    for case, rows in results:
        gs = [r for r in rows if r.method in ("grainsim center", "grainsim overlap")]
        fp2, fp1 = fastest_peer(rows, t2), fastest_peer(rows, t1)
        if not gs or not fp2:
            continue
        best2 = min(gs, key=lambda r: r.ns[t2])
        best1 = min(gs, key=lambda r: r.ns[t1])
        peer_best_any = min(v for r in rows if r.is_peer and not r.is_raw for v in r.ns.values())
        s2 = fp2[1] / best2.ns[t2]
        s1 = fp1[1] / best1.ns[t1]
        s1_any = peer_best_any / best1.ns[t1]
        counts = {r.contacts for r in rows if not r.is_raw and r.contacts is not None}
        ok_counts = len(counts) == 1 and all(r.pairs_ok is not False for r in rows)
        out.append(
            f"{case.name}, N={case.n:,}: "
            f"{'PASS' if s2 >= 10 else 'FAIL'} >=10x @{t2}T ({best2.method.split()[-1]} "
            f"{s2:.1f}x vs {fp2[0]}); "
            f"{'PASS' if s1 > 1 else 'FAIL'} faster than every peer @{t1}T "
            f"({best1.method.split()[-1]} {s1:.1f}x vs {fp1[0]} @{t1}T; "
            f"{s1_any:.1f}x vs the best peer at any thread count); "
            f"contacts {'match' if ok_counts else 'MISMATCH'}")
    return out


def machine_info(threads_list) -> list[str]:
    model = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    versions = [f"python {platform.python_version()}", f"numpy {np.__version__}",
                f"numba {numba.__version__}", f"grainsim {grainsim.__version__}"]
    for mod in ("scipy", "vesin", "freud"):
        try:
            versions.append(f"{mod} {__import__(mod).__version__}")
        except Exception:
            versions.append(f"{mod} (not installed)")
    try:
        layer = numba.threading_layer()
    except ValueError:
        layer = "?"
    import subprocess
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here,
                              capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "grainsim"],
                               cwd=os.path.dirname(here), capture_output=True,
                               text=True).stdout.strip()
        git = f"{head}{' + uncommitted changes in grainsim/' if dirty else ''}"
    except OSError:
        git = "?"
    versions[3] += f" (git {git})"
    return [f"machine: {model}, {os.cpu_count()} logical CPUs ({usable} usable), "
            f"{platform.system()} {platform.release()}",
            "versions: " + ", ".join(versions),
            f"threads: grainsim numba.set_num_threads(t) [numba threading layer {layer}]; "
            f"vesin NeighborList(n_threads=t); freud.parallel.set_num_threads(t); "
            f"cKDTree.query_pairs has no thread knob (single-threaded); "
            f"the peers' r_i + r_j filter is numpy, single-threaded; t in {threads_list}"]


def cpu_snapshot() -> tuple[float, float, float]:
    """(wall, busy CPU seconds of the whole machine, CPU seconds of this process)."""
    busy = float("nan")
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        busy = (sum(v[:3]) + sum(v[5:8])) / os.sysconf("SC_CLK_TCK")  # all but idle, iowait
    except (OSError, ValueError):
        pass
    t = os.times()
    return time.time(), busy, t.user + t.system


def other_cpu_share(start) -> float:
    """Share of the machine's CPU time used by other processes since ``start``."""
    end = cpu_snapshot()
    wall = end[0] - start[0]
    other = (end[1] - start[1]) - (end[2] - start[2])
    return max(0.0, other / (wall * (os.cpu_count() or 1))) if wall > 0 else 0.0


def warm_up() -> None:
    """Compile every grainsim kernel (both grids, both search passes) before timing."""
    rng = np.random.default_rng(1)
    for n in (2000, 20000):
        x = rng.uniform(0, 10 * (n / 2000) ** (1 / 3), (n, 3))
        r = rng.uniform(0.1, 0.5, n)
        for t in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(t)
            for grid in ("center", "overlap"):
                grainsim.find_contacts(x, r, grid=grid)
                grainsim.find_contacts(x, r, grid=grid,
                                       cell_size=0.3 if grid == "overlap" else 3.0)
            for grid in ("hierarchical", "auto"):
                grainsim.find_contacts(x, r, grid=grid)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, nargs="+", default=[200_000, 1_000_000],
                   help="numbers of spheres (default: 200000 1000000)")
    p.add_argument("--ratios", type=float, nargs="+", default=[1, 2, 10, 50],
                   help="rmax/rmin of the uniform radius distributions (default: 1 2 10 50)")
    p.add_argument("--no-bidisperse", action="store_true", help="skip the bidisperse case")
    p.add_argument("--wide", action="store_true",
                   help="also the wide distributions of issue 6: bidisperse 10, 20, 50 "
                        "(1%% large) and a power law over 1:50")
    p.add_argument("--repeats", type=int, default=None,
                   help="timed runs per measurement, median quoted "
                        "(default: 5 for N <= 200000, else 3; capped at ~30 s each)")
    p.add_argument("--threads", type=int, nargs=2, default=[1, 2], metavar=("T1", "T2"),
                   help="the two thread counts (default: 1 2)")
    p.add_argument("--peers", nargs="*", default=list(PEERS), choices=list(PEERS),
                   help="peers to run (default: all)")
    p.add_argument("--quick", action="store_true",
                   help="smoke run: N=50000, 1 repeat")
    p.add_argument("--no-verify", action="store_true",
                   help="check contact counts only, not that the pairs are identical")
    p.add_argument("--wait-idle", type=float, default=0.0, metavar="SECONDS",
                   help="wait up to SECONDS for other processes to leave the CPUs idle")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    args = p.parse_args(argv)
    if args.quick:
        args.n, args.repeats = [50_000], 1
    threads_list = list(args.threads)
    if max(threads_list) > numba.config.NUMBA_NUM_THREADS:
        p.error(f"numba allows at most {numba.config.NUMBA_NUM_THREADS} threads here")

    available = []
    for name, mod in (("cKDTree", "scipy"), ("vesin", "vesin"), ("freud", "freud")):
        if name not in args.peers:
            continue
        try:
            __import__(mod)
            available.append(name)
        except ImportError:
            print(f"warning: {mod} not installed, skipping {name} "
                  f"(pip install -e '.[bench]')", file=sys.stderr)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    if args.wait_idle > 0:
        deadline = time.time() + args.wait_idle
        while True:
            snap = cpu_snapshot()
            time.sleep(5.0)
            busy = other_cpu_share(snap)
            if busy < 0.1 or time.time() > deadline:
                log(f"other processes use {100 * busy:.0f}% of CPU time; starting")
                break
            log(f"other processes use {100 * busy:.0f}% of CPU time; waiting ...")
    load_start = os.getloadavg()[0]
    cpu_start = cpu_snapshot()
    if load_start > 0.5:
        log(f"warning: load average {load_start:.2f} before starting: other processes "
            f"are using the CPUs, timings will be disturbed")
    log("compiling grainsim kernels ...")
    t0 = time.perf_counter()
    warm_up()
    log(f"  done in {time.perf_counter() - t0:.1f} s")

    ratios: list[float | None] = list(args.ratios)
    if not args.no_bidisperse:
        ratios.append(None)
    results = []
    wide = ["bidisperse-10", "bidisperse-20", "bidisperse-50", "powerlaw-50"] if args.wide else []
    for n in args.n:
        repeats = args.repeats or (5 if n <= 200_000 else 3)
        for ratio in ratios + wide:
            case = make_wide_case(n, ratio) if isinstance(ratio, str) else make_case(n, ratio)
            log(f"{case.name}, N={n:,}, {repeats} repeats")
            snap = cpu_snapshot()
            rows = bench_case(case, threads_list, repeats, not args.no_verify, available, log)
            case.other_cpu = other_cpu_share(snap)
            log(f"  other processes: {100 * case.other_cpu:.0f}% of CPU time")
            results.append((case, rows))
            del case
            gc.collect()

    print("\n".join(machine_info(threads_list)))
    other = other_cpu_share(cpu_start)
    print(f"other processes used {100 * other:.0f}% of the machine's CPU time during the run "
          f"(load average at start {load_start:.2f})"
          + ("  <- WARNING: timings are disturbed" if other > 0.05 else ""))
    print(f"timing: median of up to {args.repeats or '5 (N<=200k) / 3'} repeats per cell "
          f"(fewer once a measurement passes {TIME_CAP:g} s), ns per particle = wall time / N; "
          f"grainsim timed end to end through find_contacts (sorted pairs + distances); "
          f"peers include their own build, cutoff 2 rmax, then the exact r_i + r_j filter")
    print(f"cases: centres uniform in a cube at solid fraction {SOLID_FRACTION}, "
          f"rmax = {RMAX:g}, seed {SEED}")
    print()
    print(format_table(results, threads_list, args.markdown))
    print()
    print("grainsim stats (median run) and peer details:")
    print(format_details(results, threads_list))
    print()
    print("verdict (target: better default grainsim grid >= 10x the fastest peer with "
          f"{threads_list[-1]} threads, and faster than every peer with {threads_list[0]}):")
    for line in verdicts(results, threads_list):
        print("  " + line)
    mismatch = any(
        (r.contacts is not None and not r.is_raw and r.contacts != rows[0].contacts)
        or r.pairs_ok is False for _, rows in results for r in rows)
    if mismatch:
        print("\n*** MISMATCH: not every method found the same contacts; see the table ***")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
