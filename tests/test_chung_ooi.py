"""Chung & Ooi's benchmark tests 1, 2 and 5 against Hertz theory and rigid-body sliding.

The full validation (tests 1-5, LIGGGHTS included, tables and figure) is
``validation/chung_ooi.py``; this runs its impacts at a coarse time step and
asserts the analytic results within bounds derived from the step:

- Velocity Verlet is second order, so every error is ``C (dt / t_c)^2``.
  The largest *sampled* overlap and force also miss the peak by up to half a
  step: near the peak ``delta = delta_max - F_max (t - t_p)^2 / (2 m*)`` with
  ``F_max / (m* delta_max) = 5/4 (v / delta_max)^2 = 10.83 / t_c^2``, so the
  sampling alone costs up to ``10.83 / 8 = 1.35 (dt / t_c)^2`` of the overlap
  and ``3/2`` of that, ``2.03 (dt / t_c)^2``, of the force (``F ~ delta^1.5``).
  The bounds are those plus ``1.0 (dt / t_c)^2`` for the integration.
- The contact duration comes from zero crossings interpolated between steps,
  where the overlap is linear in time (the force vanishes as ``delta^1.5``), so
  only the integration error is left: ``1.0 (dt / t_c)^2``, and halving the step
  must divide it by at least 3 (second order).
- Elastic impacts give back the impact speed within ``(dt / t_c)^2``.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

spec = importlib.util.spec_from_file_location(
    "chung_ooi", Path(__file__).resolve().parent.parent / "validation" / "chung_ooi.py")
chung_ooi = importlib.util.module_from_spec(spec)
spec.loader.exec_module(chung_ooi)

STEPS = 200  # time steps per Hertz contact duration

CASES = {
    # test, material, radius (m), relative speed (m/s), against the wall
    "1-glass": (chung_ooi.TEST1["glass"], 0.010, 20.0, False),
    "1-limestone": (chung_ooi.TEST1["limestone"], 0.010, 20.0, False),
    "2-aluminium": (chung_ooi.TEST2["aluminium alloy"], 0.10, 0.2, True),
    "2-magnesium": (chung_ooi.TEST2["magnesium alloy"], 0.10, 0.2, True),
}


def impact(name: str, steps: int) -> dict:
    mat, radius, speed, wall = CASES[name]
    rigid = chung_ooi.dataclasses.replace(mat, youngs_modulus=chung_ooi.RIGID * mat.youngs_modulus)
    return chung_ooi.traced_impact(mat, radius, speed, wall=wall, steps_per_contact=steps,
                                   wall_material=rigid if wall else None)


def test_hertz_formulas_match_the_equation_of_motion():
    """The closed forms against m* delta'' = -4/3 E* sqrt(R*) delta^1.5, integrated."""
    from scipy.integrate import solve_ivp

    m, r, y, v = 0.0117, 0.005, 2.7e10, 20.0  # test 1 glass: m* = m/2, R* = R/2
    k = 4.0 / 3.0 * y * math.sqrt(r)

    def rhs(_, s):
        return [s[1], -k * max(s[0], 0.0) ** 1.5 / m]

    def separated(_, s):
        return s[0]

    separated.terminal, separated.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, v], events=separated, rtol=1e-12, atol=1e-18,
                    dense_output=True, max_step=1e-7)
    t_c = float(sol.t_events[0][-1])
    t = np.linspace(0.0, t_c, 20001)
    overlap = sol.sol(t)[0]
    ref = chung_ooi.hertz_impact(m, r, y, v)
    assert ref["duration"] == pytest.approx(t_c, rel=1e-8)
    assert ref["overlap"] == pytest.approx(overlap.max(), rel=1e-8)
    assert ref["force"] == pytest.approx(k * overlap.max() ** 1.5, rel=1e-8)
    assert chung_ooi.HERTZ_DURATION == pytest.approx(1.47164, abs=1e-5)


@pytest.mark.parametrize("name", sorted(CASES))
def test_normal_impact_matches_hertz(name):
    r = impact(name, STEPS)
    h2 = (1.0 / STEPS) ** 2  # (dt / t_c)^2
    ref = r["reference"]
    assert abs(r["overlap"] / ref["overlap"] - 1.0) <= (1.35 + 1.0) * h2
    assert abs(r["force"] / ref["force"] - 1.0) <= (2.03 + 1.0) * h2
    assert abs(r["duration"] / ref["duration"] - 1.0) <= 1.0 * h2
    assert abs(r["restitution"] - 1.0) <= h2


def test_contact_duration_converges_at_second_order():
    coarse, fine = impact("1-glass", STEPS), impact("1-glass", 2 * STEPS)
    err = [abs(r["duration"] / r["reference"]["duration"] - 1.0) for r in (coarse, fine)]
    assert err[0] > 0.0
    assert err[1] <= err[0] / 3.0, err


@pytest.mark.parametrize("name", sorted(chung_ooi.TEST5))
def test_sliding_impacts_match_rigid_body_theory(name):
    """Test 5 beyond vt / vn = 7/2 mu (1 + e): the impulse and the spin of gross sliding."""
    mat = chung_ooi.TEST5[name]
    radius, vn = 0.010, 5.0
    vt = np.array([15.0, 30.0, 70.0])
    v = np.stack([vt, np.zeros(3), np.full(3, -vn)], axis=1)
    gv, gw, _, _ = chung_ooi.plane_impacts(mat, radius, v, STEPS, liggghts=False)
    overlap = chung_ooi.hertz_impact(chung_ooi.sphere_mass(mat, radius), radius,
                                     chung_ooi.effective_modulus(mat, mat), vn)["overlap"]
    for k in range(3):
        e = gv[k, 2] / vn
        assert abs(e - 1.0) <= (1.0 / STEPS) ** 2
        vt_ref, w_ref = chung_ooi.sliding_limit(vt[k], vn, e, mat.friction, radius, overlap)
        # Sliding throughout: Ft = mu Fn at every step, so the impulses match to rounding.
        assert abs(gv[k, 0] - vt_ref) <= 1e-12 * vt[k]
        assert abs(gw[k, 1] * radius - w_ref * radius) <= (1.0 / STEPS) ** 2 * vn
