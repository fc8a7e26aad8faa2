"""Field-oriented control: Clarke and Park transforms and the d/q current PI controllers.

Transforms are amplitude-invariant (a phase-current peak equals the dq vector length).
The current controllers follow a discrete internal-model design (:func:`current_pi_gains`):
the PI zero cancels the discretised stator pole, so with decoupling feed-forward the
closed loop is first order at the design bandwidth. The
voltage vector is limited to a circle (the hexagon's inscribed circle, ``U_dc/sqrt(3)``),
and the integrators are updated from the *realised* voltage, so saturation cannot wind
them up (motulator's anti-windup scheme).
"""

from __future__ import annotations

import math

from numba import njit

__all__ = [
    "clarke",
    "inverse_clarke",
    "park",
    "inverse_park",
    "limit_circle",
    "park_cs",
    "inverse_park_cs",
    "rotate_small",
    "current_controller_step",
    "current_pi_gains",
]

_SQRT3 = math.sqrt(3.0)


def current_pi_gains(R: float, L: float, bandwidth_hz: float, Ts: float) -> tuple[float, float]:
    """Discrete internal-model PI gains ``(k_p, k_i)`` for one axis.

    The PI zero cancels the exactly discretised stator pole ``a = exp(-R Ts / L)`` and the
    closed-loop pole is placed at ``exp(-2 pi f_bw Ts)``, the sampled first-order response
    of the design bandwidth. (The continuous formulas ``k_p = alpha L``, ``k_i = alpha R``
    give about 20 % more bandwidth at 20 kHz, because ``alpha Ts`` = 0.31 is not small.)
    """
    a = math.exp(-R * Ts / L)
    b = (1.0 - a) / R
    kp = (1.0 - math.exp(-2.0 * math.pi * bandwidth_hz * Ts)) / b
    ki = kp * (1.0 - a) / Ts
    return kp, ki


@njit(cache=True, error_model="numpy", fastmath=False)
def clarke(i_a, i_b, i_c):
    """abc -> alpha-beta (amplitude invariant)."""
    alpha = (2.0 * i_a - i_b - i_c) / 3.0
    beta = (i_b - i_c) / _SQRT3
    return alpha, beta


@njit(cache=True, error_model="numpy", fastmath=False)
def inverse_clarke(alpha, beta):
    """alpha-beta -> abc (amplitude invariant, zero sequence 0)."""
    a = alpha
    b = -0.5 * alpha + 0.5 * _SQRT3 * beta
    c = -0.5 * alpha - 0.5 * _SQRT3 * beta
    return a, b, c


@njit(cache=True, error_model="numpy", fastmath=False)
def park(alpha, beta, theta_e):
    """alpha-beta (stator) -> dq (rotor frame at electrical angle ``theta_e``)."""
    c = math.cos(theta_e)
    s = math.sin(theta_e)
    return c * alpha + s * beta, -s * alpha + c * beta


@njit(cache=True, error_model="numpy", fastmath=False)
def inverse_park(d, q, theta_e):
    """dq (rotor frame) -> alpha-beta (stator)."""
    c = math.cos(theta_e)
    s = math.sin(theta_e)
    return c * d - s * q, s * d + c * q


@njit(cache=True, error_model="numpy", fastmath=False)
def park_cs(alpha, beta, c, s):
    """Park transform with the angle given as its cosine and sine."""
    return c * alpha + s * beta, -s * alpha + c * beta


@njit(cache=True, error_model="numpy", fastmath=False)
def inverse_park_cs(d, q, c, s):
    """Inverse Park transform with the angle given as its cosine and sine."""
    return c * d - s * q, s * d + c * q


@njit(cache=True, error_model="numpy", fastmath=False)
def rotate_small(c, s, delta):
    """(cos, sin) of an angle advanced by a small ``delta`` (|delta| < 0.1 rad).

    Series to the 5th order: error below delta^6/720 (2e-11 at 0.05 rad); the kernel
    re-synchronises with exact cos/sin every outer-loop step, so errors cannot build up.
    """
    d2 = delta * delta
    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0))
    sd = delta * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)))
    return c * cd - s * sd, s * cd + c * sd


@njit(cache=True, error_model="numpy", fastmath=False)
def limit_circle(u_d, u_q, u_max):
    """Scale the voltage vector onto the circle of radius ``u_max``; flag saturation."""
    mag = math.sqrt(u_d * u_d + u_q * u_q)
    if mag > u_max:
        k = u_max / mag
        return u_d * k, u_q * k, True
    return u_d, u_q, False


@njit(cache=True, error_model="numpy", fastmath=False)
def current_controller_step(
    i_d,
    i_q,
    i_d_ref,
    i_q_ref,
    w_e,
    int_d,
    int_q,
    kp_d,
    ki_d,
    kp_q,
    ki_q,
    L_d,
    L_q,
    psi_f,
    u_max,
    Ts,
    decouple,
):
    """One sample of the d/q current PI controllers with anti-windup.

    Returns ``(u_d, u_q, int_d, int_q, saturated)``: the realised (limited) voltage
    reference for this sample and the updated integrator states.
    """
    e_d = i_d_ref - i_d
    e_q = i_q_ref - i_q
    ff_d = 0.0
    ff_q = 0.0
    if decouple:
        ff_d = -w_e * L_q * i_q
        ff_q = w_e * (L_d * i_d + psi_f)
    ud_ref = kp_d * e_d + int_d + ff_d
    uq_ref = kp_q * e_q + int_q + ff_q
    u_d, u_q, sat = limit_circle(ud_ref, uq_ref, u_max)
    # realised-output anti-windup: the integrator sees the error the *realised* voltage
    # corresponds to, e + (u_lim - u_ref)/k_p (tracking time constant = k_p/k_i)
    int_d = int_d + Ts * ki_d * (e_d + (u_d - ud_ref) / kp_d)
    int_q = int_q + Ts * ki_q * (e_q + (u_q - uq_ref) / kp_q)
    return u_d, u_q, int_d, int_q, sat
