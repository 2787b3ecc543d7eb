"""Janssen's silo (``validation/janssen.py``), reduced: a short column in a narrow square silo.

The validation settles a column of 32 d in a silo of 8 d; here one of about
12 d in 5 d, settled for 6 tau and averaged over 2 more, on the static box
floor and on a sinking floor mesh.  Checked: the walls and the floor carry the weight within 1 %
(static), the vertical stress (``sim.stress`` in slices) grows with depth
more slowly than the hydrostatic head, the sinking floor mobilises the wall
friction (the side walls carry more, the fitted Janssen length is shorter)
and the fitted ``K`` then lies in 0.15-1 (the validation's is 0.3-ish; Landry
et al. 2003 give 0.3-1).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

spec = importlib.util.spec_from_file_location(
    "janssen", Path(__file__).resolve().parent.parent / "validation" / "janssen.py")
janssen = importlib.util.module_from_spec(spec)
spec.loader.exec_module(janssen)


def case(floor_speed):
    return janssen.run_case({"side": 5.0, "height": 12.0, "wall_friction": 0.5, "settle": 6.0,
                             "samples": 5, "every": 0.5, "floor_speed": floor_speed})


def test_column_on_static_and_sinking_floor():
    static, sinking = case(0.0), case(0.01)
    assert abs(static["balance"]) < 0.01
    assert abs(sinking["balance"]) < 0.03                 # sliding: inertia in the snapshots
    for res in (static, sinking):
        # the fitted slices (>= 2 d deep, >= 4 d above the floor, whose mesh contacts
        # sim.stress does not count)
        depth, szz = res["depth"][res["fit"]], res["sigma_zz"][res["fit"]]
        order = np.argsort(depth)
        assert np.all(np.diff(szz[order]) > 0)              # grows with depth
        assert szz[order][-1] < 0.9 * res["rho_b"] * depth.max()  # below the hydrostatic head
        assert res["r2"] > 0.95
        assert 0.5 < res["ratio"] < 1.0
    assert sinking["side_walls"] > 2.0 * static["side_walls"]
    assert sinking["lambda"] < 0.5 * static["lambda"]
    assert 0.15 < sinking["K"] < 1.0
