"""Rolling resistance: LIGGGHTS 3.8's ``rolling_friction epsd2`` and ``cdt`` models.

A rolling-resistance torque ``M_r`` acts on body i and ``-M_r`` on body j (or
only on the particle, for a wall), opposing their relative rotation.  Its
coefficient ``mu_r`` is :attr:`grainsim.Material.rolling_friction`, mixed per
type pair (:mod:`grainsim.physics.materials`).  ``w_r`` is the relative
angular velocity that LIGGGHTS uses:

- particle pair: ``w_r = w_i - w_j``;
- particle–wall: ``w_r = cr w_i / (r - delta)`` with ``cr = r - delta / 2``
  (``sidata.wr1..3`` of ``src/surface_model_default.h``: the wall's
  ``wr`` of the tangential kinematics, for the hooke model ``r w_i / (r -
  delta)``).

Both models drop the torsion part ``(w_r . en) en`` (LIGGGHTS'
``torsionTorque off``, its default); ``R*`` is the effective radius (``r`` for
a wall) and ``Fn`` the signed normal force with damping.

EPSD2 (``src/rolling_model_epsd2.h``, the default)
-------------------------------------------------
An elastic–perfectly-plastic spring with the rolling torque of the previous
step as history (3 more history components per contact)::

    w_t = w_r - (w_r . en) en
    k_r = kt R*^2                     (kt: the model's tangential stiffness now)
    M   = M_old + k_r dt w_t
    if |M| > mu_r R* |Fn|:  M *= mu_r R* |Fn| / |M|
    M_old = M                         (only when the step updates history)
    torque on i: -M,  on j: +M

The history is not rotated with the contact (as in LIGGGHTS) and is zeroed
when the surfaces part (``surfacesClose``).  No dashpot: "dashpot only for
the original epsd model".

CDT (``src/rolling_model_cdt.h``)
--------------------------------
Constant directional torque, no history::

    M = mu_r (kn delta) R* w_r / |w_r|      (0 when w_r = 0; kn delta: elastic force)
    M -= (M . en) en
    torque on i: -M,  on j: +M

With ``mu_r = 0`` for every type pair the simulation skips both models
entirely (see :func:`rolling_code`), so results are bit for bit those without
rolling resistance.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["ROLL_NONE", "ROLL_EPSD2", "ROLL_CDT", "ROLLING_MODELS", "ROLLING_HISTORY",
           "rolling_code", "rolling_torque"]

#: Rolling-model codes the kernels switch on.
ROLL_NONE = 0
ROLL_EPSD2 = 1
ROLL_CDT = 2
#: Names accepted by ``Simulation(rolling_model=...)`` and scene files.
ROLLING_MODELS = {"none": ROLL_NONE, "epsd2": ROLL_EPSD2, "cdt": ROLL_CDT}
#: History components per contact each rolling model adds after the tangential spring.
ROLLING_HISTORY = {ROLL_NONE: 0, ROLL_EPSD2: 3, ROLL_CDT: 0}


def rolling_code(name: str, rolling_friction: np.ndarray) -> int:
    """The kernel code for rolling model ``name`` with these ``mu_r`` tables.

    :data:`ROLL_NONE` when every ``mu_r`` is 0: then both models give exactly
    zero torque, and skipping them keeps results bit for bit those without
    rolling resistance (and the history three components shorter).

    Raises
    ------
    ValueError
        If ``name`` is not a key of :data:`ROLLING_MODELS`.

    Examples
    --------
    >>> rolling_code("epsd2", np.zeros((2, 1))) == ROLL_NONE
    True
    >>> rolling_code("epsd2", np.array([[0.1], [0.0]])) == ROLL_EPSD2
    True
    """
    if not isinstance(name, str) or name not in ROLLING_MODELS:
        raise ValueError(f"unknown rolling_model {name!r}; choose one of "
                         f"{sorted(ROLLING_MODELS)}")
    if not np.any(np.asarray(rolling_friction) > 0.0):
        return ROLL_NONE
    return ROLLING_MODELS[name]


@njit(cache=True, inline="always")
def rolling_torque(rolling, wr1, wr2, wr3, enx, eny, enz, fn, kn, kt, delta, reff, mur, dt,
                   update, m1, m2, m3):
    """Rolling-resistance torque of one contact and its new history.

    Parameters
    ----------
    rolling : int
        :data:`ROLL_EPSD2` or :data:`ROLL_CDT` (:data:`ROLL_NONE` returns zeros).
    wr1, wr2, wr3 : float
        Relative angular velocity ``w_r`` (rad/s), see the module docstring.
    enx, eny, enz : float
        Unit normal from j (or the wall) to i.
    fn : float
        Signed normal force (N), damping included.
    kn, kt : float
        The contact model's normal and tangential stiffness now (N/m).
    delta, reff : float
        Overlap and effective radius (m).
    mur : float
        Rolling friction coefficient of the type pair.
    dt : float
        Time step (s).
    update : bool
        Whether to store the new torque as history (False in the setup pass).
    m1, m2, m3 : float
        EPSD2 history: the torque of the previous step (N m); unused by CDT.

    Returns
    -------
    t1, t2, t3 : float
        ``M``: the torque on j (N m); the torque on i is ``-M``.
    m1, m2, m3 : float
        The new history (unchanged when not ``update``; zeros for CDT).
    """
    if rolling == ROLL_EPSD2:
        wdot = wr1 * enx + wr2 * eny + wr3 * enz
        wt1 = wr1 - enx * wdot
        wt2 = wr2 - eny * wdot
        wt3 = wr3 - enz * wdot
        kr = kt * reff * reff
        step = dt * kr
        t1 = m1 + wt1 * step
        t2 = m2 + wt2 * step
        t3 = m3 + wt3 * step
        mag = math.sqrt(t1 * t1 + t2 * t2 + t3 * t3)
        cap = abs(fn) * reff * mur
        if mag > cap:
            factor = cap / mag
            t1 *= factor
            t2 *= factor
            t3 *= factor
        if update:
            return t1, t2, t3, t1, t2, t3
        return t1, t2, t3, m1, m2, m3
    if rolling == ROLL_CDT:
        wmag = math.sqrt(wr1 * wr1 + wr2 * wr2 + wr3 * wr3)
        if wmag > 0.0:
            scale = mur * kn * delta * reff / wmag
            t1 = wr1 * scale
            t2 = wr2 * scale
            t3 = wr3 * scale
            tdot = t1 * enx + t2 * eny + t3 * enz
            return t1 - enx * tdot, t2 - eny * tdot, t3 - enz * tdot, 0.0, 0.0, 0.0
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
