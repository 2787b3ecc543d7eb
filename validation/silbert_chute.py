"""Silbert et al. (2001) chute flow: Bagnold profile, flat density, flow stopping; LAMMPS alongside.

    python validation/silbert_chute.py [--angles 22 24 26] [--layers 20 16 11]
                                       [--time 120 200 200] [--window 40] [--legs 4]
                                       [--cell 10] [--dt 2e-4] [--stop-angle 18]
                                       [--base rough|grid] [--no-lammps]
                                       [--out validation/silbert_chute-out]

A validation, not a unit test (``tests/test_silbert_chute.py`` runs a reduced
version).  The setup of LAMMPS's ``bench/in.chute`` as the peer deck
``lammps-chute.in`` builds it, in its reduced units (diameter d = 1, mass 1,
g = 1, time unit tau = sqrt(d / g)): ``gran/hooke/history`` with
kn = 2e5, kt = 2/7 kn, gamma_n = 50, no tangential damping (dampflag 0),
mu = 0.5 (the deck: dt = 1e-4); flowing spheres on a simple cubic lattice of spacing
1.05 above a frozen base; periodic in x and y, open top; gravity tilted by
theta (x downslope).  The base (:func:`base_state`): the deck's square grid
of frozen spheres (spacing 1.05, jittered by up to 0.2 in x and y) and, with
``--base rough`` (the default, Silbert et al.'s kind of base, a frozen slice
of a random packing), the spheres of a random loose pile that settled onto
it and lie below z = 2, frozen with it; ``--base grid`` keeps the deck's grid
alone (too smooth: the flows slip on it, see ``docs/guides/validation.rst``).
The cell is smaller than the deck's (42 x 42 x 19 layers) so that the runs
fit the 10-minute budget: ``--cell`` spheres along x and y (10: a 10.5 d x
10.5 d cell) and ``--layers`` lattice layers per angle (20 at 22 degrees: a
pile about 16.8 d deep once it has compacted, a 13.6 d one slowly loses
speed there; 16 at 24: 13.9 d; 11 at 26: 10.1 d, deeper piles are still
accelerating after 100 tau).  Silbert et al. used cells of 20 d x 10 d and
depths of 10-40 d.  The time step is ``--dt`` (2e-4, 25 steps per contact;
the deck's is 1e-4) so that the flows can run the 200 tau they take to
become steady at 24 and 26 degrees within the budget.

Runs (two processes side by side, one thread each):

1. ``--angles`` (22, 24, 26 degrees), each from the lattice at rest for
   ``--time`` tau (120, 200, 200: the flows at 24 and 26 degrees climb for
   about 140 tau before they hold steady).  Averages over the last ``--window``
   tau (40; a sample every 0.5 tau): the downslope velocity ``vx(z)`` of
   the flowing spheres in bins of 0.5 d of centre height above the base
   (``z0``, the mean centre height of the base's top spheres, is z = 0), and
   the solid fraction ``phi(z)`` (each sphere's exact volume in each slab of
   1 d, base included).  The flow height ``h`` is where ``phi`` falls to
   half its bulk value.  Steady: the mean velocity over the window and over
   the window before it differ by the stated "drift" (:func:`drift`), read
   against the "scatter" of its means over the window's four quarters
   (:func:`scatter`).
2. **Bagnold**: ``vx(z) = v_s + c (h^{3/2} - (h - z)^{3/2})``
   fitted by least squares (``v_s`` the slip at the base, ``c`` the
   amplitude; ``h`` fixed by the density profile) over the bulk,
   ``2 <= z <= h - 2``; its R^2 is reported (target >= 0.99).  R^2 alone
   discriminates little (a straight line fits a Bagnold profile over these
   bins with R^2 ~ 0.99 too), so the script also gives the exponent ``a`` of
   ``v_s + c (h^a - (h - z)^a)`` that fits best (Bagnold: 1.5) and the R^2
   of a straight line.  The solid
   fraction over the bulk bins (1 <= z <= h - 2): mean and largest relative
   deviation (flat: within a few per cent).
3. **Stopping** (h_stop): the 22-degree flow, continued at ``--stop-angle``
   (below the angle of repose theta_r, about 20 degrees in Silbert et al.'s
   system), must come to rest: the mean velocity after ``--stop-time`` tau.
4. **LAMMPS** (Debian's ``lmp``, when installed), at ``--compare-angle``
   (24): the window of that run is run as ``--legs`` (4) legs of 10 tau,
   each a new simulation from the state the run was in when the leg began
   (empty shear history), and LAMMPS runs the same legs from the same
   states; the profiles ``vx(z)`` of the window, pooled over the legs, are
   compared bin by bin over the bulk (2 <= z <= h - 2; tolerance 2 % of the
   largest velocity).  The flow is chaotic (the two codes' trajectories
   part after a fraction of a tau, from rounding), so the agreement is
   statistical; starting the legs alike keeps the slow fluctuations of the
   mean flow (tens of tau) common to both codes, so that what is compared
   is what the two do with the same flow over 10 tau, not two samples of
   its wandering.

Silbert, Ertas, Grest, Halsey, Levine and Plimpton, "Granular flow down an
inclined plane: Bagnold scaling and rheology", Phys. Rev. E 64, 051302 (2001).
The paper was not available here: its setup is taken from LAMMPS's
``bench/in.chute`` (written for it) and the reference numbers quoted (steady
flows between about 20 and 26 degrees, a density independent of depth in
the bulk, Bagnold's profile) from its abstract and from Silbert et al., Phys.
Fluids 15, 1 (2003), whose abstract gives the three angles theta_r, theta_m
and theta_max of the flow/no-flow phase diagram.

Writes ``silbert_chute.csv`` (one row per angle), ``profiles.csv`` (the
profiles), ``series.csv`` (the mean velocity every 0.5 tau),
``silbert_chute.md`` (the tables) and ``silbert_chute.png`` to ``--out``;
prints the tables.
"""

