"""Lever and drive-train mechanics at the hinge, and the hinge load cell.

The load cell sits between the lever and the drive (paper: "the force applied on the
collective axis is measured at the hinge of the axis itself"), so it reads the torque the
lever exerts on the drive::

    T_cell = T_hand + T_gravity - J_lever * alpha_lever

i.e. hand force plus the lever's gravity minus the lever's own inertia, referred to the
hinge. The rotor's inertia (through the gear, ``N^2 J_rotor``), the drive's friction and the
mechanical end stops are on the drive side of the cell and are not sensed.

Two variants: a rigid gear (one degree of freedom, the default) and a gear with backlash
(two masses coupled by a stiff dead-zone spring), for fault studies and the freeplay test.
Viscous and Coulomb friction are integrated implicitly (set-valued friction, exact stiction).
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["rigid_step", "backlash_step", "end_stop_torque"]


@njit(cache=True, error_model="numpy", fastmath=False)
def end_stop_torque(theta, omega, theta_stop, k_stop, c_stop):
    """Torque the mechanical stops exert (one-sided spring-damper, never pulls)."""
    if theta > theta_stop:
        t = -(k_stop * (theta - theta_stop) + c_stop * omega)
        return t if t < 0.0 else 0.0
    if theta < -theta_stop:
        t = -(k_stop * (theta + theta_stop) + c_stop * omega)
        return t if t > 0.0 else 0.0
    return 0.0


@njit(cache=True, error_model="numpy", fastmath=False)
def _implicit_friction(omega, dt_over_J, T_other, c_visc, T_coulomb):
    a0 = omega + dt_over_J * T_other
    fr = dt_over_J * T_coulomb
    if abs(a0) <= fr:
        return 0.0
    return (a0 - math.copysign(fr, a0)) / (1.0 + dt_over_J * c_visc)


@njit(cache=True, error_model="numpy", fastmath=False)
def rigid_step(
    theta,
    omega,
    T_drive,
    T_hand,
    T_grav,
    J_total,
    J_lever,
    c_visc,
    T_coulomb,
    theta_stop,
    k_stop,
    c_stop,
    dt,
):
    """Rigid gear: advance the hinge by ``dt``. Returns ``(theta, omega, alpha, T_cell)``.

    ``T_drive`` is the motor torque referred to the hinge (gear ratio times motor torque).
    """
    T_other = T_drive + T_hand + T_grav + end_stop_torque(theta, omega, theta_stop, k_stop, c_stop)
    omega1 = _implicit_friction(omega, dt / J_total, T_other, c_visc, T_coulomb)
    alpha = (omega1 - omega) / dt
    theta1 = theta + dt * omega1
    return theta1, omega1, alpha, T_hand + T_grav - J_lever * alpha


@njit(cache=True, error_model="numpy", fastmath=False)
def backlash_step(
    theta_l,
    omega_l,
    theta_d,
    omega_d,
    T_drive,
    T_hand,
    T_grav,
    J_drive,
    J_lever,
    c_visc,
    T_coulomb,
    c_lever,
    T_lever,
    k_gear,
    c_gear,
    half_backlash,
    theta_stop,
    k_stop,
    c_stop,
    dt,
):
    """Gear with backlash: lever (l) and drive (d) sides coupled by a dead-zone spring.

    ``c_visc``/``T_coulomb`` act on the drive side, ``c_lever``/``T_lever`` on the lever's
    hinge bearing (without them a lever inside the gap would rattle for ever).
    Returns ``(theta_l, omega_l, theta_d, omega_d, alpha_l, T_cell)``.
    """
    delta = theta_d - theta_l
    T_gear = 0.0  # torque of the gear on the lever
    if delta > half_backlash:
        T_gear = k_gear * (delta - half_backlash) + c_gear * (omega_d - omega_l)
        if T_gear < 0.0:
            T_gear = 0.0
    elif delta < -half_backlash:
        T_gear = k_gear * (delta + half_backlash) + c_gear * (omega_d - omega_l)
        if T_gear > 0.0:
            T_gear = 0.0
    omega_l1 = _implicit_friction(omega_l, dt / J_lever, T_hand + T_grav + T_gear, c_lever, T_lever)
    T_d = T_drive - T_gear + end_stop_torque(theta_d, omega_d, theta_stop, k_stop, c_stop)
    omega_d1 = _implicit_friction(omega_d, dt / J_drive, T_d, c_visc, T_coulomb)
    alpha_l = (omega_l1 - omega_l) / dt
    return (
        theta_l + dt * omega_l1,
        omega_l1,
        theta_d + dt * omega_d1,
        omega_d1,
        alpha_l,
        -T_gear,
    )
