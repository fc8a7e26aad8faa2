"""The host's control period as compiled pieces, shared by every path.

A control period is: ``host_pre`` (drive model -> the CLS commands, in hinge units through
the gearing) -> the backend exchange -> ``host_post`` (gearing back to the FRP, the
reference-force filter, the signal vector) -> the aircraft. The Python host
(:class:`cls_env.host.ClsHost`) calls ``host_pre``/``host_post`` around any backend's
``exchange`` (the UDP client, say); :func:`fused_agent_step` calls the same functions around
the emulator's kernel, for many periods in one compiled call. Because both paths run the
same compiled code on the same numbers, they give the same trajectories (tested), and the
emulator path pays no Python overhead per control period.
"""

from __future__ import annotations

import math

from hardware.emulator import S as ES
from hardware.emulator import command_vector, emulator_period
from hardware.layout import layout as _layout
from hardware.model_follower import spring_force
from hardware.noalloc import njit_noalloc

from .aircraft import S_H, S_W, heave_step
from .drive_model import D, drive_step
from .gearing import lut

__all__ = [
    "SIG",
    "CMD",
    "HC",
    "host_pre",
    "host_post",
    "emulator_host_period",
    "fused_agent_step",
    "host_period_pre",
    "hand_force",
    "aircraft_period",
    "reference_update",
]


#: the signal vector (one per control period); names are the env's ``info`` keys
SIG = _layout(
    "SIG",
    "time_s",
    "position_frp_m",
    "velocity_frp_mps",
    "velocity_measured_frp_mps",
    "acceleration_frp_mps2",
    "accelerometer_frp_mps2",
    "force_frp_N",
    "force_frp_filtered_N",
    "grip_force_applied_N",
    "trim_position_frp_m",
    "reference_force_N",
    "reference_force_band_N",
    "force_offset_N",
    "scale_percent",
    "move_back",
    "out_of_detent",
    "ftr_active",
    "ptr_active",
    "spring_released",
    "trim_frozen",
    "initialised",
    "collective_position_m",
    "collective_to_aircraft",
    "measurement_fresh",
    "aircraft_height_m",
    "aircraft_climb_rate_mps",
)
#: the commands of one period, in the backend's units (hardware.backend.Commands fields)
CMD = _layout("CMD", "FRICTION", "NUM", "DEN", "SCALE", "OFFSET_NM", "TRIM_RAD", "BP")
#: host constants: friction setting, damping num/den, half travel, starting trim, feel
#: (preload, gradient, detent, damping, friction, mass), reference rest speed,
#: emulator command conversion (FRP radius, friction N per unit, damping base N s/m)
HC = _layout(
    "HC",
    "FRICTION",
    "NUM",
    "DEN",
    "HALF",
    "START_TRIM",
    "PRELOAD",
    "GRADIENT",
    "DETENT",
    "DAMPING",
    "FRICTION_N",
    "MASS",
    "REST",
    "R_FRP",
    "F_PER_UNIT",
    "DAMP_BASE",
)
_SIG, _CMD, _HC, _D = SIG, CMD, HC, D


@njit_noalloc(cache=True)
def host_pre(
    d, dp, gx, gy, hc, g_hinge, g_frp, g_torque, g_force, ftr, ptr, tb_up, tb_down, hinge_angle, cmd
):
    """Drive model on the last measured position; writes this period's commands to ``cmd``."""
    x = lut(hinge_angle, g_hinge, g_frp)
    drive_step(d, dp, gx, gy, ftr, ptr, tb_up, tb_down, x)
    cmd[_CMD.FRICTION] = hc[_HC.FRICTION]
    cmd[_CMD.NUM] = hc[_HC.NUM]
    cmd[_CMD.DEN] = hc[_HC.DEN]
    cmd[_CMD.SCALE] = d[_D.SCALE]
    off = d[_D.OFFSET_N]
    cmd[_CMD.OFFSET_NM] = lut(off, g_force, g_torque) if off != 0.0 else 0.0
    cmd[_CMD.TRIM_RAD] = lut(d[_D.TRIM], g_frp, g_hinge)
    cmd[_CMD.BP] = 1.0 if d[_D.BP] > 0.0 else 0.0