from __future__ import annotations

import argparse
import copy
import csv
import math
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import grainsim

DENSITY = 6.0 / math.pi          # mass 1 for diameter 1 (the deck's 1.9098593)
KN, GAMMA_N, MU = 2e5, 50.0, 0.5
DECK_DT = 1e-4                    # bench/in.chute's time step (tau); a contact lasts 5e-3
DT, SKIN, SPACING, JITTER = 2e-4, 0.1, 1.05, 0.2  # DT: --dt
BASE_PILE, BASE_SETTLE, BASE_CUT = 4, 6.0, 2.0  # rough base: spheres per grid site, tau of
#                                               collapse, height (d) frozen below
SAMPLE = 0.5                      # tau between samples
VBIN, PBIN = 0.5, 1.0             # bin widths (d) of the velocity and density profiles
STOPPED = 1e-3                    # mean |vx| (d / tau) below which a flow is at rest


def material(friction: float = MU) -> grainsim.Material:
    """Silbert's hooke law (the module's constants), with sliding friction ``friction``."""
    return grainsim.Material(density=DENSITY, youngs_modulus=1.0, poisson_ratio=0.3,
                             restitution=0.5, friction=friction, normal_stiffness=KN,
                             normal_damping=GAMMA_N, tangential_damping=0.0)


def random_spheres(rng: np.random.Generator, n: int, length: float, z_lo: float,
                   z_hi: float) -> np.ndarray:
    """``n`` centres of unit spheres, uniform at random in the slab, none overlapping.

    Random sequential addition in ``[0, length)^2 x [z_lo, z_hi]``, periodic in x
    and y (a centre closer than 1.01 d to one already placed is drawn again).
    """
    centres = np.empty((n, 3))
    placed = 0
    while placed < n:
        c = np.array([rng.uniform(0.0, length), rng.uniform(0.0, length),
                      rng.uniform(z_lo, z_hi)])
        d = centres[:placed] - c
        d[:, :2] -= length * np.round(d[:, :2] / length)
        if placed == 0 or np.min(np.einsum("ij,ij->i", d, d)) >= 1.0201:  # 1.01 d apart
            centres[placed] = c
            placed += 1
    return centres


def base_state(cell: int, seed: int = 4767, rough: bool = True) -> dict:
    """The frozen base: its centres, the cell's side and ``z0``, the origin of the profiles.

    ``rough=False``: the deck's base, one square grid (spacing 1.05, jitter
    0.2) at z = 0.  ``rough=True`` (the default, Silbert et al.'s kind of
    base, a frozen slice of a random packing): ``BASE_PILE * cell^2`` spheres
    placed at random (:func:`random_spheres`, in a slab ``3 BASE_PILE`` d
    deep) fall onto that grid and settle for ``BASE_SETTLE`` tau under
    vertical gravity, and those whose centres end below z = ``BASE_CUT`` are
    frozen with the grid.  (Spheres started on a lattice instead settle into
    an ordered layer, and the flows slip on it: see
    ``docs/guides/validation.rst``.)  ``z0`` is the mean centre height of the
    base's top spheres (those above ``BASE_CUT - 1``; 0 for the grid).
    """
    rng = np.random.default_rng(seed)
    g = np.arange(cell) * SPACING
    length = cell * SPACING
    bx, by = np.meshgrid(g, g, indexing="ij")
    base = np.column_stack([bx.ravel(), by.ravel(), np.zeros(cell * cell)])
    base[:, :2] += rng.uniform(-JITTER, JITTER, (cell * cell, 2))
    z0 = 0.0
    if rough:
        pile = random_spheres(rng, BASE_PILE * cell * cell, length, 1.0, 1.0 + 3.0 * BASE_PILE)
        x = np.vstack([base, pile])
        frozen = np.arange(len(x)) < len(base)
        sim = simulation({"x": x, "v": np.zeros_like(x), "w": np.zeros_like(x),
                          "frozen": frozen, "length": length, "top": 40.0}, 0.0, dt=DECK_DT)
        sim.run(round(BASE_SETTLE / DECK_DT))  # the deck's step: the same base whatever --dt
        xs = sim.positions
        base = xs[frozen | (xs[:, 2] < BASE_CUT)]
        z0 = float(base[base[:, 2] > BASE_CUT - 1.0, 2].mean())
    return {"base": base, "cell": cell, "length": length, "z0": z0}


