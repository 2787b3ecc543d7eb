"""PNG plots of a sweep (matplotlib, Agg backend), sized for a page column.

Each function takes the parsed rows of ``results.csv`` and a folder, writes one
PNG and returns its path (or None when the rows hold nothing to plot).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from ..io.files import atomic_path  # noqa: E402

#: Width of one page column (inches); panels are this wide.
COLUMN_WIDTH = 3.4
PANEL_HEIGHT = 2.6
DPI = 200
#: Every plot this module may write (what ``grainsim compare`` owns in its folder).
PLOT_FILES = ("time_vs_ratio.png", "tests_per_particle.png", "grid_memory.png", "phases.png",
              "speedup_heatmap.png")


def _save(fig, path: Path) -> None:
    """Save ``fig`` as ``path`` atomically (a crash never leaves half a PNG)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI)
STYLE = {"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
         "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.markersize": 4}
PHASE_NAMES = {"grid_build_s": "grid build", "pair_search_s": "pair search",
               "history_s": "pair history", "forces_s": "forces", "walls_s": "walls",
               "integration_s": "integration", "reorder_s": "reorder"}


def _series(rows: list[dict], reading: str = "ratio"):
    """{distribution: {grid_label: rows sorted by ratio}} for one reading."""
    out: dict = defaultdict(lambda: defaultdict(list))
    for row in rows:
        if row["reading"] == reading:
            out[row["distribution"]][row["grid_label"]].append(row)
    for grids in out.values():
        for label in grids:
            grids[label].sort(key=lambda r: r["ratio"])
    return out


def _panels(count: int):
    columns = min(count, 2)
    lines = -(-count // columns)
    fig, axes = plt.subplots(lines, columns, figsize=(COLUMN_WIDTH * columns,
                                                      PANEL_HEIGHT * lines),
                             squeeze=False, constrained_layout=True)
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:count])


def _versus_ratio(rows, out: Path, name: str, value, ylabel: str, title: str,
                  logy: bool = True) -> Path | None:
    series = _series(rows)
    if not series:
        return None
    with plt.rc_context(STYLE):
        fig, axes = _panels(len(series))
        for ax, (distribution, grids) in zip(axes, sorted(series.items())):
            for label, grid_rows in sorted(grids.items()):
                x = [r["ratio"] for r in grid_rows]
                y = [value(r) for r in grid_rows]
                ax.plot(x, y, marker="o", label=label)
            ax.set_xscale("log")
            if logy:
                ax.set_yscale("log")
            ax.set_xlabel("rmax / rmin")
            ax.set_ylabel(ylabel)
            ax.set_title(f"{title}: {distribution} radii")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend()
        path = out / name
        _save(fig, path)
        plt.close(fig)
    return path


def plot_time_vs_ratio(rows: list[dict], out: Path) -> Path | None:
    """Time per particle-step against rmax/rmin, one line per grid, log axes."""
    return _versus_ratio(rows, out, "time_vs_ratio.png", lambda r: r["ns_per_particle_step"],
                         "time per particle-step (ns)", "fixed N, fixed solid fraction")


def plot_tests_per_particle(rows: list[dict], out: Path) -> Path | None:
    """Distance tests per particle against rmax/rmin, one line per grid."""
    return _versus_ratio(rows, out, "tests_per_particle.png",
                         lambda r: max(r["candidates_per_particle"], 1e-3),
                         "distance tests per particle", "candidate tests")


def plot_grid_memory(rows: list[dict], out: Path) -> Path | None:
    """Grid memory per particle against rmax/rmin, one line per grid."""
    return _versus_ratio(rows, out, "grid_memory.png",
                         lambda r: r["grid_memory_bytes"] / r["n"],
                         "grid memory per particle (bytes)", "grid memory")