@njit_noalloc(cache=True)
def reference_update(y, aux, rp, hc, x, v_meas, force, trim, gain, offset, dt):
    """The reference-force filter (``cls_env.reference_force``), in place on ``y`` (7 x 2).

    ``aux = [primed, x_prev]``; ``rp`` the filter's ZOH coefficients. Returns
    ``(reference, band, filtered_force, v, a)``.
    """
    v_raw = v_meas if math.isfinite(v_meas) else (x - aux[1]) / dt
    aux[1] = x
    d = x - trim
    w = hc[_HC.DETENT]
    preload = hc[_HC.PRELOAD]
    if gain > 0.0 and abs(d) <= w:
        sc = 0.0
        sb = gain * preload
    else:
        sc = gain * spring_force(d, preload, hc[_HC.GRADIENT], w)  # the CLS's own spring law
        sb = 0.0
    fr = hc[_HC.FRICTION_N]
    if abs(v_raw) < hc[_HC.REST]:
        fc = 0.0
        fb = fr
    else:
        fc = math.copysign(fr, v_raw)
        fb = 0.0
    u0, u1, u2, u3, u4, u5, u6 = force, sc, sb, fc, fb, v_raw, offset
    if aux[0] == 0.0:  # start in steady state: no filter transient at reset
        y[0, 0], y[1, 0], y[2, 0], y[3, 0], y[4, 0], y[5, 0], y[6, 0] = u0, u1, u2, u3, u4, u5, u6
        for ch in range(7):
            y[ch, 1] = 0.0
        aux[0] = 1.0
    p00, p01, p10, p11, g0, g1 = rp[0], rp[1], rp[2], rp[3], rp[4], rp[5]
    for ch in range(7):
        u = u0
        if ch == 1:
            u = u1
        elif ch == 2:
            u = u2
        elif ch == 3:
            u = u3
        elif ch == 4:
            u = u4
        elif ch == 5:
            u = u5
        elif ch == 6:
            u = u6
        y0 = y[ch, 0]
        y1 = y[ch, 1]
        y[ch, 0] = p00 * y0 + p01 * y1 + g0 * u
        y[ch, 1] = p10 * y0 + p11 * y1 + g1 * u
    v = y[5, 0]
    a = y[5, 1]
    ref = y[1, 0] + hc[_HC.DAMPING] * v + y[3, 0] + hc[_HC.MASS] * a - y[6, 0]
    band = max(y[2, 0], 0.0) + max(y[4, 0], 0.0)
    return ref, band, y[0, 0], v, a


@njit_noalloc(cache=True)
def host_post(
    d, hc, g_hinge, g_frp, g_torque, g_force, ry, raux, rp, dt,
    hinge_angle, hinge_torque, hinge_rate, accel, injected, fresh, hand_N, sig,
):  # fmt: skip
    """Gearing back to the FRP, reference force, and the signal vector ``sig``.

    ``accel`` is the FRP accelerometer's reading (NaN where the backend has none)."""
    x1 = lut(hinge_angle, g_hinge, g_frp)
    if math.isfinite(hinge_rate):
        h = 1e-5
        slope = (lut(hinge_angle + h, g_hinge, g_frp) - lut(hinge_angle - h, g_hinge, g_frp)) / (2.0 * h)
        v_meas = slope * hinge_rate
    else:
        v_meas = math.nan
    f = lut(hinge_torque + injected, g_torque, g_force)
    gain = d[_D.SCALE] / 100.0 * d[_D.BP]
    # the unfiltered velocity the reference filter takes (reference_update's rule)
    v_raw = v_meas if math.isfinite(v_meas) else (x1 - raux[1]) / dt
    ref, band, f_filt, v, a = reference_update(
        ry, raux, rp, hc, x1, v_meas, f, d[_D.TRIM], gain, d[_D.OFFSET_N], dt
    )
    half = hc[_HC.HALF]
    coll = d[_D.COLLECTIVE_M] if d[_D.K] > 0 else hc[_HC.START_TRIM]
    frac = (coll + half) / (2.0 * half)
    sig[_SIG.time_s] = d[_D.T]
    sig[_SIG.position_frp_m] = x1
    sig[_SIG.velocity_frp_mps] = v
    sig[_SIG.velocity_measured_frp_mps] = v_raw
    sig[_SIG.acceleration_frp_mps2] = a
    sig[_SIG.accelerometer_frp_mps2] = accel
    sig[_SIG.force_frp_N] = f
    sig[_SIG.force_frp_filtered_N] = f_filt
    sig[_SIG.grip_force_applied_N] = hand_N
    sig[_SIG.trim_position_frp_m] = d[_D.TRIM] if d[_D.K] > 0 else x1
    sig[_SIG.reference_force_N] = ref
    sig[_SIG.reference_force_band_N] = band
    sig[_SIG.force_offset_N] = d[_D.OFFSET_N]
    sig[_SIG.scale_percent] = d[_D.SCALE]
    sig[_SIG.move_back] = d[_D.BP]
    sig[_SIG.out_of_detent] = d[_D.OOD]
    sig[_SIG.ftr_active] = d[_D.RELEASED] if d[_D.PTR_LATCH] == 0.0 else 0.0
    sig[_SIG.ptr_active] = d[_D.PTR_LATCH]
    sig[_SIG.spring_released] = d[_D.RELEASED]
    sig[_SIG.trim_frozen] = d[_D.TB_FROZEN]
    sig[_SIG.initialised] = d[_D.INIT_DONE]
    sig[_SIG.collective_position_m] = coll
    sig[_SIG.collective_to_aircraft] = min(max(frac, 0.0), 1.0)
    sig[_SIG.measurement_fresh] = 1.0 if fresh else 0.0