def initial_state(cell: int | dict, layers: int, seed: int = 4767, rough: bool = True) -> dict:
    """Frozen base and ``layers`` lattice layers of flowing spheres above it, at rest.

    ``cell``: the spheres along x and y (the base is built by
    :func:`base_state` with ``seed`` and ``rough``), or a :func:`base_state`
    already built.  The flowing spheres are on the deck's simple cubic
    lattice (spacing 1.05) above the base's highest sphere, with velocities
    uniform in +-0.01.
    """
    b = cell if isinstance(cell, dict) else base_state(cell, seed, rough)
    rng = np.random.default_rng([seed, layers])
    base, length = b["base"], b["length"]
    g = np.arange(b["cell"]) * SPACING
    top = float(base[:, 2].max())
    fx, fy, fz = np.meshgrid(g, g, top + SPACING * (1 + np.arange(layers)), indexing="ij")
    flow = np.column_stack([fx.ravel(), fy.ravel(), fz.ravel()])
    x = np.vstack([base, flow])
    v = np.zeros_like(x)
    frozen = np.arange(len(x)) < len(base)
    v[~frozen] = rng.uniform(-0.01, 0.01, (int((~frozen).sum()), 3))
    return {"x": x, "v": v, "w": np.zeros_like(x), "frozen": frozen, "z0": b["z0"],
            "length": length, "top": top + SPACING * (layers + 1) + 30.0}


def simulation(state: dict, theta: float, friction: float = MU,
               dt: float | None = None) -> grainsim.Simulation:
    """The chute at ``theta`` degrees from ``state``, time step ``dt`` (tau; default ``DT``)."""
    t = math.radians(theta)
    n = len(state["x"])
    return grainsim.Simulation.from_arrays(
        state["x"], np.full(n, 0.5), velocities=state["v"], angular_velocities=state["w"],
        box=((0.0, 0.0, -1.0), (state["length"], state["length"], state["top"])),
        periodic=("x", "y"), walls=(), material=material(friction), frozen=state["frozen"],
        model="hooke", grid="center", skin=SKIN, dt=DT if dt is None else dt,
        gravity=(math.sin(t), 0.0, -math.cos(t)), threads=1)


def slab_volumes(z: np.ndarray, r: float, edges: np.ndarray) -> np.ndarray:
    """Volume of spheres (centres ``z``, radius ``r``) in each slab between ``edges``."""
    lo = np.clip(edges[:-1][None, :] - z[:, None], -r, r)
    hi = np.clip(edges[1:][None, :] - z[:, None], -r, r)

    def prim(u):
        return r * r * u - u ** 3 / 3.0

    return math.pi * (prim(hi) - prim(lo)).sum(axis=0)


class Profiles:
    """Accumulates vx(z) and phi(z) over samples."""

    def __init__(self, length: float, zmax: float):
        self.vedges = np.arange(0.0, zmax + VBIN, VBIN)
        self.pedges = np.arange(-0.5, zmax + PBIN, PBIN)
        self.area = length * length
        self.vsum = np.zeros(len(self.vedges) - 1)
        self.count = np.zeros(len(self.vedges) - 1)
        self.vol = np.zeros(len(self.pedges) - 1)
        self.samples = 0

    def add(self, z: np.ndarray, vx: np.ndarray, z_all: np.ndarray) -> None:
        k = np.digitize(z, self.vedges) - 1
        ok = (k >= 0) & (k < len(self.count))
        np.add.at(self.vsum, k[ok], vx[ok])
        np.add.at(self.count, k[ok], 1.0)
        self.vol += slab_volumes(z_all, 0.5, self.pedges)
        self.samples += 1

    def merge(self, other: Profiles) -> Profiles:
        """These samples and ``other``'s (same bins), pooled: a new :class:`Profiles`."""
        pooled = copy.copy(self)
        for name in ("vsum", "count", "vol", "samples"):
            setattr(pooled, name, getattr(self, name) + getattr(other, name))
        return pooled

    def result(self) -> dict:
        with np.errstate(invalid="ignore", divide="ignore"):
            vx = self.vsum / self.count
        phi = self.vol / (self.samples * self.area * PBIN)
        return {"zv": 0.5 * (self.vedges[:-1] + self.vedges[1:]), "vx": vx,
                "per_sample": self.count / max(self.samples, 1),
                "zp": 0.5 * (self.pedges[:-1] + self.pedges[1:]), "phi": phi}


