"""Permanent-magnet synchronous motor in the rotor (dq) frame.

Electrical equations (motor convention, rotor frame, electrical speed ``w_e``)::

    L_d di_d/dt = u_d - R i_d + w_e L_q i_q
    L_q di_q/dt = u_q - R i_q - w_e (L_d i_d + psi_f)
    T = 1.5 p (psi_f + (L_d - L_q) i_d) i_q

With the speed frozen over one current-loop period and the voltage held (zero-order hold),
the equations are linear with constant coefficients, so one step is solved exactly with a
2x2 matrix exponential in closed form (Cayley-Hamilton), not with an ODE solver. The ODE
right-hand side is kept for tests that check the step against ``scipy.integrate.solve_ivp``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "zoh_dq_step",
    "zoh_dq_step_e",
    "zoh_constants",
    "zoh_dq_step_fast",
    "zoh_dq_step_series",
    "zoh_series_valid",
    "electromagnetic_torque",
    "dq_rhs",
]


@njit(cache=True, error_model="numpy", fastmath=False)
def zoh_dq_step(i_d, i_q, u_d, u_q, w_e, R, L_d, L_q, psi_f, h):
    """Advance the dq currents by ``h`` seconds exactly (ZOH voltage, frozen speed).

    Parameters are SI: currents A, voltages V, ``w_e`` electrical rad/s, ``R`` ohm,
    inductances H, ``psi_f`` V s, ``h`` s. Returns ``(i_d, i_q)`` at ``t + h``.
    """
    e_sh = math.exp(-0.5 * R * (1.0 / L_d + 1.0 / L_q) * h)
    return zoh_dq_step_e(i_d, i_q, u_d, u_q, w_e, R, L_d, L_q, psi_f, h, e_sh)


@njit(cache=True, error_model="numpy", fastmath=False)
def zoh_dq_step_e(i_d, i_q, u_d, u_q, w_e, R, L_d, L_q, psi_f, h, e_sh):
    """:func:`zoh_dq_step` with ``exp(s h)`` given (it depends on R, L and h only)."""
    # x' = A x + b,  A = [[-R/Ld, w Lq/Ld], [-w Ld/Lq, -R/Lq]],  b = [u_d/Ld, (u_q - w psi)/Lq]
    a11 = -R / L_d
    a12 = w_e * L_q / L_d
    a21 = -w_e * L_d / L_q
    a22 = -R / L_q
    b1 = u_d / L_d
    b2 = (u_q - w_e * psi_f) / L_q
    s = 0.5 * (a11 + a22)
    det = a11 * a22 - a12 * a21
    disc = s * s - det
    # e^{Ah} = e^{sh} (c0 I + c1 (A - sI)), with (A - sI)^2 = disc I
    if disc < 0.0:
        q = math.sqrt(-disc)
        x = q * h
        if x < 0.3:
            # series (x^14/14! < 1e-18 at 0.3): one current-loop step is far below it
            x2 = x * x
            c0 = 1.0 - x2 / 2.0 * (
                1.0
                - x2 / 12.0 * (1.0 - x2 / 30.0 * (1.0 - x2 / 56.0 * (1.0 - x2 / 90.0 * (1.0 - x2 / 132.0))))
            )
            c1 = h * (
                1.0
                - x2
                / 6.0
                * (
                    1.0
                    - x2
                    / 20.0
                    * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (1.0 - x2 / 110.0 * (1.0 - x2 / 156.0))))
                )
            )
        else:
            c0 = math.cos(x)
            c1 = math.sin(x) / q
    elif disc > 0.0:
        q = math.sqrt(disc)
        c0 = math.cosh(q * h)
        c1 = math.sinh(q * h) / q
    else:
        c0 = 1.0
        c1 = h
    e = e_sh
    m11 = a11 - s
    m22 = a22 - s
    E11 = e * (c0 + c1 * m11)
    E12 = e * (c1 * a12)
    E21 = e * (c1 * a21)
    E22 = e * (c0 + c1 * m22)
    # forced part: A^-1 (E - I) b  (A is invertible: det = R^2/(Ld Lq) + w^2 > 0 for R > 0)
    g1 = (E11 - 1.0) * b1 + E12 * b2
    g2 = E21 * b1 + (E22 - 1.0) * b2
    inv = 1.0 / det
    f1 = inv * (a22 * g1 - a12 * g2)
    f2 = inv * (-a21 * g1 + a11 * g2)
    return E11 * i_d + E12 * i_q + f1, E21 * i_d + E22 * i_q + f2


#: layout of the constants :func:`zoh_dq_step_fast` takes (from :func:`zoh_constants`)
ZC_A11, ZC_A22, ZC_S, ZC_M11, ZC_M22, ZC_A11A22, ZC_S2, ZC_RQ, ZC_RD, ZC_INV_LD, ZC_INV_LQ = range(11)
ZC_PSI, ZC_H, ZC_H2, ZC_E = 11, 12, 13, 14
ZC_SIZE = 15


def zoh_constants(R: float, L_d: float, L_q: float, psi_f: float, h: float) -> np.ndarray:
    """The speed-independent parts of the ZOH step, computed once (layout ``ZC_*``)."""
    z = np.zeros(ZC_SIZE)
    a11 = -R / L_d
    a22 = -R / L_q
    s = 0.5 * (a11 + a22)
    z[ZC_A11], z[ZC_A22], z[ZC_S] = a11, a22, s
    z[ZC_M11], z[ZC_M22] = a11 - s, a22 - s
    z[ZC_A11A22], z[ZC_S2] = a11 * a22, s * s
    z[ZC_RQ], z[ZC_RD] = L_q / L_d, L_d / L_q
    z[ZC_INV_LD], z[ZC_INV_LQ] = 1.0 / L_d, 1.0 / L_q
    z[ZC_PSI], z[ZC_H], z[ZC_H2] = psi_f, h, h * h
    z[ZC_E] = math.exp(-0.5 * R * (1.0 / L_d + 1.0 / L_q) * h)
    return z


@njit(cache=True, error_model="numpy", inline="always", fastmath={"contract"})
def _zoh_setup(u_d, u_q, w_e, z):
    """The speed-dependent terms of the ZOH step: A's off-diagonal, b, det A, disc, y."""
    a12 = w_e * z[ZC_RQ]
    a21 = -w_e * z[ZC_RD]
    b1 = u_d * z[ZC_INV_LD]
    b2 = (u_q - w_e * z[ZC_PSI]) * z[ZC_INV_LQ]
    det = z[ZC_A11A22] - a12 * a21
    disc = z[ZC_S2] - det
    return a12, a21, b1, b2, det, disc, disc * z[ZC_H2]