@njit_noalloc(cache=True)
def host_period_pre(
    d, dp, gx, gy, hc, g_hinge, g_frp, g_torque, g_force, ftr, ptr, tb_up, tb_down, hinge_angle, hand, cmd, ecmd
):  # fmt: skip
    """A period's host part before the emulator: drive model -> commands -> the emulator's
    command vector ``ecmd``. Returns the hand torque at the hinge (N m) for the grip force
    ``hand`` at the FRP (N)."""
    host_pre(d, dp, gx, gy, hc, g_hinge, g_frp, g_torque, g_force, ftr, ptr, tb_up, tb_down, hinge_angle, cmd)
    command_vector(
        ecmd, cmd[_CMD.FRICTION], cmd[_CMD.NUM], cmd[_CMD.DEN], cmd[_CMD.SCALE], cmd[_CMD.OFFSET_NM],
        cmd[_CMD.TRIM_RAD], cmd[_CMD.BP] > 0.0, hc[_HC.R_FRP], hc[_HC.F_PER_UNIT], hc[_HC.DAMP_BASE],
    )  # fmt: skip
    return lut(hand, g_force, g_torque) if hand != 0.0 else 0.0


@njit_noalloc(cache=True)
def emulator_host_period(
    es, ep, eg_theta, eg_torque, ecmd, noise_f_k, noise_a_k,
    d, dp, gx, gy, hc, g_hinge, g_frp, g_torque, g_force, ry, raux, rp, dt,
    ftr, ptr, tb_up, tb_down, hand, cmd, sig,
):  # fmt: skip
    """One host control period on the emulator: drive model -> commands -> emulator ->
    gearing and reference force. ``hand`` is the grip force at the FRP (N); ``sig`` gets the
    period's signal vector (without the aircraft slots). Every emulator loop calls this."""
    hand_Nm = host_period_pre(
        d, dp, gx, gy, hc, g_hinge, g_frp, g_torque, g_force, ftr, ptr, tb_up, tb_down, es[ES.MEAS_TH], hand, cmd,
        ecmd,
    )  # fmt: skip
    emulator_period(es, ep, eg_theta, eg_torque, ecmd, hand_Nm, noise_f_k, noise_a_k)
    host_post(
        d, hc, g_hinge, g_frp, g_torque, g_force, ry, raux, rp, dt,
        es[ES.MEAS_TH], es[ES.MEAS_TQ], es[ES.MEAS_RATE], es[ES.MEAS_ACC], 0.0, True, hand, sig,
    )  # fmt: skip


@njit_noalloc(cache=True)
def hand_force(hand_mode, u_hand, arm_m, arm_c, arm_k, fmax, sig):
    """The period's grip force (N): ``u_hand`` itself (``hand_mode`` 0), or the arm
    impedance pulling towards the hand position ``u_hand`` (1), from the last signals."""
    if hand_mode == 1:
        fh = arm_k * (u_hand - sig[_SIG.position_frp_m]) - arm_c * sig[_SIG.velocity_frp_mps]
        fh -= arm_m * sig[_SIG.acceleration_frp_mps2]
        return min(max(fh, -fmax), fmax)
    return u_hand


@njit_noalloc(cache=True)
def aircraft_period(hs, hbuf, hp, gust_k, dt, sig, rec_k):
    """The heave model's period on the signals ``sig``; records ``sig`` into ``rec_k``."""
    heave_step(hs, hbuf, hp, sig[_SIG.collective_to_aircraft], gust_k, dt)
    sig[_SIG.aircraft_height_m] = hs[S_H]
    sig[_SIG.aircraft_climb_rate_mps] = hs[S_W]
    for j in range(sig.shape[0]):
        rec_k[j] = sig[j]


@njit_noalloc(cache=True)
def fused_agent_step(
    es, ep, eg_theta, eg_torque, ecmd, noise_f, noise_a,
    d, dp, gx, gy, hc, g_hinge, g_frp, g_torque, g_force, ry, raux, rp, dt,
    hs, hbuf, hp, gust,
    ftr, ptr, tb_up, tb_down, hand_mode, u_hand, arm_m, arm_c, arm_k, fmax,
    cmd, sig, rec,
):  # fmt: skip
    """``rec.shape[0]`` control periods of drive model + emulator + gearing + aircraft.

    ``es, ep, eg_*``: emulator state, parameters, gravity table; ``ecmd`` its command
    vector; ``noise_*`` its sensor noise for each period. ``d, dp, gx, gy``: drive model.
    ``hc``: host constants; ``g_*``: gearing tables; ``ry, raux, rp``: reference filter.
    ``hs, hbuf, hp``: heave model; ``gust``: vertical gust per period. ``hand_mode`` 0:
    ``u_hand`` is the grip force (N); 1: it is the hand position target (m) behind the arm
    impedance. ``sig`` holds the latest signal vector on entry and exit; ``rec[k]`` gets
    period ``k``'s.
    """
    n = rec.shape[0]
    for k in range(n):
        hand = hand_force(hand_mode, u_hand, arm_m, arm_c, arm_k, fmax, sig)
        emulator_host_period(
            es, ep, eg_theta, eg_torque, ecmd, noise_f[k], noise_a[k],
            d, dp, gx, gy, hc, g_hinge, g_frp, g_torque, g_force, ry, raux, rp, dt,
            ftr, ptr, tb_up, tb_down, hand, cmd, sig,
        )  # fmt: skip
        aircraft_period(hs, hbuf, hp, gust[k], dt, sig, rec[k])