def phase_shares(row: dict, phases: list[str]) -> dict[str, float]:
    """Fractions of a row's time per step spent in each phase, summing to 1.

    Each phase's time is the median over the repeats, as is the total, so the
    phases need not add up to the total exactly: the shares are the phase
    medians divided by their sum.  (The engine's timers cover all but about
    1 % of a step's wall time, the Python between the kernels, so nothing
    real is left out; what the medians disagree by is the machine's noise.)
    """
    times = {p: max(float(row.get(p) or 0.0), 0.0) for p in phases}
    total = sum(times.values())
    return {p: t / total if total > 0 else 0.0 for p, t in times.items()}


def _case_label(row: dict, reading: str) -> str:
    if reading == "ratio":
        return f"{row['ratio']:g}"
    return f"{1e3 * row['rmin_m']:g}-{1e3 * row['rmax_m']:g}"


def plot_phases(rows: list[dict], out: Path) -> Path | None:
    """Share of the time per step by phase, stacked to 1 on a linear axis.

    One panel per reading and distribution; per case, one bar per grid (the
    second hatched), each stacked from the fractions of :func:`phase_shares`
    and topped by that grid's total time per particle-step (ns), so that the
    shares read truthfully (a log axis would not) and the absolute times (on
    log axes in ``time_vs_ratio.png``) stay at hand.
    """
    panels = []
    for reading in ("ratio", "box"):
        for distribution, grids in sorted(_series(rows, reading).items()):
            panels.append((reading, distribution, grids))
    if not panels:
        return None
    phases = [p for p in PHASE_NAMES if any(r.get(p, 0) for r in rows)]
    names = [PHASE_NAMES[p] for p in phases]
    colors = list(plt.get_cmap("tab10").colors[:len(phases)])
    hatches = ["", "////", "...", "xx"]
    with plt.rc_context(STYLE):
        fig, axes = _panels(len(panels))
        labels_seen: list[str] = []
        for ax, (reading, distribution, grids) in zip(axes, panels):
            labels = sorted(grids, key=lambda s: (s != "center", s))
            cases = sorted({(r["ratio"], r["rmin_m"], r["rmax_m"]): r for g in grids.values()
                            for r in g}.items())
            keys = [key for key, _ in cases]
            width = 0.8 / len(labels)
            for k, label in enumerate(labels):
                if label not in labels_seen:
                    labels_seen.append(label)
                by_case = {(r["ratio"], r["rmin_m"], r["rmax_m"]): r for r in grids[label]}
                x = np.arange(len(keys)) + (k - (len(labels) - 1) / 2) * width
                present = [key in by_case for key in keys]
                shares = [phase_shares(by_case[key], phases) if key in by_case else None
                          for key in keys]
                bottom = np.zeros(len(keys))
                for p, name in enumerate(phases):
                    h = np.array([s[name] if s else 0.0 for s in shares])
                    ax.bar(x, h, width, bottom=bottom, color=colors[p],
                           edgecolor="black", linewidth=0.3,
                           hatch=hatches[labels_seen.index(label) % len(hatches)])
                    bottom += h
                for xi, key, here in zip(x, keys, present):
                    if here:
                        ns = by_case[key]["ns_per_particle_step"]
                        ax.text(xi, 1.02, f"{ns:.0f}" if ns >= 100 else f"{ns:.3g}",
                                ha="center", va="bottom", rotation=90, fontsize=5)
            ax.set_xticks(np.arange(len(keys)), [_case_label(r, reading) for _, r in cases])
            ax.set_xlim(-0.6, len(keys) - 0.4)
            ax.set_ylim(0.0, 1.22)
            ax.set_yticks(np.linspace(0.0, 1.0, 6))
            ax.set_xlabel("rmax / rmin" if reading == "ratio" else "rmin-rmax (mm)")
            ax.set_ylabel("share of the time per step")
            ax.set_title(f"{distribution} radii, {reading} reading")
            ax.grid(True, axis="y", alpha=0.3)
        handles = [Patch(facecolor="white", edgecolor="black", linewidth=0.3,
                         hatch=hatches[i % len(hatches)]) for i in range(len(labels_seen))]
        handles += [Patch(facecolor=c, edgecolor="black", linewidth=0.3) for c in colors]
        fig.legend(handles, [f"grid {label}" for label in labels_seen] + names,
                   loc="outside lower center", ncol=min(len(handles), 5), frameon=False)
        fig.suptitle("Share of the time per step by phase (one bar per grid; number above: "
                     "total ns per particle-step)", fontsize=8)
        path = out / "phases.png"
        _save(fig, path)
        plt.close(fig)
    return path