@njit(cache=True, error_model="numpy", inline="always", fastmath={"contract"})
def _zoh_series_c(y, h):
    """cos(q h) and sin(q h)/q (or cosh, sinh/q) from their series in y = disc h^2."""
    c0 = 1.0 + y * (1.0 / 2.0) * (
        1.0
        + y
        * (1.0 / 12.0)
        * (
            1.0
            + y
            * (1.0 / 30.0)
            * (1.0 + y * (1.0 / 56.0) * (1.0 + y * (1.0 / 90.0) * (1.0 + y * (1.0 / 132.0))))
        )
    )
    c1 = h * (
        1.0
        + y
        * (1.0 / 6.0)
        * (
            1.0
            + y
            * (1.0 / 20.0)
            * (
                1.0
                + y
                * (1.0 / 42.0)
                * (1.0 + y * (1.0 / 72.0) * (1.0 + y * (1.0 / 110.0) * (1.0 + y * (1.0 / 156.0))))
            )
        )
    )
    return c0, c1


@njit(cache=True, error_model="numpy", inline="always", fastmath={"contract"})
def _zoh_apply(i_d, i_q, a12, a21, b1, b2, det, c0, c1, z):
    """E = exp(A h) from c0, c1 and the forced response A^-1 (E - I) b, applied to i."""
    a11 = z[ZC_A11]
    a22 = z[ZC_A22]
    e = z[ZC_E]
    E11 = e * (c0 + c1 * z[ZC_M11])
    E12 = e * (c1 * a12)
    E21 = e * (c1 * a21)
    E22 = e * (c0 + c1 * z[ZC_M22])
    g1 = (E11 - 1.0) * b1 + E12 * b2
    g2 = E21 * b1 + (E22 - 1.0) * b2
    inv = 1.0 / det
    f1 = inv * (a22 * g1 - a12 * g2)
    f2 = inv * (-a21 * g1 + a11 * g2)
    return E11 * i_d + E12 * i_q + f1, E21 * i_d + E22 * i_q + f2