def snapshot(sim: grainsim.Simulation, state: dict) -> dict:
    """``sim``'s state as an :func:`initial_state` dict (centres wrapped into the cell)."""
    snap = {"x": sim.unwrapped_positions.copy(), "v": sim.velocities.copy(),
            "w": sim.angular_velocities.copy(), "frozen": state["frozen"],
            "z0": state.get("z0", 0.0), "length": state["length"], "top": state["top"]}
    snap["x"][:, :2] = np.mod(snap["x"][:, :2], state["length"])
    return snap


def run_flow(job: dict) -> dict:
    """One angle: ``time`` tau from ``state``; profiles over the last ``window`` tau.

    With ``legs`` > 1 (:func:`main` runs 4) the window is run as that many
    legs of equal length, each from the state the run was in when it began
    (a new simulation, empty shear history), and those states are returned
    in ``leg_states``: LAMMPS runs the same legs from them
    (:func:`run_lammps_window`), so the two codes start every leg alike.
    ``dt``: the time step (default ``DT``).
    """
    t0 = time.perf_counter()
    state = job["state"]
    dt = job.get("dt", DT)
    sim = simulation(state, job["theta"], dt=dt)
    frozen = state["frozen"]
    z0 = state.get("z0", 0.0)
    prof = Profiles(state["length"], state["top"] - 30.0 - z0)
    series, leg_states = [], []
    steps_sample = round(SAMPLE / dt)
    n_samples = round(job["time"] / SAMPLE)
    per_window = round(job["window"] / SAMPLE)
    start_avg = n_samples - per_window
    legs = job.get("legs", 1)
    leg_starts = {start_avg + k * per_window // legs for k in range(legs)} if legs > 1 else set()
    elapsed = 0.0                             # tau of the simulations before the current one
    for k in range(n_samples):
        if k in leg_starts:
            leg_states.append(snapshot(sim, state))
            elapsed += sim.time
            sim = simulation(leg_states[-1], job["theta"], dt=dt)
        sim.run(steps_sample)
        z, v = sim.positions[:, 2] - z0, sim.velocities[:, 0]
        series.append((elapsed + sim.time, float(v[~frozen].mean())))
        if k >= start_avg:
            prof.add(z[~frozen], v[~frozen], z)
    return {"theta": job["theta"], "series": np.array(series), **prof.result(), "profiles": prof,
            "seconds": time.perf_counter() - t0, "final": snapshot(sim, state),
            "leg_states": leg_states, "leg_time": job["window"] / legs}


# --------------------------------------------------------------------------- LAMMPS

def write_lammps_data(path: Path, state: dict) -> None:
    x, v, w, frozen = state["x"], state["v"], state["w"], state["frozen"]
    lines = ["grainsim chute state", "", f"{len(x)} atoms", "2 atom types", "",
             f"0.0 {state['length']!r} xlo xhi", f"0.0 {state['length']!r} ylo yhi",
             f"-1.0 {state['top']!r} zlo zhi", "", "Atoms # sphere", ""]
    for i in range(len(x)):
        lines.append(f"{i + 1} {2 if frozen[i] else 1} 1.0 {DENSITY!r} "
                     + " ".join(repr(float(c)) for c in x[i]))
    lines += ["", "Velocities", ""]
    for i in range(len(x)):
        vi = np.zeros(3) if frozen[i] else v[i]
        wi = np.zeros(3) if frozen[i] else w[i]
        lines.append(f"{i + 1} " + " ".join(repr(float(c)) for c in (*vi, *wi)))
    path.write_text("\n".join(lines) + "\n")


def lammps_deck(theta: float, steps: int, every: int, dt: float) -> str:
    return f"""units           lj
atom_style      sphere
boundary        p p fm
newton          off
comm_modify     vel yes
read_data       state.data
pair_style      gran/hooke/history {KN} NULL {GAMMA_N} NULL {MU} 0
pair_coeff      * *
neighbor        {SKIN} bin
neigh_modify    every 1 delay 0 check yes
timestep        {dt}
group           bottom type 2
group           active subtract all bottom
neigh_modify    exclude group bottom bottom
fix             1 all gravity 1.0 chute {theta}
fix             2 bottom freeze
fix             3 active nve/sphere
dump            d all custom {every} traj.dump id type z vx
dump_modify     d sort id format float %.10g
thermo          {every * 10}
run             {steps}
"""


def run_lammps_window(state: dict, theta: float, seconds: float, dt: float = DT) -> dict:
    """LAMMPS from ``state`` for ``seconds`` tau at time step ``dt``; grainsim's profiles."""
    t0 = time.perf_counter()
    every = round(SAMPLE / dt)
    steps = round(seconds / SAMPLE) * every
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_lammps_data(folder / "state.data", state)
        (folder / "in.deck").write_text(lammps_deck(theta, steps, every, dt))
        done = subprocess.run(["lmp", "-in", "in.deck", "-log", "log.lammps", "-screen", "none"],
                              cwd=folder, capture_output=True, text=True)
        if done.returncode != 0:
            log = (folder / "log.lammps").read_text() if (folder / "log.lammps").exists() else ""
            raise RuntimeError(f"LAMMPS failed: {done.stdout[-2000:]}{done.stderr[-2000:]}"
                               f"{log[-2000:]}")
        text = (folder / "traj.dump").read_text().split("ITEM: TIMESTEP")
    z0 = state.get("z0", 0.0)
    prof = Profiles(state["length"], state["top"] - 30.0 - z0)
    for block in text[1:]:
        lines = block.strip().splitlines()
        if int(lines[0]) == 0:
            continue                          # the initial state: grainsim samples after steps
        k = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS")) + 1
        rows = np.array([line.split() for line in lines[k:]], dtype=np.float64)
        flowing = rows[:, 1] == 1
        prof.add(rows[flowing, 2] - z0, rows[flowing, 3], rows[:, 2] - z0)
    return {**prof.result(), "profiles": prof, "seconds": time.perf_counter() - t0}


def pooled(legs: list[dict]) -> dict:
    """The profiles of several runs' samples pooled, and their seconds summed."""
    prof = legs[0]["profiles"]
    for leg in legs[1:]:
        prof = prof.merge(leg["profiles"])
    return {**prof.result(), "profiles": prof, "seconds": sum(leg["seconds"] for leg in legs)}


# --------------------------------------------------------------------------- analysis

def surface_height(res: dict) -> float:
    """Where phi falls to half its bulk value (linear interpolation), d above the base."""
    zp, phi = res["zp"], res["phi"]
    bulk = float(np.median(phi[(zp > 1.0) & (phi > 0.3)]))
    k = int(np.nonzero((zp > 1.0) & (phi < 0.5 * bulk))[0][0])
    z0, z1, p0, p1 = zp[k - 1], zp[k], phi[k - 1], phi[k]
    return float(z0 + (0.5 * bulk - p0) * (z1 - z0) / (p1 - p0))


def bagnold_fit(res: dict, h: float) -> dict:
    """Bagnold's profile fitted over the bulk; and the best exponent, for comparison.

    ``slip``, ``c``, ``r2``: ``v_s + c (h^1.5 - (h - z)^1.5)`` by least
    squares; ``exponent``: the ``a`` of ``v_s + c (h^a - (h - z)^a)`` that fits
    best (a grid of 0.01 over 0.5-3; 1.5 is Bagnold, 1 a linear profile);
    ``r2_linear``: the R^2 of a straight line over the same bins.
    """
    zv, vx = res["zv"], res["vx"]
    bulk = (zv >= 2.0) & (zv <= h - 2.0) & np.isfinite(vx)
    z, v = zv[bulk], vx[bulk]
    total = np.sum((v - v.mean()) ** 2)

    def fit(exponent):
        basis = np.column_stack([np.ones_like(z), h ** exponent - (h - z) ** exponent])
        coef, *_ = np.linalg.lstsq(basis, v, rcond=None)
        return coef, 1.0 - np.sum((v - basis @ coef) ** 2) / total

    coef, r2 = fit(1.5)
    exponents = np.arange(0.5, 3.0001, 0.01)
    best = exponents[int(np.argmax([fit(e)[1] for e in exponents]))]
    line = np.polyfit(z, v, 1)
    r2_linear = 1.0 - np.sum((v - np.polyval(line, z)) ** 2) / total
    return {"slip": float(coef[0]), "c": float(coef[1]), "r2": float(r2), "bins": int(bulk.sum()),
            "exponent": float(best), "r2_linear": float(r2_linear)}


def density_flatness(res: dict, h: float) -> dict:
    zp, phi = res["zp"], res["phi"]
    bulk = (zp >= 1.0) & (zp <= h - 2.0)
    mean = float(phi[bulk].mean())
    return {"phi": mean, "phi_dev": float(np.abs(phi[bulk] / mean - 1.0).max()),
            "bins": int(bulk.sum())}


def drift(res: dict, window: float) -> float:
    """Mean velocity over the last ``window`` tau against the ``window`` before it, minus 1.

    Whole windows, not halves of one: at 24-26 degrees the mean velocity of
    these small cells oscillates by a few per cent with a period of about 45
    tau even when steady, and a window of 40 tau averages over most of one.
    """
    t, v = res["series"].T
    last = t > t[-1] - window
    before = (t > t[-1] - 2.0 * window) & ~last
    return float(v[last].mean() / v[before].mean() - 1.0)


def scatter(res: dict, window: float, blocks: int = 4) -> float:
    """Fluctuation of the mean velocity: the spread of its means over parts of the window.

    The standard deviation of the block means over their mean (4 blocks of 10
    tau for a window of 40 tau): the noise against which ``drift`` is read
    (a flow of 1,100-1,600 spheres in a 10.5 d cell fluctuates by a few per
    cent from one 10 tau to the next even when steady).
    """
    t, v = res["series"].T
    means = np.array([part.mean() for part in np.array_split(v[t > t[-1] - window], blocks)])
    return float(means.std(ddof=1) / means.mean())


def profile_difference(a: dict, b: dict, h: float) -> dict:
    """Differences of two vx(z) over the bulk bins (2 <= z <= h - 2).

    ``worst``, ``mean``: largest and mean of ``|va / vb - 1|`` per bin;
    ``of_surface``: largest ``|va - vb|`` over the largest velocity.
    """
    ok = (a["zv"] >= 2.0) & (a["zv"] <= h - 2.0) & np.isfinite(a["vx"]) & np.isfinite(b["vx"])
    rel = np.abs(a["vx"][ok] / b["vx"][ok] - 1.0)
    return {"worst": float(rel.max()), "mean": float(rel.mean()), "bins": int(ok.sum()),
            "of_surface": float(np.abs(a["vx"][ok] - b["vx"][ok]).max()
                                / np.abs(b["vx"][ok]).max()),
            "mean_vx_grainsim": float(np.nansum(a["vx"] * a["per_sample"]) / a["per_sample"].sum()),
            "mean_vx_lammps": float(np.nansum(b["vx"] * b["per_sample"]) / b["per_sample"].sum())}


def analyse(res: dict, window: float) -> dict:
    h = surface_height(res)
    t, v = res["series"].T
    return {"theta": res["theta"], "h": h, "mean_vx": float(v[t > t[-1] - window].mean()),
            "drift": drift(res, window), "scatter": scatter(res, window),
            **bagnold_fit(res, h),
            **density_flatness(res, h), "seconds": res["seconds"]}


def per_angle(a: argparse.Namespace, name: str) -> dict:
    """``--layers`` or ``--time`` as a value per angle (one value: the same for all)."""
    values = getattr(a, name)
    if len(values) == 1:
        values = values * len(a.angles)
    if len(values) != len(a.angles):
        raise SystemExit(f"--{name}: one value, or one per angle ({len(a.angles)}); "
                         f"got {len(values)}")
    return dict(zip(a.angles, values))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cell", type=int, default=10, help="spheres along x and y")
    parser.add_argument("--dt", type=float, default=DT,
                        help="time step (tau); the deck's is 1e-4, a contact lasts 5e-3")
    parser.add_argument("--angles", type=float, nargs="+", default=[22.0, 24.0, 26.0])
    parser.add_argument("--layers", type=int, nargs="+", default=[20, 16, 11],
                        help="lattice layers of the pile: one per angle, or one for all")
    parser.add_argument("--time", type=float, nargs="+", default=[120.0, 200.0, 200.0],
                        help="tau run at each angle: one per angle, or one for all")
    parser.add_argument("--window", type=float, default=40.0, help="tau averaged")
    parser.add_argument("--legs", type=int, default=4,
                        help="legs of the window at the compare angle (LAMMPS runs each)")
    parser.add_argument("--compare-angle", type=float, default=24.0)
    parser.add_argument("--stop-angle", type=float, default=18.0)
    parser.add_argument("--stop-time", type=float, default=40.0)
    parser.add_argument("--base", choices=("rough", "grid"), default="rough",
                        help="rough: the grid with a frozen random layer on it; grid: the deck's")
    parser.add_argument("--no-lammps", action="store_true")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("validation/silbert_chute-out"))
    a = parser.parse_args()
    lammps = not a.no_lammps and shutil.which("lmp") is not None
    if not a.no_lammps and not lammps:
        print("lmp not found: the LAMMPS comparison is skipped", file=sys.stderr)
    layers, runs = (per_angle(a, name) for name in ("layers", "time"))
    if a.compare_angle not in a.angles:
        raise SystemExit(f"--compare-angle {a.compare_angle:g} is not one of --angles")
    short = [th for th in a.angles if runs[th] < 2.0 * a.window]
    if short:  # the drift compares the window with the one before it
        raise SystemExit(f"--time must be at least twice --window ({2.0 * a.window:g} tau); "
                         f"not at {', '.join(f'{th:g}' for th in short)} degrees")
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {}
    with ProcessPoolExecutor(a.workers) as pool:
        # built in a worker: the parent runs no simulation before the pool forks
        base = pool.submit(base_state, a.cell, rough=a.base == "rough").result()
        states = {n: initial_state(base, n) for n in set(layers.values())}
        print(f"{len(base['base'])} frozen base spheres ({a.base}, top at z0 = "
              f"{base['z0']:.2f}); cell {base['length']:.2f} d x {base['length']:.2f} d; "
              + ", ".join(f"{th:g} deg: {int((~states[layers[th]]['frozen']).sum())} flowing "
                          f"for {runs[th]:g} tau" for th in a.angles)
              + f"; {a.workers} workers", flush=True)
        # the compare angle's run first (LAMMPS continues it), then the one the stop
        # continues, then the rest, longest first
        first = sorted(a.angles, key=lambda th: (th != a.compare_angle, th != min(a.angles),
                                                 -runs[th] * len(states[layers[th]]["x"])))
        futures = {th: pool.submit(run_flow, {"state": states[layers[th]], "theta": th,
                                              "time": runs[th], "window": a.window,
                                              "dt": a.dt,
                                              "legs": a.legs if th == a.compare_angle else 1})
                   for th in first}
        results[min(a.angles)] = futures[min(a.angles)].result()
        stop = pool.submit(run_flow, {"state": results[min(a.angles)]["final"],
                                      "theta": a.stop_angle, "time": a.stop_time,
                                      "window": min(5.0, a.stop_time), "dt": a.dt})
        results[a.compare_angle] = futures[a.compare_angle].result()
        legs = [pool.submit(run_lammps_window, leg, a.compare_angle,
                            results[a.compare_angle]["leg_time"], a.dt)
                for leg in results[a.compare_angle]["leg_states"]] if lammps else []
        for th in first:
            results[th] = futures[th].result()
        comp = {"grainsim": results[a.compare_angle],
                "lammps": pooled([leg.result() for leg in legs]) if legs else None,
                "stop": stop.result()}
    rows = [analyse(results[th], a.window) for th in sorted(a.angles)]
    stop = comp["stop"]
    t_stop, v_stop = stop["series"].T
    stop_row = {"theta": a.stop_angle, "start_vx": float(results[min(a.angles)]["series"][-1, 1]),
                "final_vx": float(v_stop[-1]), "time": a.stop_time,
                "stopped": bool(abs(v_stop[-1]) < STOPPED),
                "rest_after": next((float(t) for t, v in zip(t_stop, v_stop)
                                    if abs(v) < STOPPED), None)}
    lines = ["| theta (deg) | run (tau) | h (d) | mean vx | drift (window / one before) | "
             "10-tau scatter | Bagnold R^2 | "
             "bins | slip | c | best exponent | linear R^2 | phi (bulk) | phi max dev | run (s) |",
             "|" + "---|" * 15]
    for r in rows:
        lines.append(f"| {r['theta']:g} | {runs[r['theta']]:g} | {r['h']:.2f} | "
                     f"{r['mean_vx']:.3f} | {r['drift']:+.2%} | {r['scatter']:.1%} | "
                     f"{r['r2']:.4f} | {r['bins']} | {r['slip']:.3f} | {r['c']:.4f} | "
                     f"{r['exponent']:.2f} | {r['r2_linear']:.4f} | "
                     f"{r['phi']:.3f} | {r['phi_dev']:.1%} | {r['seconds']:.0f} |")
    lines += ["", f"Stopping: the {min(a.angles):g}-degree flow (mean vx "
              f"{stop_row['start_vx']:.3f}) continued at {a.stop_angle:g} degrees for "
              f"{a.stop_time:g} tau: mean vx {stop_row['final_vx']:.2e} "
              + (f"(at rest, below {STOPPED:g}, after {stop_row['rest_after']:g} tau)."
                 if stop_row["stopped"] else "(still moving).")]
    cmp_row = None
    if comp["lammps"] is not None:
        h = surface_height(comp["grainsim"])
        cmp_row = profile_difference(comp["grainsim"], comp["lammps"], h)
        lines += ["", f"LAMMPS at {a.compare_angle:g} degrees, over the last {a.window:g} tau "
                  f"as {a.legs} legs of {a.window / a.legs:g} tau, each from the state grainsim "
                  f"began it in: mean vx {cmp_row['mean_vx_grainsim']:.4f} (grainsim), "
                  f"{cmp_row['mean_vx_lammps']:.4f} (LAMMPS); vx(z) over the "
                  f"{cmp_row['bins']} bulk bins (2 <= z <= h - 2 = {h - 2:.1f}) within "
                  f"{cmp_row['worst']:.2%} bin by bin (mean {cmp_row['mean']:.2%}), largest "
                  f"difference {cmp_row['of_surface']:.2%} of the largest velocity; LAMMPS "
                  f"took {comp['lammps']['seconds']:.0f} s for its legs."]
    lines += ["", f"Total {time.perf_counter() - t0:.0f} s."]
    table = "\n".join(lines)
    print(table)
    (a.out / "silbert_chute.md").write_text(table + "\n")
    with open(a.out / "silbert_chute.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    with open(a.out / "profiles.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["run", "theta", "z", "vx", "spheres_per_sample"])
        for th in sorted(a.angles):
            r = results[th]
            for z, v, n in zip(r["zv"], r["vx"], r["per_sample"]):
                if n > 0:
                    writer.writerow(["grainsim", th, f"{z:g}", f"{v:.6g}", f"{n:.2f}"])
        r = comp["lammps"]  # (grainsim's window there is its row above)
        for z, v, n in zip(r["zv"], r["vx"], r["per_sample"]) if r is not None else ():
            if n > 0:
                writer.writerow(["lammps-compare", a.compare_angle, f"{z:g}", f"{v:.6g}",
                                 f"{n:.2f}"])
    with open(a.out / "series.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["run", "theta", "time", "mean_vx"])
        for name, th, res in ([("grainsim", th, results[th]) for th in sorted(a.angles)]
                              + [("stop", a.stop_angle, comp["stop"])]):
            for t, v in res["series"]:
                writer.writerow([name, th, f"{t:g}", f"{v:.6g}"])
    plot(a, results, rows, comp)
    print(f"wrote {a.out}/silbert_chute.md, .csv, profiles.csv, series.csv, silbert_chute.png")


def plot(a, results, rows, comp) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2, ax3, ax4) = plt.subplots(1, 4, figsize=(16, 4.2))
    for r in rows:
        res = results[r["theta"]]
        ok = res["per_sample"] > 0
        line, = ax1.plot(res["vx"][ok], res["zv"][ok], "o", ms=3, label=f"{r['theta']:g} deg")
        z = np.linspace(0.0, r["h"], 100)
        ax1.plot(r["slip"] + r["c"] * (r["h"] ** 1.5 - (r["h"] - z) ** 1.5), z, "-",
                 color=line.get_color(), lw=1)
        ax2.plot(res["phi"], res["zp"], "o-", ms=3, color=line.get_color())
        t, v = res["series"].T
        ax3.plot(t, v, color=line.get_color())
    ax1.set_xlabel("vx (d / tau)")
    ax1.set_ylabel("z above the base (d)")
    ax1.set_title("velocity; lines: Bagnold fit")
    ax1.legend()
    ax2.set_xlabel("solid fraction")
    ax2.set_title("packing fraction")
    ax2.set_xlim(0.0, 0.7)
    stop = comp["stop"]
    t, v = stop["series"].T
    ax3.plot(t, v, "k--", label=f"{a.stop_angle:g} deg (from {min(a.angles):g})")
    ax3.set_xlabel("time (tau)")
    ax3.set_ylabel("mean vx (d / tau)")
    ax3.set_title("mean flow velocity")
    ax3.legend()
    if comp["lammps"] is not None:
        for name, style in (("grainsim", "o"), ("lammps", "x")):
            r = comp[name]
            ok = r["per_sample"] > 0
            ax4.plot(r["vx"][ok], r["zv"][ok], style, ms=4, label=name)
        ax4.legend()
    ax4.set_xlabel("vx (d / tau)")
    ax4.set_title(f"{a.compare_angle:g} deg, last {a.window:g} tau, {a.legs} legs")
    fig.tight_layout()
    fig.savefig(a.out / "silbert_chute.png", dpi=110)


if __name__ == "__main__":
    main()