def speedup_grid(rows: list[dict], distribution: str, slow: str, fast: str):
    """(rmin values, rmax values, matrix) of time(slow) / time(fast) in the box reading."""
    times = {(r["rmin_m"], r["rmax_m"], r["grid_label"]): r["time_per_step_s"]
             for r in rows if r["reading"] == "box" and r["distribution"] == distribution}
    rmins = sorted({k[0] for k in times})
    rmaxs = sorted({k[1] for k in times})
    matrix = np.full((len(rmaxs), len(rmins)), np.nan)
    for i, b in enumerate(rmaxs):
        for j, a in enumerate(rmins):
            if (a, b, slow) in times and (a, b, fast) in times:
                matrix[i, j] = times[(a, b, slow)] / times[(a, b, fast)]
    return rmins, rmaxs, matrix


def plot_speedup_heatmap(rows: list[dict], out: Path, slow: str = "center",
                         fast: str = "overlap") -> Path | None:
    """Heat map of time(center) / time(overlap) over (rmin, rmax), fixed box and N."""
    distributions = sorted({r["distribution"] for r in rows if r["reading"] == "box"})
    labels = {r["grid_label"] for r in rows}
    if not distributions or slow not in labels or fast not in labels:
        return None
    with plt.rc_context(STYLE):
        fig, axes = _panels(len(distributions))
        maps = [speedup_grid(rows, d, slow, fast) for d in distributions]
        finite = np.concatenate([m[2][np.isfinite(m[2])] for m in maps])
        if finite.size == 0:
            plt.close(fig)
            return None
        bound = max(float(np.max(np.abs(np.log10(finite)))), 0.1)
        norm = LogNorm(10 ** -bound, 10 ** bound)
        for ax, distribution, (rmins, rmaxs, matrix) in zip(axes, distributions, maps):
            image = ax.imshow(matrix, origin="lower", cmap="RdBu", norm=norm, aspect="auto")
            for i in range(matrix.shape[0]):
                for j in range(matrix.shape[1]):
                    if np.isfinite(matrix[i, j]):
                        ax.text(j, i, f"{matrix[i, j]:.2g}", ha="center", va="center",
                                fontsize=7)
            ax.set_xticks(range(len(rmins)), [f"{1e3 * a:g}" for a in rmins])
            ax.set_yticks(range(len(rmaxs)), [f"{1e3 * b:g}" for b in rmaxs])
            ax.set_xlabel("rmin (mm)")
            ax.set_ylabel("rmax (mm)")
            ax.set_title(f"speed-up of {fast} over {slow}: {distribution}")
            fig.colorbar(image, ax=ax, label=f"time({slow}) / time({fast})")
        path = out / "speedup_heatmap.png"
        _save(fig, path)
        plt.close(fig)
    return path


def write_plots(rows: list[dict], out: Path, slow: str = "center",
                fast: str = "overlap") -> list[Path]:
    """Every plot this sweep's rows allow; returns the paths written."""
    paths = [plot_time_vs_ratio(rows, out), plot_phases(rows, out),
             plot_tests_per_particle(rows, out), plot_grid_memory(rows, out),
             plot_speedup_heatmap(rows, out, slow, fast)]
    return [p for p in paths if p is not None]