@njit(cache=True, error_model="numpy", inline="always", fastmath={"contract"})
def zoh_dq_step_fast(i_d, i_q, u_d, u_q, w_e, z):
    """:func:`zoh_dq_step` with the speed-independent constants ``z`` precomputed
    (:func:`zoh_constants`), one division and no transcendental function per step.

    Same closed form. ``cos``/``sin`` (or ``cosh``/``sinh``) of ``q h`` come from their
    series in ``y = disc h^2`` whenever ``|y| < 0.09`` (truncation below 1e-18, i.e. exact
    in double precision; one current-loop step at any reachable speed is far below it),
    for either sign of the discriminant (so unequal inductances at low speed need no
    ``cosh``). Agrees with :func:`zoh_dq_step` to rounding (tested to 1e-12 relative).
    """
    a12, a21, b1, b2, det, disc, y = _zoh_setup(u_d, u_q, w_e, z)
    h = z[ZC_H]
    if abs(y) < 0.09:
        c0, c1 = _zoh_series_c(y, h)
    elif disc < 0.0:
        q = math.sqrt(-disc)
        c0 = math.cos(q * h)
        c1 = math.sin(q * h) / q
    else:
        q = math.sqrt(disc)
        c0 = math.cosh(q * h)
        c1 = math.sinh(q * h) / q
    return _zoh_apply(i_d, i_q, a12, a21, b1, b2, det, c0, c1, z)


@njit(cache=True, error_model="numpy", inline="always", fastmath={"contract"})
def zoh_dq_step_series(i_d, i_q, u_d, u_q, w_e, z):
    """:func:`zoh_dq_step_fast` on its series branch only (valid while ``|y| < 0.09``,
    :func:`zoh_series_valid`): branch-free, so loops over many motors vectorise."""
    a12, a21, b1, b2, det, _, y = _zoh_setup(u_d, u_q, w_e, z)
    c0, c1 = _zoh_series_c(y, z[ZC_H])
    return _zoh_apply(i_d, i_q, a12, a21, b1, b2, det, c0, c1, z)


@njit(cache=True, error_model="numpy", inline="always", fastmath={"contract"})
def zoh_series_valid(w_e, z):
    """Whether the ZOH step at electrical speed ``w_e`` is on its series branch."""
    return abs(_zoh_setup(0.0, 0.0, w_e, z)[6]) < 0.09


@njit(cache=True, error_model="numpy", fastmath=False)
def electromagnetic_torque(i_d, i_q, pole_pairs, psi_f, L_d, L_q):
    """Motor torque T = 1.5 p (psi_f + (L_d - L_q) i_d) i_q, N m."""
    return 1.5 * pole_pairs * (psi_f + (L_d - L_q) * i_d) * i_q


def dq_rhs(
    t: float,
    x: np.ndarray,
    u_d: float,
    u_q: float,
    w_e: float,
    R: float,
    L_d: float,
    L_q: float,
    psi_f: float,
) -> np.ndarray:
    """Right-hand side of the dq equations, for reference solutions with solve_ivp."""
    i_d, i_q = x
    return np.array(
        [
            (u_d - R * i_d + w_e * L_q * i_q) / L_d,
            (u_q - R * i_q - w_e * (L_d * i_d + psi_f)) / L_q,
        ]
    )
