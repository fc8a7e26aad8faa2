"""The CLS outer loop: a model follower (paper, section "Analysis and simulation of the
experimental system", Figure 2).

The measured hinge force (referred to the FRP) plus the commanded force offset, minus the
reference force feel, accelerates a reference mass; its integration gives the reference
velocity and position that the inner loop makes the lever follow::

    m_ref a = F_meas + F_offset - F_feel(x, v)
    F_feel  = s BP spring(x - anchor) + c v + F_d sign(v) + F_stop(x, v)

``s`` is the force-profile scale factor (0..1), ``BP`` the move-back enable. The spring has
a detent (a linear rise to the preload within the detent half-width) and then the profile
gradient. Damping and Coulomb friction are integrated implicitly: the velocity update is
solved for the friction force in its set-valued form, so the reference sticks exactly
(no chatter) whenever the other forces stay within the friction level.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["spring_force", "stop_force", "model_follower_step"]


@njit(cache=True, error_model="numpy", fastmath=False)
def spring_force(d, preload, gradient, w):
    """Spring force of the profile at displacement ``d`` from the anchor (N; d in m)."""
    ad = abs(d)
    if ad <= w:
        return preload * d / w
    f = preload + gradient * (ad - w)
    return f if d > 0.0 else -f


@njit(cache=True, error_model="numpy", fastmath=False)
def stop_force(x, v, half_travel, k_stop, c_stop):
    """One-sided spring-damper beyond the travel limits; never pulls (no energy gain)."""
    if x > half_travel:
        f = k_stop * (x - half_travel) + c_stop * v
        return f if f > 0.0 else 0.0
    if x < -half_travel:
        f = k_stop * (x + half_travel) + c_stop * v
        return f if f < 0.0 else 0.0
    return 0.0


@njit(cache=True, error_model="numpy", fastmath=False)
def model_follower_step(
    x,
    v,
    F_in,
    spring_gain,
    anchor,
    c,
    F_d,
    m,
    preload,
    gradient,
    w,
    half_travel,
    k_stop,
    c_stop,
    dt,
):
    """Advance the reference mass by ``dt``. Returns ``(x, v, a)``.

    ``F_in`` is the measured force at the FRP plus the force offset (N); ``spring_gain`` is
    the profile scale factor times BP (0..1); ``c`` damping (N s/m); ``F_d`` dynamic
    friction (N); ``m`` reference mass (kg).
    """
    F_other = F_in - spring_gain * spring_force(x - anchor, preload, gradient, w)
    F_other -= stop_force(x, v, half_travel, k_stop, c_stop)
    # implicit damping and set-valued Coulomb friction:
    # v1 (1 + dt c/m) = v + dt/m (F_other - F_d sgn(v1))
    a0 = v + dt / m * F_other
    fr = dt / m * F_d
    if abs(a0) <= fr:
        v1 = 0.0
    else:
        v1 = (a0 - math.copysign(fr, a0)) / (1.0 + dt * c / m)
    x1 = x + dt * v1
    return x1, v1, (v1 - v) / dt
