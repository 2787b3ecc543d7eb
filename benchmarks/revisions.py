"""grainsim at two revisions, interleaved: ns per particle-step of the settle bed and a chute.

    python benchmarks/revisions.py BASE [--rounds 5] [--steps 400] [--threads 1]

``BASE`` is a git revision (a worktree of it is made under ``$TMPDIR``); it is
compared with the working tree.  Each round runs, as separate processes and
alternating which goes first, both trees on two scenes:

- ``settle``: the settle scene of ``benchmarks/simulate.py`` (Hertz–Mindlin,
  ``grainsim.scenes.settle``, 20,000 spheres, dt 1e-5 s, skin 0.5 mm), first
  settled 3,000 steps, then ``--steps`` steps timed;
- ``chute``: a periodic x/y chute (a frozen rough base, gravity tilted 26
  degrees, ``model="hooke"``, 28 x 28 columns of 8 layers), ``--steps`` steps timed after 500.

Kernels are compiled (and cached) by a warm-up run of each tree first.  Printed:
per tree and scene, the minimum and median over rounds of ns per particle-step,
and the ratio new / base of each (below 1: the working tree is faster).  Machines
here drift by tens of percent: compare within one run, and read the minimum.
Not part of the test suite.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time
import numpy as np
import grainsim
scene, steps, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
if scene == "settle":
    sim = grainsim.scenes.settle(20000, dt=1e-5, skin=0.5e-3, threads=threads)
    sim.run(3000)
else:
    rng = np.random.default_rng(7)
    d = 2e-3
    n_side, layers = 28, 8
    length = n_side * d
    base = np.stack(np.meshgrid(np.arange(n_side), np.arange(n_side), indexing="ij"),
                    -1).reshape(-1, 2) * d + 0.5 * d
    base = np.column_stack([base, np.full(len(base), 0.5 * d)])
    grid = np.stack(np.meshgrid(np.arange(n_side), np.arange(n_side), np.arange(layers),
                                indexing="ij"), -1).reshape(-1, 3)
    free = 0.5 * d + grid * np.array([d, d, 1.05 * d])
    free[:, 2] += 1.3 * d
    free += rng.uniform(-0.02 * d, 0.02 * d, free.shape)
    free[:, :2] %= length
    x = np.vstack([base, free])
    r = np.concatenate([np.full(len(base), 0.5 * d), rng.uniform(0.45 * d, 0.5 * d, len(free))])
    frozen = np.zeros(len(x), np.bool_)
    frozen[:len(base)] = True
    material = grainsim.Material(density=2500.0, youngs_modulus=5e6, poisson_ratio=0.3,
                                 restitution=0.5, friction=0.5, normal_stiffness=2e3,
                                 normal_damping=2.0)
    a = np.radians(26.0)
    sim = grainsim.Simulation.from_arrays(
        x, r, box=((0, 0, 0), (length, length, 0.06)), walls=("z-",), periodic=("x", "y"),
        frozen=frozen, material=material, model="hooke", rolling_model="none",
        gravity=(9.81 * np.sin(a), 0.0, -9.81 * np.cos(a)), dt=2e-6, skin=0.2e-3,
        threads=threads)
    sim.run(500)
t0 = time.perf_counter()
sim.run(steps)
seconds = time.perf_counter() - t0
print(json.dumps({"ns": seconds / (steps * sim.n) * 1e9, "n": sim.n}))
"""


def run(tree: Path, scene: str, steps: int, threads: int) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", CHILD, scene, str(steps), str(threads)],
                         env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])["ns"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="grainsim-base-"))
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tmp / "base"),
                    args.base], check=True, capture_output=True)
    trees = {"base": tmp / "base", "new": ROOT}
    scenes = ("settle", "chute")
    try:
        for tree in trees.values():  # compile and cache both trees' kernels
            for scene in scenes:
                run(tree, scene, 10, args.threads)
        times = {(t, s): [] for t in trees for s in scenes}
        for k in range(args.rounds):
            order = list(trees) if k % 2 == 0 else list(reversed(trees))
            for scene in scenes:
                for name in order:
                    times[name, scene].append(run(trees[name], scene, args.steps,
                                                  args.threads))
            print(f"round {k + 1}: " + ", ".join(f"{t}/{s} {times[t, s][-1]:.0f}"
                                                 for t in trees for s in scenes), flush=True)
        print(f"\nns per particle-step, {args.threads} thread(s), {args.rounds} rounds "
              f"(base = {args.base})")
        print(f"{'scene':8s} {'base min':>9s} {'new min':>9s} {'ratio':>6s} "
              f"{'base med':>9s} {'new med':>9s} {'ratio':>6s}")
        for scene in scenes:
            b, n = times["base", scene], times["new", scene]
            print(f"{scene:8s} {min(b):9.1f} {min(n):9.1f} {min(n) / min(b):6.3f} "
                  f"{statistics.median(b):9.1f} {statistics.median(n):9.1f} "
                  f"{statistics.median(n) / statistics.median(b):6.3f}")
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                        str(tmp / "base")], capture_output=True)


if __name__ == "__main__":
    main()
