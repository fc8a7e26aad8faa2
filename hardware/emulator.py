"""The in-process emulated CLS (paper, Figures 2-4), as a :class:`~hardware.backend.Backend`.

One control period (default 1 ms) runs, in compiled code:

* ``n_loop`` steps (default 5, i.e. 5 kHz) of the outer and inner loops:
  the hinge load cell and encoders are sampled; the **model follower** integrates the
  reference mass under measured force + force offset - feel; the **inner loop** (P on
  position, PI on velocity, anti-windup on the realised torque) turns the reference
  position and velocity into a torque command and a q-current reference;
* per outer step, ``n_current`` steps (default 4, i.e. 20 kHz) of **field-oriented current
  control** (phase currents measured and transformed with the *measured* rotor angle,
  d/q PI with anti-windup on the realised voltage, voltage limited to the DC link circle)
  and the **PMSM** (exact ZOH of the dq equations with frozen speed) driving the
  **lever mechanics** (gear, lever inertia, gravity table, drive friction, end stops).

All state lives in one float64 vector so the step is a single compiled call, the same
code serves one emulator and a batch, and ``save_state``/``restore_state`` are copies.

Faults (``EmulatorConfig.faults``, :class:`hardware.params.FaultParams`) act in every kernel
(fast, lanes, reference): the hinge load cell reads ``gain * true + bias`` at the FRP before
its noise and quantum, and the model follower integrates that reading; the hinge encoder
reports the angle whose FRP position ``r sin`` is shifted by the offset (the servo's motor
encoder is not affected); a torque ``A sin(2 pi f t)`` acts on the drive side of the hinge
with the motor's, evaluated at the middle of each outer-loop step (5 kHz) from the
emulator's own time ``S.T``. The reply latency is :class:`EmulatorBackend`'s (a queue of
measurements); it cannot act in a loop that calls the kernel itself
(:attr:`EmulatorBackend.supports_fused`). With the default (healthy) values the kernels
compute the numbers they computed without the fault code.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit

from .backend import Commands, Measurement
from .foc import (
    clarke,
    current_controller_step,
    current_pi_gains,
    inverse_clarke,
    inverse_park_cs,
    park_cs,
    rotate_small,
)
from .layout import layout as _layout
from .lever import backlash_step, rigid_step
from .lookup import lut
from .model_follower import model_follower_step
from .noalloc import njit_noalloc
from .params import EmulatorConfig
from .pmsm import (
    ZC_A11,
    ZC_A11A22,
    ZC_A22,
    ZC_E,
    ZC_H,
    ZC_H2,
    ZC_INV_LD,
    ZC_INV_LQ,
    ZC_M11,
    ZC_M22,
    ZC_PSI,
    ZC_RD,
    ZC_RQ,
    ZC_S,
    ZC_S2,
    ZC_SIZE,
    electromagnetic_torque,
    zoh_constants,
    zoh_dq_step_e,
    zoh_dq_step_fast,
    zoh_dq_step_series,
    zoh_series_valid,
)

__all__ = [
    "EmulatorBackend",
    "pack_params",
    "emulator_period",
    "emulator_period_lanes",
    "lanes_period",
    "LANES",
    "LANE_ROWS",
    "emulator_period_reference",
    "emulator_run",
    "emulator_run_reference",
    "command_vector",
    "S",
    "C",
    "Trace",
]


#: parameter vector layout
P = _layout(
    "P",
    "R",
    "LD",
    "LQ",
    "PSI",
    "POLES",
    "KP_D",
    "KI_D",
    "KP_Q",
    "KI_Q",
    "UMAX",
    "IMAX",
    "DECOUPLE",
    "GEAR",
    "J_TOTAL",
    "J_LEVER",
    "J_DRIVE",
    "C_HW",
    "T_HW",
    "THETA_STOP",
    "K_STOP",
    "C_STOP",
    "HALF_BACKLASH",
    "K_GEAR",
    "C_GEAR",
    "R_FRP",
    "M_REF",
    "PRELOAD",
    "GRADIENT",
    "DETENT",
    "HALF_TRAVEL",
    "K_MF_STOP",
    "C_MF_STOP",
    "KV",
    "KI_V",
    "KPOS",
    "VEL_ALPHA",
    "TMAX",
    "ENC_Q",
    "MENC_Q",
    "F_QUANT",
    "F_NOISE",
    "ACC_NOISE",
    "ACC_BIAS",
    "G",
    "ELEV",
    "DT_C",
    "DT_L",
    "N_LOOP",
    "N_CUR",
    "NOISE_ON",
    "E_SH",
    "C_LEV",
    "T_LEV",
    # faults (hardware.params.FaultParams; all neutral by default)
    "F_GAIN",
    "F_BIAS",
    "POS_OFF",
    "DIST_AMP",
    "DIST_W",
    # derived constants of the fast kernel (pack_params; reciprocals and products)
    "INV_R",
    "INV_N",
    "PN",
    "INV_MENC",
    "INV_FQ",
    "INV_ENCQ",
    "INV_NDTL",
    "INV_KT",
    "INV_KV",
    "DT_KI_V",
    "TK_D",
    "TK_Q",
    "INV_KP_D",
    "INV_KP_Q",
    "UMAX2",
    "DTJ",
    "FRJ",
    "INV_FDEN",
    "INV_DT_C",
    "INV_DT_L",
    "DT_M",
    "INV_DETENT",
    "GAIN_INV_R",
    # the ZOH step's constants (pmsm.zoh_constants), ZC_SIZE slots from here
    "ZC",
    *(f"ZC{i}" for i in range(1, ZC_SIZE)),
)
#: state vector layout (public: tests and diagnostics read it by name)
S = _layout(
    "S",
    "T",
    "TH_L",
    "OM_L",
    "TH_D",
    "OM_D",
    "ID",
    "IQ",
    "INT_D",
    "INT_Q",
    "XREF",
    "VREF",
    "AREF",
    "INT_V",
    "OM_EST",
    "THM_PREV",
    "UD",
    "UQ",
    "TE",
    "TCMD",
    "IQREF",
    "TREF",
    "SAT_V",
    "SAT_T",
    "MEAS_TH",
    "MEAS_TQ",
    "MEAS_RATE",
    "MEAS_ACC",
    "ALPHA_L",
    "F_MEAS",
    "TCELL",
    "HAND",
    "STUCK",
)
#: per-period command vector layout
C = _layout("C", "FRIC_N", "DAMP", "SPRING_GAIN", "OFFSET_N", "ANCHOR_M")

_S = S
_P = P
_C = C


def pack_params(cfg: EmulatorConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Turn a config into the kernel's parameter vector and gravity table (hinge units)."""
    m, lev, sen, il, fl, pr = cfg.pmsm, cfg.lever, cfg.sensors, cfg.inner_loop, cfg.feel, cfg.profile
    if m.R_s_ohm <= 0 or m.L_d_H <= 0 or m.L_q_H <= 0:
        raise ValueError("PMSM resistance and inductances must be > 0")
    r = lev.frp_radius_m
    if pr.half_travel_m >= 0.9 * r:
        raise ValueError(
            f"profile travel {pr.travel_mm} mm is too long for an FRP radius of {r} m "
            f"(half travel must be < 0.9 r)"
        )
    p = np.zeros(P.size)
    dt_c = 1.0 / cfg.rates.current_hz
    dt_l = 1.0 / cfg.rates.loop_hz
    p[P.R], p[P.LD], p[P.LQ], p[P.PSI], p[P.POLES] = (
        m.R_s_ohm,
        m.L_d_H,
        m.L_q_H,
        m.psi_f_Vs,
        m.pole_pairs,
    )
    bw = cfg.current_loop.bandwidth_hz
    p[P.KP_D], p[P.KI_D] = current_pi_gains(m.R_s_ohm, m.L_d_H, bw, dt_c)
    p[P.KP_Q], p[P.KI_Q] = current_pi_gains(m.R_s_ohm, m.L_q_H, bw, dt_c)
    p[P.UMAX], p[P.IMAX] = m.u_max_V, m.i_peak_A
    p[P.DECOUPLE] = 1.0 if cfg.current_loop.decoupling else 0.0
    N = lev.gear_ratio
    J_d = cfg.reflected_rotor_inertia_kgm2
    J_l = cfg.lever_inertia_kgm2
    p[P.GEAR], p[P.J_TOTAL], p[P.J_LEVER], p[P.J_DRIVE] = N, J_d + J_l, J_l, J_d
    p[P.C_HW] = lev.hw_viscous_Ns_per_m * r * r
    p[P.T_HW] = lev.hw_friction_N * r
    if not (
        0 <= lev.lever_bearing_friction_N <= lev.hw_friction_N
        and 0 <= lev.lever_bearing_viscous_Ns_per_m <= lev.hw_viscous_Ns_per_m
    ):
        raise ValueError("lever bearing friction and viscosity must lie in [0, the axis total]")
    p[P.C_LEV] = lev.lever_bearing_viscous_Ns_per_m * r * r
    p[P.T_LEV] = lev.lever_bearing_friction_N * r
    half_travel = pr.half_travel_m
    p[P.THETA_STOP] = math.asin((half_travel + lev.stop_margin_mm * 1e-3) / r)
    p[P.K_STOP] = lev.stop_stiffness_N_per_mm * 1e3 * r * r
    p[P.C_STOP] = 2.0 * math.sqrt(p[P.K_STOP] * (J_d + J_l))
    p[P.HALF_BACKLASH] = 0.5 * lev.backlash_mm * 1e-3 / r
    p[P.K_GEAR] = lev.gear_stiffness_Nm_per_rad
    j_red = J_d * J_l / (J_d + J_l)
    p[P.C_GEAR] = 2.0 * 0.1 * math.sqrt(lev.gear_stiffness_Nm_per_rad * j_red)
    p[P.R_FRP], p[P.M_REF] = r, fl.reference_mass_kg
    p[P.PRELOAD], p[P.GRADIENT], p[P.DETENT] = pr.preload_N, pr.gradient_N_per_m, pr.detent_half_width_m
    p[P.HALF_TRAVEL] = half_travel
    p[P.K_MF_STOP] = fl.stop_stiffness_N_per_mm * 1e3
    p[P.C_MF_STOP] = 2.0 * fl.stop_damping_ratio * math.sqrt(p[P.K_MF_STOP] * fl.reference_mass_kg)
    J = J_d + J_l
    wv = 2.0 * math.pi * il.velocity_bandwidth_hz
    p[P.KV] = il.gain_scale * J * wv
    p[P.KI_V] = p[P.KV] * 2.0 * math.pi * il.integral_corner_hz
    p[P.KPOS] = 2.0 * math.pi * il.position_bandwidth_hz
    p[P.VEL_ALPHA] = 1.0 - math.exp(-2.0 * math.pi * il.velocity_filter_hz * dt_l)
    p[P.TMAX] = N * m.torque_constant_Nm_per_A * m.i_peak_A
    p[P.ENC_Q] = sen.encoder_resolution_m / r
    p[P.MENC_Q] = 2.0 * math.pi / 2**sen.motor_encoder_bits
    p[P.F_QUANT], p[P.F_NOISE] = sen.force_quantum_N, sen.force_noise_N
    p[P.ACC_NOISE], p[P.ACC_BIAS] = sen.accel_noise_rms_mps2, sen.accel_bias_mps2
    p[P.G], p[P.ELEV] = sen.gravity_mps2, math.radians(lev.lever_elevation_deg)
    p[P.DT_C], p[P.DT_L] = dt_c, dt_l
    p[P.N_LOOP], p[P.N_CUR] = cfg.rates.n_loop, cfg.rates.n_current
    p[P.NOISE_ON] = 1.0 if cfg.sensor_noise else 0.0
    # exp(s h) of the dq step, s = -(R/2)(1/L_d + 1/L_q): constant for given R, L, h
    p[P.E_SH] = math.exp(-0.5 * m.R_s_ohm * (1.0 / m.L_d_H + 1.0 / m.L_q_H) * dt_c)
    fa = cfg.faults
    # load cell: reading = gain * true + bias (FRP, N); hinge encoder: sin(theta) shifted by
    # offset / r; drive-side torque disturbance amplitude (N m at the hinge) and 2 pi f
    p[P.F_GAIN], p[P.F_BIAS] = fa.force_gain, fa.force_bias_N
    p[P.POS_OFF] = fa.position_offset_mm * 1e-3 / r
    p[P.DIST_AMP], p[P.DIST_W] = fa.torque_disturbance_Nm, 2.0 * math.pi * fa.torque_disturbance_hz
    _pack_derived(p)
    gx, gf = lev.gravity_table(pr.travel_mm)
    # gravity table in hinge units: angle (rad) -> torque (N m)
    g_theta = np.arcsin(np.clip(gx / r, -0.99, 0.99))
    return p, np.ascontiguousarray(g_theta), np.ascontiguousarray(gf * r)


def _pack_derived(p: np.ndarray) -> None:
    """The fast kernel's derived constants (reciprocals, products) from the primary slots."""
    N, poles = p[P.GEAR], p[P.POLES]
    p[P.INV_R] = 1.0 / p[P.R_FRP]
    p[P.INV_N] = 1.0 / N
    p[P.PN] = poles * N
    p[P.INV_MENC] = 1.0 / p[P.MENC_Q]
    p[P.INV_FQ] = 1.0 / p[P.F_QUANT]
    p[P.INV_ENCQ] = 1.0 / p[P.ENC_Q]
    p[P.INV_NDTL] = 1.0 / (N * p[P.DT_L])
    p[P.INV_KT] = 1.0 / (N * 1.5 * poles * p[P.PSI])
    p[P.INV_KV] = 1.0 / p[P.KV]
    p[P.DT_KI_V] = p[P.DT_L] * p[P.KI_V]
    p[P.TK_D] = p[P.DT_C] * p[P.KI_D]
    p[P.TK_Q] = p[P.DT_C] * p[P.KI_Q]
    p[P.INV_KP_D] = 1.0 / p[P.KP_D]
    p[P.INV_KP_Q] = 1.0 / p[P.KP_Q]
    p[P.UMAX2] = p[P.UMAX] * p[P.UMAX]
    p[P.DTJ] = p[P.DT_C] / p[P.J_TOTAL]
    p[P.FRJ] = p[P.DTJ] * p[P.T_HW]
    p[P.INV_FDEN] = 1.0 / (1.0 + p[P.DTJ] * p[P.C_HW])
    p[P.INV_DT_C] = 1.0 / p[P.DT_C]
    p[P.INV_DT_L] = 1.0 / p[P.DT_L]
    p[P.DT_M] = p[P.DT_L] / p[P.M_REF]
    p[P.INV_DETENT] = 1.0 / p[P.DETENT] if p[P.DETENT] > 0.0 else math.inf
    # the load cell's gain folded into 1/r: the fast kernel's reading is one multiply-add
    # (gain 1 gives exactly 1/r, so the healthy numbers are those without the fault)
    p[P.GAIN_INV_R] = p[P.F_GAIN] * p[P.INV_R]
    p[P.ZC : P.ZC + ZC_SIZE] = zoh_constants(p[P.R], p[P.LD], p[P.LQ], p[P.PSI], p[P.DT_C])


@njit_noalloc(cache=True, error_model="numpy")
def command_vector(
    c,
    friction_setting,
    num,
    den,
    scale_percent,
    offset_Nm,
    trim_rad,
    move_back,
    r,
    f_per_unit,
    damp_base_Ns_per_m,
):
    """Backend commands (hinge units) -> the kernel's command vector ``c`` (FRP, SI).

    Shared by :meth:`EmulatorBackend.exchange` and the host's fused loop, so both feed
    the kernel bit-identical numbers.
    """
    c[_C.FRIC_N] = friction_setting * f_per_unit
    c[_C.DAMP] = damp_base_Ns_per_m / (num / den)
    c[_C.SPRING_GAIN] = scale_percent / 100.0 * (1.0 if move_back else 0.0)
    c[_C.OFFSET_N] = offset_Nm / r
    c[_C.ANCHOR_M] = r * math.sin(trim_rad)


@njit_noalloc(cache=True, error_model="numpy")
def _quantise(x, q):
    return math.floor(x / q + 0.5) * q


@njit_noalloc(cache=True, error_model="numpy")
def _consts_zoh(p):
    """The ZOH constants (``pmsm.zoh_constants``, in their order) as a tuple: what
    :func:`hardware.pmsm.zoh_dq_step_fast` and :func:`hardware.pmsm.zoh_dq_step_series` read."""
    return (
        p[_P.ZC + ZC_A11],
        p[_P.ZC + ZC_A22],
        p[_P.ZC + ZC_S],
        p[_P.ZC + ZC_M11],
        p[_P.ZC + ZC_M22],
        p[_P.ZC + ZC_A11A22],
        p[_P.ZC + ZC_S2],
        p[_P.ZC + ZC_RQ],
        p[_P.ZC + ZC_RD],
        p[_P.ZC + ZC_INV_LD],
        p[_P.ZC + ZC_INV_LQ],
        p[_P.ZC + ZC_PSI],
        p[_P.ZC + ZC_H],
        p[_P.ZC + ZC_H2],
        p[_P.ZC + ZC_E],
    )


@njit_noalloc(cache=True, error_model="numpy")
def _consts_sense(p):
    """The parameters :func:`_sense_follow` reads, as a tuple (unpacked statically: no loads from
    ``p`` inside the lane loops, where ``p`` might alias the working rows)."""
    return (
        p[_P.INV_R],
        p[_P.F_NOISE],
        p[_P.INV_FQ],
        p[_P.F_QUANT],
        p[_P.GEAR],
        p[_P.INV_MENC],
        p[_P.MENC_Q],
        p[_P.INV_NDTL],
        p[_P.VEL_ALPHA],
        p[_P.INV_N],
        p[_P.PRELOAD],
        p[_P.DETENT],
        p[_P.HALF_TRAVEL],
        p[_P.GRADIENT],
        p[_P.INV_DETENT],
        p[_P.K_MF_STOP],
        p[_P.C_MF_STOP],
        p[_P.DT_M],
        p[_P.DT_L],
        p[_P.INV_DT_L],
        p[_P.GAIN_INV_R],
        p[_P.F_BIAS],
    )


@njit_noalloc(cache=True, error_model="numpy")
def _consts_inner(p):
    """The parameters :func:`_inner_loop` reads, as a tuple (unpacked statically: no loads from
    ``p`` inside the lane loops, where ``p`` might alias the working rows)."""
    return (
        p[_P.INV_R],
        p[_P.J_DRIVE],
        p[_P.R_FRP],
        p[_P.INV_N],
        p[_P.KPOS],
        p[_P.KV],
        p[_P.TMAX],
        p[_P.DT_KI_V],
        p[_P.INV_KV],
        p[_P.IMAX],
        p[_P.INV_KT],
    )


@njit_noalloc(cache=True, error_model="numpy")
def _consts_substep(p):
    """The parameters :func:`_substep` reads, as a tuple (unpacked statically: no loads from
    ``p`` inside the lane loops, where ``p`` might alias the working rows)."""
    return (
        p[_P.GEAR],
        p[_P.POLES],
        p[_P.LD],
        p[_P.LQ],
        p[_P.PSI],
        p[_P.INV_MENC],
        p[_P.MENC_Q],
        p[_P.PN],
        p[_P.KP_D],
        p[_P.KP_Q],
        p[_P.UMAX2],
        p[_P.UMAX],
        p[_P.TK_D],
        p[_P.TK_Q],
        p[_P.INV_KP_D],
        p[_P.INV_KP_Q],
        p[_P.THETA_STOP],
        p[_P.K_STOP],
        p[_P.C_STOP],
        p[_P.J_DRIVE],
        p[_P.J_LEVER],
        p[_P.C_HW],
        p[_P.C_LEV],
        p[_P.T_HW],
        p[_P.T_LEV],
        p[_P.K_GEAR],
        p[_P.C_GEAR],
        p[_P.HALF_BACKLASH],
        p[_P.DT_C],
        p[_P.DTJ],
        p[_P.FRJ],
        p[_P.INV_FDEN],
        p[_P.INV_DT_C],
        _consts_zoh(p),
    )


@njit_noalloc(cache=True, error_model="numpy")
def _consts_accel(p):
    """The parameters :func:`_accel` reads, as a tuple (unpacked statically: no loads from
    ``p`` inside the lane loops, where ``p`` might alias the working rows)."""
    return (
        p[_P.R_FRP],
        p[_P.G],
        p[_P.ELEV],
    )


@njit(cache=True, error_model="numpy", fastmath={"contract"}, inline="always")
def _sense_follow(
    kc, noise_on, nf, t_cell, th_d, thm_prev, om_est, x_ref, v_ref, anchor, F_off, k_spring, fr_mf, inv_mf_den
):
    """Sensors sampled at the outer-loop rate and the model follower's step
    (model_follower.model_follower_step), branch-free.

    Returns ``(f_meas, thm_meas, om_est, th_meas, x_ref, v_ref, a_ref, sx)``; ``sx`` is the
    reference position over the FRP radius, clipped to +-0.99 (``asin(sx)`` is the
    reference angle)."""
    (
        q_inv_r,
        q_f_noise,
        q_inv_fq,
        q_f_quant,
        q_gear,
        q_inv_menc,
        q_menc_q,
        q_inv_ndtl,
        q_vel_alpha,
        q_inv_n,
        q_preload,
        q_detent,
        q_half_travel,
        q_gradient,
        q_inv_detent,
        q_k_mf_stop,
        q_c_mf_stop,
        q_dt_m,
        q_dt_l,
        q_inv_dt_l,
        q_gain_inv_r,
        q_f_bias,
    ) = kc
    inv_r = q_inv_r
    # the load cell's reading at the FRP, gain * true + bias (hardware.params.FaultParams;
    # gain 1, bias 0: exactly t_cell / r), then its noise and quantum
    f_read = t_cell * q_gain_inv_r + q_f_bias
    f_noisy = f_read + q_f_noise * nf
    f_meas = np.floor(f_noisy * q_inv_fq + 0.5) * q_f_quant if noise_on else f_read
    # np.floor (a float) rather than math.floor (an int): no float -> int -> float round
    # trip in the dependency chain, and it vectorises
    thm_meas = np.floor(q_gear * th_d * q_inv_menc + 0.5) * q_menc_q
    om_raw = (thm_meas - thm_prev) * q_inv_ndtl
    om_est = om_est + q_vel_alpha * (om_raw - om_est)
    th_meas = thm_meas * q_inv_n
    preload = q_preload
    detent = q_detent
    half = q_half_travel
    dsp = x_ref - anchor
    ad = abs(dsp)
    f_out = preload + q_gradient * (ad - detent)
    f_sp = preload * dsp * q_inv_detent if ad <= detent else (-f_out if dsp <= 0.0 else f_out)
    F_other = f_meas + F_off - k_spring * f_sp
    f_hi = q_k_mf_stop * (x_ref - half) + q_c_mf_stop * v_ref
    f_lo = q_k_mf_stop * (x_ref + half) + q_c_mf_stop * v_ref
    hi = x_ref > half and f_hi > 0.0
    lo = x_ref < -half and f_lo < 0.0
    F_other = F_other - f_hi if hi else (F_other - f_lo if lo else F_other)
    a0 = v_ref + q_dt_m * F_other
    v1 = 0.0 if abs(a0) <= fr_mf else (a0 - math.copysign(fr_mf, a0)) * inv_mf_den
    x1 = x_ref + q_dt_l * v1
    a_ref = (v1 - v_ref) * q_inv_dt_l
    sx = min(max(x1 * inv_r, -0.99), 0.99)
    return f_meas, thm_meas, om_est, th_meas, x1, v1, a_ref, sx


@njit(cache=True, error_model="numpy", fastmath={"contract"}, inline="always")
def _inner_loop(kc, sx, th_ref, v_ref, a_ref, f_meas, th_meas, om_est, int_v):
    """The drive torque reference and the inner loop (P position, PI velocity, realised-
    torque anti-windup), branch-free. Returns ``(t_ref, t_cmd, sat_t, int_v, iq_ref)``
    (``t_ref``, ``sat_t``: this step's contributions)."""
    q_inv_r, q_j_drive, q_r_frp, q_inv_n, q_kpos, q_kv, q_tmax, q_dt_ki_v, q_inv_kv, q_imax, q_inv_kt = kc
    inv_rc = q_inv_r / math.sqrt(1.0 - sx * sx)  # 1 / (r cos(th_ref))
    om_ref = v_ref * inv_rc
    al_ref = a_ref * inv_rc
    # the drive torque that makes the lever follow the model (Figure 4's reference)
    t_ref = (q_j_drive * al_ref - q_r_frp * f_meas) * q_inv_n
    v_cmd = om_ref + q_kpos * (th_ref - th_meas)
    e_v = v_cmd - om_est
    t_u = q_kv * e_v + int_v
    t_max = q_tmax
    lim = t_u > t_max or t_u < -t_max
    t_cmd = t_max if t_u > t_max else (-t_max if t_u < -t_max else t_u)
    dt_ki_v = q_dt_ki_v
    int_v = int_v + dt_ki_v * (e_v + (t_cmd - t_u) * q_inv_kv) if lim else int_v + dt_ki_v * e_v
    imax = q_imax
    iq_ref = min(max(t_cmd * q_inv_kt, -imax), imax)
    return t_ref, t_cmd, 1.0 if lim else 0.0, int_v, iq_ref


@njit(cache=True, error_model="numpy", fastmath={"contract"}, inline="always")
def _substep(
    kc,
    general,
    backlash,
    decouple,
    th_l,
    om_l,
    th_d,
    om_d,
    i_d,
    i_q,
    int_d,
    int_q,
    iq_ref,
    hand,
    t_grav,
    t_dist,
):
    """One current-loop step: FOC, PMSM, mechanics. Branch-free unless ``general`` (the ZOH
    step beyond its series too: :func:`hardware.pmsm.zoh_dq_step_fast`) or ``backlash`` (the
    gear with backlash, :func:`hardware.lever.backlash_step`); with both false (as constants)
    the lane loops vectorise. ``t_dist`` is the drive-side torque disturbance (a fault, N m at
    the hinge, acting with the motor's ``N te``; 0 when healthy).

    Returns ``(th_l, om_l, th_d, om_d, i_d, i_q, int_d, int_q, u_d, u_q, te, sat_v,
    t_cell, alpha_l)`` (``sat_v`` 1 if the voltage was limited)."""
    (
        q_gear,
        q_poles,
        q_ld,
        q_lq,
        q_psi,
        q_inv_menc,
        q_menc_q,
        q_pn,
        q_kp_d,
        q_kp_q,
        q_umax2,
        q_umax,
        q_tk_d,
        q_tk_q,
        q_inv_kp_d,
        q_inv_kp_q,
        q_theta_stop,
        q_k_stop,
        q_c_stop,
        q_j_drive,
        q_j_lever,
        q_c_hw,
        q_c_lev,
        q_t_hw,
        q_t_lev,
        q_k_gear,
        q_c_gear,
        q_half_backlash,
        q_dt_c,
        q_dtj,
        q_frj,
        q_inv_fden,
        q_inv_dt_c,
        zc,
    ) = kc
    N = q_gear
    poles = q_poles
    L_d = q_ld
    L_q = q_lq
    psi = q_psi
    dL = L_d - L_q
    # --- FOC: the measured angle's error rotates the measured currents ------
    thm_q = np.floor(N * th_d * q_inv_menc + 0.5) * q_menc_q
    delta = poles * (thm_q - N * th_d)
    d2 = delta * delta
    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0))
    sd = delta * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)))
    w_e = q_pn * om_d
    id_m = cd * i_d + sd * i_q
    iq_m = cd * i_q - sd * i_d
    # --- d/q PI with decoupling, circle limit, realised-voltage anti-windup --
    e_d = -id_m
    e_q = iq_ref - iq_m
    ud_ref = q_kp_d * e_d + int_d
    uq_ref = q_kp_q * e_q + int_q
    ud_ref = ud_ref - w_e * L_q * iq_m if decouple else ud_ref
    uq_ref = uq_ref + w_e * (L_d * id_m + psi) if decouple else uq_ref
    m2 = ud_ref * ud_ref + uq_ref * uq_ref
    sat = m2 > q_umax2
    lim = q_umax / math.sqrt(m2) if sat else 1.0
    u_d = ud_ref * lim if sat else ud_ref
    u_q = uq_ref * lim if sat else uq_ref
    tk_d = q_tk_d
    tk_q = q_tk_q
    int_d = int_d + tk_d * (e_d + (u_d - ud_ref) * q_inv_kp_d) if sat else int_d + tk_d * e_d
    int_q = int_q + tk_q * (e_q + (u_q - uq_ref) * q_inv_kp_q) if sat else int_q + tk_q * e_q
    # inverter: controller-frame voltage -> true rotor frame
    ud_p = cd * u_d - sd * u_q
    uq_p = sd * u_d + cd * u_q
    # --- PMSM: exact ZOH step ---------------------------------------------
    te0 = (psi + dL * i_d) * i_q
    if general:
        i_d, i_q = zoh_dq_step_fast(i_d, i_q, ud_p, uq_p, w_e, zc)
    else:
        i_d, i_q = zoh_dq_step_series(i_d, i_q, ud_p, uq_p, w_e, zc)
    te = 1.5 * poles * 0.5 * (te0 + (psi + dL * i_d) * i_q)
    # --- mechanics -----------------------------------------------------------
    th_stop = q_theta_stop
    k_stop = q_k_stop
    c_stop = q_c_stop
    if backlash:
        th_l, om_l, th_d, om_d, alpha_l, t_cell = backlash_step(
            th_l, om_l, th_d, om_d, N * te + t_dist, hand, t_grav, q_j_drive, q_j_lever,
            q_c_hw - q_c_lev, q_t_hw - q_t_lev, q_c_lev, q_t_lev,
            q_k_gear, q_c_gear, q_half_backlash, th_stop, k_stop, c_stop, q_dt_c,
        )  # fmt: skip
    else:
        # rigid gear (lever.rigid_step): stops, implicit viscous + Coulomb friction
        t_ext = hand + t_grav
        # the disturbance added to t_ext here (not to N te) keeps one rounding of the
        # multiply-add: with t_dist = 0 the numbers are those without it
        t_o = N * te + (t_ext + t_dist)
        ts_hi = -(k_stop * (th_l - th_stop) + c_stop * om_l)
        ts_lo = -(k_stop * (th_l + th_stop) + c_stop * om_l)
        hi = th_l > th_stop and ts_hi < 0.0
        lo = th_l < -th_stop and ts_lo > 0.0
        t_o = t_o + ts_hi if hi else (t_o + ts_lo if lo else t_o)
        a0 = om_l + q_dtj * t_o
        frJ = q_frj
        om1 = 0.0 if abs(a0) <= frJ else (a0 - math.copysign(frJ, a0)) * q_inv_fden
        alpha_l = (om1 - om_l) * q_inv_dt_c
        th_l = th_l + q_dt_c * om1
        om_l = om1
        t_cell = t_ext - q_j_lever * alpha_l
        th_d = th_l
        om_d = om_l
    return th_l, om_l, th_d, om_d, i_d, i_q, int_d, int_q, u_d, u_q, te, 1.0 if sat else 0.0, t_cell, alpha_l


@njit(cache=True, error_model="numpy", fastmath={"contract"}, inline="always")
def _accel(kc, alpha_l, th_l):
    """The accelerometer's specific force at the FRP for the lever's angular acceleration
    and angle."""
    q_r_frp, q_g, q_elev = kc
    return q_r_frp * alpha_l + q_g * math.cos(q_elev + th_l)


@njit_noalloc(cache=True, error_model="numpy")
def _encoder_angle(th_l, pos_off):
    """The angle the hinge encoder reads for the lever at ``th_l`` (before its quantum): with
    the offset fault (``pos_off`` = offset / r) the FRP position ``r sin`` is shifted by the
    offset; the lever's own angle otherwise."""
    if pos_off == 0.0:
        return th_l
    return math.asin(min(max(math.sin(th_l) + pos_off, -1.0), 1.0))


@njit_noalloc(cache=True, error_model="numpy")
def _report(s, p, noise_on, f_meas, om_est, acc_sum, noise_a):
    """The period's reported measurements (hinge encoder, load cell, rate, accelerometer)."""
    th_l = _encoder_angle(s[_S.TH_L], p[_P.POS_OFF])
    s[_S.MEAS_TH] = math.floor(th_l * p[_P.INV_ENCQ] + 0.5) * p[_P.ENC_Q] if noise_on else th_l
    s[_S.MEAS_TQ] = f_meas * p[_P.R_FRP]
    s[_S.MEAS_RATE] = om_est
    acc = acc_sum / int(p[_P.N_LOOP])
    if noise_on:
        acc += p[_P.ACC_BIAS] + p[_P.ACC_NOISE] * noise_a
    s[_S.MEAS_ACC] = acc


@njit_noalloc(cache=True, error_model="numpy", fastmath={"contract"})
def emulator_period(s, p, g_theta, g_torque, cmd, hand_torque, noise_f, noise_a):
    """Advance the emulated CLS by one control period, in place (the fast kernel).

    ``s`` state vector (layout ``S``), ``p`` parameters (``pack_params``), gravity table
    in hinge units, ``cmd`` command vector (layout ``C``), ``hand_torque`` (N m at the hinge),
    ``noise_f`` uniform(-1, 1) draws, one per outer-loop step, for the load cell,
    ``noise_a`` one standard-normal draw for the accelerometer.

    The model of :func:`emulator_period_reference`, computed with fewer operations:

    * the current sensor's Park transform with the *measured* angle after the inverse
      Park/Clarke with the true one (and the inverter's pair the other way) is, exactly,
      a rotation by the angle error ``delta = measured - true`` electrical angle, so the
      kernel rotates by ``delta`` (its cos/sin from the series; ``|delta|`` is at most half
      a motor-encoder count times the pole pairs, ~2e-6 rad) and needs no cos/sin of the
      rotor angle at all;
    * the ZOH step uses precomputed speed-independent constants and series for its
      cos/sin (:func:`hardware.pmsm.zoh_dq_step_fast`); ``cos(asin(x))`` is
      ``sqrt(1 - x^2)``;
    * divisions by constants are multiplications by precomputed reciprocals; branches
      are selects.

    Each of these changes the result by rounding only; the trajectories agree with the
    reference kernel to the tolerances tested in ``tests/hardware/test_fast_path.py``.

    The physics is in the pieces :func:`_sense_follow`, :func:`_inner_loop`,
    :func:`_substep` (and the gravity table, ``asin``), which :func:`emulator_period_lanes`
    runs for many emulators side by side: this function is their schedule for one
    emulator (every value in registers), that one for a batch (lanes in SIMD registers).
    """
    ks = _consts_sense(p)
    ki = _consts_inner(p)
    kc = _consts_substep(p)
    ka = _consts_accel(p)
    n_loop = int(p[_P.N_LOOP])
    n_cur = int(p[_P.N_CUR])
    inv_ncur = 1.0 / n_cur
    backlash = p[_P.HALF_BACKLASH] > 0.0
    noise_on = p[_P.NOISE_ON] > 0.0
    decouple = p[_P.DECOUPLE] > 0.0

    th_l = s[_S.TH_L]
    om_l = s[_S.OM_L]
    th_d = s[_S.TH_D]
    om_d = s[_S.OM_D]
    i_d = s[_S.ID]
    i_q = s[_S.IQ]
    int_d = s[_S.INT_D]
    int_q = s[_S.INT_Q]
    x_ref = s[_S.XREF]
    v_ref = s[_S.VREF]
    a_ref = s[_S.AREF]
    int_v = s[_S.INT_V]
    om_est = s[_S.OM_EST]
    thm_prev = s[_S.THM_PREV]
    t_cell_acc = s[_S.TCELL]
    alpha_l_acc = s[_S.ALPHA_L]
    u_d = s[_S.UD]
    u_q = s[_S.UQ]
    te = s[_S.TE]
    t_cmd = s[_S.TCMD]
    iq_ref = s[_S.IQREF]
    f_meas = s[_S.F_MEAS]
    t_ref = 0.0
    sat_v = 0.0
    sat_t = 0.0
    fr_mf = p[_P.DT_M] * cmd[_C.FRIC_N]
    inv_mf_den = 1.0 / (1.0 + p[_P.DT_L] * cmd[_C.DAMP] / p[_P.M_REF])
    k_spring = cmd[_C.SPRING_GAIN]
    F_off = cmd[_C.OFFSET_N]
    anchor = cmd[_C.ANCHOR_M]
    # drive-side torque disturbance (a fault), held over each outer-loop step at its value
    # at the step's middle; a real branch, so the healthy kernel computes no sine
    dist_amp = p[_P.DIST_AMP]
    dist_w = p[_P.DIST_W]
    dist_on = dist_amp != 0.0
    dt_l = p[_P.DT_L]
    t0 = s[_S.T]

    # accelerometer: mean specific force over the whole control period (an integrating,
    # anti-aliased sample, as the sensor's own anti-alias filter gives); the hand torque
    # steps every period, so the lever's acceleration has a transient inside each period
    # and a point sample at the period's end reads it biased (issue 6: -7.6 % integrated
    # velocity at damping setting 0.033)
    acc_sum = 0.0
    for step in range(n_loop):
        t_dist = 0.0
        if dist_on:
            t_dist = dist_amp * math.sin(dist_w * (t0 + (step + 0.5) * dt_l))
        f_meas, thm_prev, om_est, th_meas, x_ref, v_ref, a_ref, sx = _sense_follow(
            ks, noise_on, noise_f[step], t_cell_acc, th_d, thm_prev, om_est, x_ref, v_ref,
            anchor, F_off, k_spring, fr_mf, inv_mf_den,
        )  # fmt: skip
        th_ref = math.asin(sx)
        dt_ref, t_cmd, dsat, int_v, iq_ref = _inner_loop(
            ki, sx, th_ref, v_ref, a_ref, f_meas, th_meas, om_est, int_v
        )
        t_ref += dt_ref
        sat_t += dsat
        # gravity torque on the lever (evaluated at the outer-loop rate)
        t_grav = lut(th_l, g_theta, g_torque)
        t_cell_acc = 0.0
        alpha_l_acc = 0.0
        for _k in range(n_cur):
            th_l, om_l, th_d, om_d, i_d, i_q, int_d, int_q, u_d, u_q, te, dsv, t_cell, alpha_l = _substep(
                kc, True, backlash, decouple, th_l, om_l, th_d, om_d, i_d, i_q, int_d, int_q, iq_ref,
                hand_torque, t_grav, t_dist,
            )  # fmt: skip
            sat_v += dsv
            t_cell_acc += t_cell
            alpha_l_acc += alpha_l
        t_cell_acc *= inv_ncur
        alpha_l_acc *= inv_ncur
        acc_sum += _accel(ka, alpha_l_acc, th_l)

    s[_S.T] += n_loop * p[_P.DT_L]
    s[_S.TH_L] = th_l
    s[_S.OM_L] = om_l
    s[_S.TH_D] = th_d
    s[_S.OM_D] = om_d
    s[_S.ID] = i_d
    s[_S.IQ] = i_q
    s[_S.INT_D] = int_d
    s[_S.INT_Q] = int_q
    s[_S.XREF] = x_ref
    s[_S.VREF] = v_ref
    s[_S.AREF] = a_ref
    s[_S.INT_V] = int_v
    s[_S.OM_EST] = om_est
    s[_S.THM_PREV] = thm_prev
    s[_S.TCELL] = t_cell_acc
    s[_S.ALPHA_L] = alpha_l_acc
    s[_S.UD] = u_d
    s[_S.UQ] = u_q
    s[_S.TE] = te
    s[_S.TCMD] = t_cmd
    s[_S.IQREF] = iq_ref
    s[_S.TREF] = t_ref / n_loop
    s[_S.SAT_V] = sat_v
    s[_S.SAT_T] = sat_t
    s[_S.HAND] = hand_torque
    s[_S.STUCK] = 1.0 if v_ref == 0.0 else 0.0
    s[_S.F_MEAS] = f_meas
    _report(s, p, noise_on, f_meas, om_est, acc_sum, noise_a)


#: the lane kernel's working rows (one value per lane each)
_W = _layout(
    "W",
    "TH_L",
    "OM_L",
    "TH_D",
    "OM_D",
    "ID",
    "IQ",
    "INT_D",
    "INT_Q",
    "XREF",
    "VREF",
    "AREF",
    "INT_V",
    "OM_EST",
    "THM_PREV",
    "TCELL",
    "ALPHA_L",
    "UD",
    "UQ",
    "TE",
    "TCMD",
    "IQREF",
    "TREF",
    "SAT_V",
    "SAT_T",
    "F_MEAS",
    "ACC_SUM",
    "TH_MEAS",
    "SX",
    "TH_REF",
    "TGRAV",
    "HAND",
    "FR_MF",
    "INV_MF_DEN",
    "K_SPRING",
    "F_OFF",
    "ANCHOR",
    "T0",
    "TDIST",
)
_NW = _W.size
#: working rows of the lane kernel (:func:`lanes_period`'s ``w`` is ``(LANE_ROWS, LANES)``)
LANE_ROWS = _NW
#: most lanes :func:`emulator_period_lanes` takes (its working rows' length)
LANES = 16


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def emulator_period_lanes(s, p, g_theta, g_torque, cmd, hand_torque, noise_f, noise_a):
    """:func:`emulator_period` for ``L = s.shape[0]`` emulators side by side, in place.

    ``s`` (L, S.size) states, ``cmd`` (L, C.size) command rows, ``hand_torque`` (L,),
    ``noise_f`` (L, n_loop), ``noise_a`` (L,); ``p`` and the gravity table are shared.

    The same pieces as :func:`emulator_period` (the same source), scheduled the other way
    round: each piece runs as a short loop over the lanes, on one working row per
    variable, so the compiler packs the lanes into SIMD registers and the lanes'
    dependency chains overlap (one thread, AVX2: ~0.78 us per emulator-period at 16 lanes,
    ~1.0 us at 4, against ~1.5 us for :func:`emulator_period`; with one lane the working
    rows make it slower than that). The non-vectorisable pieces (``asin``, the gravity table, ``cos``) run lane by lane; a
    current-loop step in which any lane is beyond the ZOH series, or with the backlash
    gear, runs :func:`_substep`'s general branches lane by lane.
    """
    # the working rows, of a compile-time length (lanes_period checks the shapes)
    w = np.empty((_NW, LANES))
    lanes_period(w, s, p, g_theta, g_torque, cmd, hand_torque, noise_f, noise_a)


@njit_noalloc(cache=True, error_model="numpy", fastmath={"contract"})
def lanes_period(w, s, p, g_theta, g_torque, cmd, hand_torque, noise_f, noise_a):
    """:func:`emulator_period_lanes` on the caller's working rows ``w`` (``(_W.size, LANES)``
    float64, contents irrelevant): without numba's runtime, so that a batch kernel calling
    it every period pays no reference counting (:mod:`hardware.noalloc`)."""
    L = s.shape[0]
    if L > LANES or w.shape[0] != _NW or w.shape[1] != LANES:
        raise ValueError("lanes_period: more lanes than LANES, or working rows not (_W.size, LANES)")
    ks = _consts_sense(p)
    ki = _consts_inner(p)
    kc = _consts_substep(p)
    ka = _consts_accel(p)
    zc = kc[-1]
    p_n = p[_P.PN]
    n_loop = int(p[_P.N_LOOP])
    n_cur = int(p[_P.N_CUR])
    inv_ncur = 1.0 / n_cur
    backlash = p[_P.HALF_BACKLASH] > 0.0
    noise_on = p[_P.NOISE_ON] > 0.0
    decouple = p[_P.DECOUPLE] > 0.0

    th_l = w[_W.TH_L]
    om_l = w[_W.OM_L]
    th_d = w[_W.TH_D]
    om_d = w[_W.OM_D]
    i_d = w[_W.ID]
    i_q = w[_W.IQ]
    int_d = w[_W.INT_D]
    int_q = w[_W.INT_Q]
    x_ref = w[_W.XREF]
    v_ref = w[_W.VREF]
    a_ref = w[_W.AREF]
    int_v = w[_W.INT_V]
    om_est = w[_W.OM_EST]
    thm_prev = w[_W.THM_PREV]
    t_cell_acc = w[_W.TCELL]
    alpha_l_acc = w[_W.ALPHA_L]
    u_d = w[_W.UD]
    u_q = w[_W.UQ]
    te = w[_W.TE]
    t_cmd = w[_W.TCMD]
    iq_ref = w[_W.IQREF]
    t_ref = w[_W.TREF]
    sat_v = w[_W.SAT_V]
    sat_t = w[_W.SAT_T]
    f_meas = w[_W.F_MEAS]
    acc_sum = w[_W.ACC_SUM]
    th_meas = w[_W.TH_MEAS]
    sxa = w[_W.SX]
    th_ref = w[_W.TH_REF]
    t_grav = w[_W.TGRAV]
    hand = w[_W.HAND]
    fr_mf = w[_W.FR_MF]
    inv_mf_den = w[_W.INV_MF_DEN]
    k_spring = w[_W.K_SPRING]
    F_off = w[_W.F_OFF]
    anchor = w[_W.ANCHOR]
    t0 = w[_W.T0]
    t_dist = w[_W.TDIST]
    dist_amp = p[_P.DIST_AMP]
    dist_w = p[_P.DIST_W]
    dist_on = dist_amp != 0.0
    dt_l = p[_P.DT_L]
    for j in range(L):
        sj = s[j]
        th_l[j] = sj[_S.TH_L]
        om_l[j] = sj[_S.OM_L]
        th_d[j] = sj[_S.TH_D]
        om_d[j] = sj[_S.OM_D]
        i_d[j] = sj[_S.ID]
        i_q[j] = sj[_S.IQ]
        int_d[j] = sj[_S.INT_D]
        int_q[j] = sj[_S.INT_Q]
        x_ref[j] = sj[_S.XREF]
        v_ref[j] = sj[_S.VREF]
        a_ref[j] = sj[_S.AREF]
        int_v[j] = sj[_S.INT_V]
        om_est[j] = sj[_S.OM_EST]
        thm_prev[j] = sj[_S.THM_PREV]
        t_cell_acc[j] = sj[_S.TCELL]
        alpha_l_acc[j] = sj[_S.ALPHA_L]
        u_d[j] = sj[_S.UD]
        u_q[j] = sj[_S.UQ]
        te[j] = sj[_S.TE]
        t_cmd[j] = sj[_S.TCMD]
        iq_ref[j] = sj[_S.IQREF]
        f_meas[j] = sj[_S.F_MEAS]
        t_ref[j] = 0.0
        sat_v[j] = 0.0
        sat_t[j] = 0.0
        acc_sum[j] = 0.0
        hand[j] = hand_torque[j]
        cj = cmd[j]
        fr_mf[j] = p[_P.DT_M] * cj[_C.FRIC_N]
        inv_mf_den[j] = 1.0 / (1.0 + p[_P.DT_L] * cj[_C.DAMP] / p[_P.M_REF])
        k_spring[j] = cj[_C.SPRING_GAIN]
        F_off[j] = cj[_C.OFFSET_N]
        anchor[j] = cj[_C.ANCHOR_M]
        t0[j] = sj[_S.T]
        t_dist[j] = 0.0

    for step in range(n_loop):
        if dist_on:  # the drive-side disturbance (emulator_period's), lane by lane
            for j in range(L):
                t_dist[j] = dist_amp * math.sin(dist_w * (t0[j] + (step + 0.5) * dt_l))
        for j in range(L):
            fm, thm, oe, thms, xr, vr, ar, sx = _sense_follow(
                ks, noise_on, noise_f[j, step], t_cell_acc[j], th_d[j], thm_prev[j], om_est[j],
                x_ref[j], v_ref[j], anchor[j], F_off[j], k_spring[j], fr_mf[j], inv_mf_den[j],
            )  # fmt: skip
            f_meas[j] = fm
            thm_prev[j] = thm
            om_est[j] = oe
            th_meas[j] = thms
            x_ref[j] = xr
            v_ref[j] = vr
            a_ref[j] = ar
            sxa[j] = sx
        for j in range(L):
            th_ref[j] = math.asin(sxa[j])
            t_grav[j] = lut(th_l[j], g_theta, g_torque)
        for j in range(L):
            dt_ref, tc, dsat, iv, iqr = _inner_loop(
                ki, sxa[j], th_ref[j], v_ref[j], a_ref[j], f_meas[j], th_meas[j], om_est[j], int_v[j]
            )
            t_ref[j] += dt_ref
            t_cmd[j] = tc
            sat_t[j] += dsat
            int_v[j] = iv
            iq_ref[j] = iqr
            t_cell_acc[j] = 0.0
            alpha_l_acc[j] = 0.0
        for _k in range(n_cur):
            general = backlash
            if not backlash:
                n_out = 0
                for j in range(L):
                    n_out += 0 if zoh_series_valid(p_n * om_d[j], zc) else 1
                general = n_out > 0
            if general:
                for j in range(L):
                    tl, ol, td, od, idj, iqj, xd, xq, ud, uq, tej, dsv, tcell, al = _substep(
                        kc, True, backlash, decouple, th_l[j], om_l[j], th_d[j], om_d[j], i_d[j], i_q[j],
                        int_d[j], int_q[j], iq_ref[j], hand[j], t_grav[j], t_dist[j],
                    )  # fmt: skip
                    th_l[j] = tl
                    om_l[j] = ol
                    th_d[j] = td
                    om_d[j] = od
                    i_d[j] = idj
                    i_q[j] = iqj
                    int_d[j] = xd
                    int_q[j] = xq
                    u_d[j] = ud
                    u_q[j] = uq
                    te[j] = tej
                    sat_v[j] += dsv
                    t_cell_acc[j] += tcell
                    alpha_l_acc[j] += al
            else:
                for j in range(L):
                    tl, ol, td, od, idj, iqj, xd, xq, ud, uq, tej, dsv, tcell, al = _substep(
                        kc, False, False, decouple, th_l[j], om_l[j], th_d[j], om_d[j], i_d[j], i_q[j],
                        int_d[j], int_q[j], iq_ref[j], hand[j], t_grav[j], t_dist[j],
                    )  # fmt: skip
                    th_l[j] = tl
                    om_l[j] = ol
                    th_d[j] = td
                    om_d[j] = od
                    i_d[j] = idj
                    i_q[j] = iqj
                    int_d[j] = xd
                    int_q[j] = xq
                    u_d[j] = ud
                    u_q[j] = uq
                    te[j] = tej
                    sat_v[j] += dsv
                    t_cell_acc[j] += tcell
                    alpha_l_acc[j] += al
        for j in range(L):
            t_cell_acc[j] *= inv_ncur
            alpha_l_acc[j] *= inv_ncur
            acc_sum[j] += _accel(ka, alpha_l_acc[j], th_l[j])

    for j in range(L):
        sj = s[j]
        sj[_S.T] += n_loop * p[_P.DT_L]
        sj[_S.TH_L] = th_l[j]
        sj[_S.OM_L] = om_l[j]
        sj[_S.TH_D] = th_d[j]
        sj[_S.OM_D] = om_d[j]
        sj[_S.ID] = i_d[j]
        sj[_S.IQ] = i_q[j]
        sj[_S.INT_D] = int_d[j]
        sj[_S.INT_Q] = int_q[j]
        sj[_S.XREF] = x_ref[j]
        sj[_S.VREF] = v_ref[j]
        sj[_S.AREF] = a_ref[j]
        sj[_S.INT_V] = int_v[j]
        sj[_S.OM_EST] = om_est[j]
        sj[_S.THM_PREV] = thm_prev[j]
        sj[_S.TCELL] = t_cell_acc[j]
        sj[_S.ALPHA_L] = alpha_l_acc[j]
        sj[_S.UD] = u_d[j]
        sj[_S.UQ] = u_q[j]
        sj[_S.TE] = te[j]
        sj[_S.TCMD] = t_cmd[j]
        sj[_S.IQREF] = iq_ref[j]
        sj[_S.TREF] = t_ref[j] / n_loop
        sj[_S.SAT_V] = sat_v[j]
        sj[_S.SAT_T] = sat_t[j]
        sj[_S.HAND] = hand[j]
        sj[_S.STUCK] = 1.0 if v_ref[j] == 0.0 else 0.0
        sj[_S.F_MEAS] = f_meas[j]
        _report(sj, p, noise_on, f_meas[j], om_est[j], acc_sum[j], noise_a[j])


@njit(cache=True, error_model="numpy", fastmath=False)
def emulator_period_reference(s, p, g_theta, g_torque, cmd, hand_torque, noise_f, noise_a):
    """The reference kernel: one control period written step by step as the model reads
    (Clarke/Park both ways, the ZOH step from R, L, h, divisions as written).
    :func:`emulator_period` is the fast kernel every path runs; tests hold the two to the
    same trajectories (``tests/hardware/test_fast_path.py``).

    Advance the emulated CLS by one control period, in place.

    ``s`` state vector (layout ``S``), ``p`` parameters (``pack_params``), gravity table
    in hinge units, ``cmd`` command vector (layout ``C``), ``hand_torque`` (N m at the hinge),
    ``noise_f`` uniform(-1, 1) draws, one per outer-loop step, for the load cell,
    ``noise_a`` one standard-normal draw for the accelerometer.
    """
    r = p[_P.R_FRP]
    N = p[_P.GEAR]
    dt_l = p[_P.DT_L]
    dt_c = p[_P.DT_C]
    n_loop = int(p[_P.N_LOOP])
    n_cur = int(p[_P.N_CUR])
    poles = p[_P.POLES]
    backlash = p[_P.HALF_BACKLASH] > 0.0
    noise_on = p[_P.NOISE_ON] > 0.0

    th_l = s[_S.TH_L]
    om_l = s[_S.OM_L]
    th_d = s[_S.TH_D]
    om_d = s[_S.OM_D]
    i_d = s[_S.ID]
    i_q = s[_S.IQ]
    int_d = s[_S.INT_D]
    int_q = s[_S.INT_Q]
    x_ref = s[_S.XREF]
    v_ref = s[_S.VREF]
    a_ref = s[_S.AREF]
    int_v = s[_S.INT_V]
    om_est = s[_S.OM_EST]
    thm_prev = s[_S.THM_PREV]
    t_cell_acc = s[_S.TCELL]
    alpha_l_acc = s[_S.ALPHA_L]
    u_d = s[_S.UD]
    u_q = s[_S.UQ]
    te = s[_S.TE]
    t_cmd = s[_S.TCMD]
    iq_ref = s[_S.IQREF]
    t_ref = 0.0
    sat_v = 0.0
    sat_t = 0.0
    f_meas = s[_S.F_MEAS]

    F_fric = cmd[_C.FRIC_N]
    c_damp = cmd[_C.DAMP]
    k_spring = cmd[_C.SPRING_GAIN]
    F_off = cmd[_C.OFFSET_N]
    anchor = cmd[_C.ANCHOR_M]
    t0 = s[_S.T]

    # accelerometer: mean specific force over the whole control period (an integrating,
    # anti-aliased sample, as the sensor's own anti-alias filter gives); the hand torque
    # steps every period, so the lever's acceleration has a transient inside each period
    # and a point sample at the period's end reads it biased (issue 6: -7.6 % integrated
    # velocity at damping setting 0.033)
    acc_sum = 0.0
    for _ in range(n_loop):
        # --- faults: drive-side torque disturbance, at the outer step's middle ------
        t_dist = 0.0
        if p[_P.DIST_AMP] != 0.0:
            t_dist = p[_P.DIST_AMP] * math.sin(p[_P.DIST_W] * (t0 + (_ + 0.5) * dt_l))

        # --- sensors sampled at the outer-loop rate -------------------------------
        # load cell: mean of the last interval (the cell's anti-alias filter), read with
        # its gain and bias (faults), + noise
        f_true = p[_P.F_GAIN] * (t_cell_acc / r) + p[_P.F_BIAS]
        if noise_on:
            f_true += p[_P.F_NOISE] * noise_f[_]
            f_meas = _quantise(f_true, p[_P.F_QUANT])
        else:
            f_meas = f_true
        thm_meas = _quantise(N * th_d, p[_P.MENC_Q])
        om_raw = (thm_meas - thm_prev) / (N * dt_l)
        thm_prev = thm_meas
        om_est += p[_P.VEL_ALPHA] * (om_raw - om_est)
        th_meas = thm_meas / N

        # --- outer loop: model follower ------------------------------------------
        x_ref, v_ref, a_ref = model_follower_step(
            x_ref,
            v_ref,
            f_meas + F_off,
            k_spring,
            anchor,
            c_damp,
            F_fric,
            p[_P.M_REF],
            p[_P.PRELOAD],
            p[_P.GRADIENT],
            p[_P.DETENT],
            p[_P.HALF_TRAVEL],
            p[_P.K_MF_STOP],
            p[_P.C_MF_STOP],
            dt_l,
        )
        sx = x_ref / r
        if sx > 0.99:
            sx = 0.99
        elif sx < -0.99:
            sx = -0.99
        th_ref = math.asin(sx)
        cth = math.cos(th_ref)
        om_ref = v_ref / (r * cth)
        al_ref = a_ref / (r * cth)
        # the drive torque that makes the lever follow the model (Figure 4's reference)
        t_ref += (p[_P.J_DRIVE] * al_ref - r * f_meas) / N

        # --- inner loop: P position, PI velocity, realised-torque anti-windup -------
        v_cmd = om_ref + p[_P.KPOS] * (th_ref - th_meas)
        e_v = v_cmd - om_est
        t_u = p[_P.KV] * e_v + int_v
        t_max = p[_P.TMAX]
        t_cmd = t_u
        if t_cmd > t_max:
            t_cmd = t_max
            sat_t += 1.0
        elif t_cmd < -t_max:
            t_cmd = -t_max
            sat_t += 1.0
        int_v += dt_l * p[_P.KI_V] * (e_v + (t_cmd - t_u) / p[_P.KV])
        iq_ref = t_cmd / (N * 1.5 * poles * p[_P.PSI])
        imax = p[_P.IMAX]
        if iq_ref > imax:
            iq_ref = imax
        elif iq_ref < -imax:
            iq_ref = -imax

        # gravity torque on the lever (evaluated at the outer-loop rate)
        t_grav = lut(th_l, g_theta, g_torque)

        t_cell_acc = 0.0
        alpha_l_acc = 0.0
        # exact cos/sin of the electrical angle once per outer step, advanced by the exact
        # angle increment at each current step (see foc.rotate_small)
        th_e_true = poles * N * th_d
        ce = math.cos(th_e_true)
        se = math.sin(th_e_true)
        for _k in range(n_cur):
            # --- FOC: measure phase currents, transform with the measured angle ------
            th_e_meas = poles * _quantise(N * th_d, p[_P.MENC_Q])
            cm, sm = rotate_small(ce, se, th_e_meas - th_e_true)
            w_e = poles * N * om_d
            ia_, ib_ = inverse_park_cs(i_d, i_q, ce, se)
            pa, pb, pc = inverse_clarke(ia_, ib_)
            al, be = clarke(pa, pb, pc)
            id_m, iq_m = park_cs(al, be, cm, sm)
            u_d, u_q, int_d, int_q, sat = current_controller_step(
                id_m,
                iq_m,
                0.0,
                iq_ref,
                w_e,
                int_d,
                int_q,
                p[_P.KP_D],
                p[_P.KI_D],
                p[_P.KP_Q],
                p[_P.KI_Q],
                p[_P.LD],
                p[_P.LQ],
                p[_P.PSI],
                p[_P.UMAX],
                dt_c,
                p[_P.DECOUPLE] > 0.0,
            )
            if sat:
                sat_v += 1.0
            # inverter: controller-frame voltage -> stator -> true rotor frame
            ua, ub = inverse_park_cs(u_d, u_q, cm, sm)
            ud_p, uq_p = park_cs(ua, ub, ce, se)
            # --- PMSM: exact ZOH step ---------------------------------------------
            i_d0 = i_d
            i_q0 = i_q
            i_d, i_q = zoh_dq_step_e(
                i_d, i_q, ud_p, uq_p, w_e, p[_P.R], p[_P.LD], p[_P.LQ], p[_P.PSI], dt_c, p[_P.E_SH]
            )
            te = 0.5 * (
                electromagnetic_torque(i_d0, i_q0, poles, p[_P.PSI], p[_P.LD], p[_P.LQ])
                + electromagnetic_torque(i_d, i_q, poles, p[_P.PSI], p[_P.LD], p[_P.LQ])
            )
            # --- mechanics -----------------------------------------------------------
            if backlash:
                th_l, om_l, th_d, om_d, alpha_l, t_cell = backlash_step(
                    th_l,
                    om_l,
                    th_d,
                    om_d,
                    N * te + t_dist,
                    hand_torque,
                    t_grav,
                    p[_P.J_DRIVE],
                    p[_P.J_LEVER],
                    p[_P.C_HW] - p[_P.C_LEV],
                    p[_P.T_HW] - p[_P.T_LEV],
                    p[_P.C_LEV],
                    p[_P.T_LEV],
                    p[_P.K_GEAR],
                    p[_P.C_GEAR],
                    p[_P.HALF_BACKLASH],
                    p[_P.THETA_STOP],
                    p[_P.K_STOP],
                    p[_P.C_STOP],
                    dt_c,
                )
            else:
                th_l, om_l, alpha_l, t_cell = rigid_step(
                    th_l,
                    om_l,
                    N * te + t_dist,
                    hand_torque,
                    t_grav,
                    p[_P.J_TOTAL],
                    p[_P.J_LEVER],
                    p[_P.C_HW],
                    p[_P.T_HW],
                    p[_P.THETA_STOP],
                    p[_P.K_STOP],
                    p[_P.C_STOP],
                    dt_c,
                )
                th_d = th_l
                om_d = om_l
            t_cell_acc += t_cell
            alpha_l_acc += alpha_l
            th_e_new = poles * N * th_d
            ce, se = rotate_small(ce, se, th_e_new - th_e_true)
            th_e_true = th_e_new
        t_cell_acc /= n_cur
        alpha_l_acc /= n_cur
        acc_sum += r * alpha_l_acc + p[_P.G] * math.cos(p[_P.ELEV] + th_l)

    s[_S.T] += n_loop * dt_l
    s[_S.TH_L] = th_l
    s[_S.OM_L] = om_l
    s[_S.TH_D] = th_d
    s[_S.OM_D] = om_d
    s[_S.ID] = i_d
    s[_S.IQ] = i_q
    s[_S.INT_D] = int_d
    s[_S.INT_Q] = int_q
    s[_S.XREF] = x_ref
    s[_S.VREF] = v_ref
    s[_S.AREF] = a_ref
    s[_S.INT_V] = int_v
    s[_S.OM_EST] = om_est
    s[_S.THM_PREV] = thm_prev
    s[_S.TCELL] = t_cell_acc
    s[_S.ALPHA_L] = alpha_l_acc
    s[_S.UD] = u_d
    s[_S.UQ] = u_q
    s[_S.TE] = te
    s[_S.TCMD] = t_cmd
    s[_S.IQREF] = iq_ref
    s[_S.TREF] = t_ref / n_loop
    s[_S.SAT_V] = sat_v
    s[_S.SAT_T] = sat_t
    s[_S.HAND] = hand_torque
    s[_S.STUCK] = 1.0 if v_ref == 0.0 else 0.0
    s[_S.F_MEAS] = f_meas
    # reported measurements (end of period): hinge encoder, load cell, rate, accelerometer
    th_enc = _encoder_angle(th_l, p[_P.POS_OFF])
    s[_S.MEAS_TH] = _quantise(th_enc, p[_P.ENC_Q]) if noise_on else th_enc
    s[_S.MEAS_TQ] = f_meas * r
    s[_S.MEAS_RATE] = om_est
    acc = acc_sum / n_loop
    if noise_on:
        acc += p[_P.ACC_BIAS] + p[_P.ACC_NOISE] * noise_a
    s[_S.MEAS_ACC] = acc


@njit(cache=True, error_model="numpy", fastmath=False)
def emulator_run(s, p, g_theta, g_torque, cmd, hand_torque, noise_f, noise_a, rec_idx, out):
    """Run ``len(hand_torque)`` control periods with fixed commands, recording state slots.

    ``cmd`` is 2-D: one row for all periods, or one row per period. ``out[k, j]``
    receives ``s[rec_idx[j]]`` after period ``k``.
    """
    n = hand_torque.shape[0]
    per_period = cmd.shape[0] == n and n > 1
    for k in range(n):
        row = k if per_period else 0
        emulator_period(s, p, g_theta, g_torque, cmd[row], hand_torque[k], noise_f[k], noise_a[k])
        for j in range(rec_idx.shape[0]):
            out[k, j] = s[rec_idx[j]]


@njit(cache=True, error_model="numpy", fastmath=False)
def emulator_run_reference(s, p, g_theta, g_torque, cmd, hand_torque, noise_f, noise_a, rec_idx, out):
    """:func:`emulator_run` with the reference kernel (:func:`emulator_period_reference`)."""
    n = hand_torque.shape[0]
    per_period = cmd.shape[0] == n and n > 1
    for k in range(n):
        row = k if per_period else 0
        emulator_period_reference(s, p, g_theta, g_torque, cmd[row], hand_torque[k], noise_f[k], noise_a[k])
        for j in range(rec_idx.shape[0]):
            out[k, j] = s[rec_idx[j]]


#: the reported-measurement slots, in the order of Measurement's fields
_MEAS_SLOTS = ("MEAS_TH", "MEAS_TQ", "MEAS_RATE", "MEAS_ACC")


@dataclass(frozen=True)
class Trace:
    """A recorded emulator run: ``time_s`` and the named state slots as arrays."""

    time_s: np.ndarray
    signals: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


class EmulatorBackend:
    """The emulated CLS hardware, implementing :class:`hardware.backend.Backend`.

    Parameters
    ----------
    config:
        Hardware parameters; the spring profile and its travel are the constant settings.
        ``config.faults`` act in the kernel (load cell gain and bias, hinge-encoder offset,
        drive-side torque disturbance) except ``latency_ms``, which this class applies: the
        measurements :meth:`exchange` (and :meth:`run`, for its ``MEAS_*`` slots) return
        are those of :attr:`latency_periods` periods earlier, stamped with the time they
        arrive (``time_s`` is the current time: a reply carries no time stamp of its own);
        the first ones after :meth:`reset` repeat the reset measurement. :meth:`state`
        shows the undelayed slots. A loop that calls the kernel itself
        (:attr:`kernel_arrays`) cannot delay: check :attr:`supports_fused` first.
    rng:
        Random generator for sensor noise; ``reset(seed=...)`` replaces it.
    """

    _NOISE_BLOCK = 1024

    def __init__(self, config: EmulatorConfig | None = None, rng: np.random.Generator | None = None):
        self.config = config if config is not None else EmulatorConfig()
        self._p, self._g_theta, self._g_torque = pack_params(self.config)
        self._rng = rng if rng is not None else np.random.default_rng()
        self._s = np.zeros(S.size)
        self._cmd = np.zeros((1, C.size))
        r = self.config.lever.frp_radius_m
        self.control_period_s = 1.0 / self.config.rates.control_hz
        self.travel_rad = math.asin(self.config.profile.half_travel_m / r)
        self._n_loop = self.config.rates.n_loop
        self._noise_f = np.zeros((0, self._n_loop))
        self._noise_a = np.zeros(0)
        self._noise_i = 0
        self._last_cmd: Commands | None = None
        #: reply latency (faults.latency_ms) in whole control periods
        self.latency_periods = int(round(self.config.faults.latency_ms * 1e-3 / self.control_period_s))
        # measurements taken but not yet delivered, oldest first (latency_periods of them),
        # and the last one delivered
        self._pending: deque[Measurement] = deque()
        self._delivered: Measurement | None = None
        self.reset()

    # -- Backend -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, hinge_angle_rad: float | None = None) -> Measurement:
        """Put the lever at rest at ``hinge_angle_rad`` (default 0, mid travel), servo settled."""
        theta = 0.0 if hinge_angle_rad is None else float(hinge_angle_rad)
        stop = self._p[P.THETA_STOP]
        if not math.isfinite(theta) or abs(theta) > stop:
            raise ValueError(
                f"hinge_angle_rad must be finite and within the end stops +-{stop:.5f} rad, "
                f"got {hinge_angle_rad!r}"
            )
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._noise_f = np.zeros((0, self._n_loop))
        self._noise_a = np.zeros(0)
        self._noise_i = 0
        s = np.zeros(S.size)
        r = self.config.lever.frp_radius_m
        N = self._p[P.GEAR]
        s[S.TH_L] = s[S.TH_D] = theta
        s[S.XREF] = r * math.sin(theta)
        t_grav = float(np.interp(theta, self._g_theta, self._g_torque))
        # servo integrator pre-charged to hold gravity: start at rest, not with a sag
        s[S.INT_V] = -t_grav
        s[S.THM_PREV] = math.floor(N * theta / self._p[P.MENC_Q] + 0.5) * self._p[P.MENC_Q]
        s[S.TCELL] = t_grav
        # what the (possibly faulty) load cell and hinge encoder read at rest
        f_read = self._p[P.F_GAIN] * (t_grav / r) + self._p[P.F_BIAS]
        s[S.F_MEAS] = f_read
        s[S.MEAS_TH] = float(_encoder_angle(theta, self._p[P.POS_OFF]))
        s[S.MEAS_TQ] = f_read * r
        sen = self.config.sensors
        s[S.MEAS_ACC] = sen.gravity_mps2 * math.cos(self._p[P.ELEV] + theta) + (
            sen.accel_bias_mps2 if self.config.sensor_noise else 0.0
        )
        self._s = s
        self._last_cmd = None
        m = self._measurement()
        if self.latency_periods:
            self._pending = deque([m] * self.latency_periods)
            self._delivered = m
        return m

    def exchange(self, commands: Commands, hand_torque_Nm: float = 0.0) -> Measurement:
        """Apply ``commands`` and the hand torque for one control period."""
        self._load_commands(commands, hand_torque_Nm)
        nf, na = self._next_noise()
        emulator_period(
            self._s,
            self._p,
            self._g_theta,
            self._g_torque,
            self._cmd[0],
            float(hand_torque_Nm),
            nf,
            na,
        )
        if self.latency_periods:
            return self._delay(self._measurement())
        return self._measurement()

    @property
    def supports_fused(self) -> bool:
        """Whether a loop may call the kernel itself (:attr:`kernel_arrays`, :meth:`take_noise`)
        instead of :meth:`exchange`: not with a reply latency (``faults.latency_ms``), which
        only :meth:`exchange` and :meth:`run` apply."""
        return self.latency_periods == 0

    def close(self) -> None:
        pass

    # -- fast paths and introspection -----------------------------------------------
    def run(
        self,
        commands: Commands,
        hand_torque_Nm: np.ndarray | float,
        n_periods: int | None = None,
        record: tuple[str, ...] = ("MEAS_TH", "MEAS_TQ", "TH_L", "XREF", "TE", "TREF"),
    ) -> Trace:
        """Run many control periods with constant commands in one compiled call.

        ``hand_torque_Nm`` is a scalar (with ``n_periods``) or one value per period.
        """
        hand = np.asarray(hand_torque_Nm, dtype=float)
        if hand.ndim == 0:
            if n_periods is None:
                raise ValueError("give n_periods when hand_torque_Nm is a scalar")
            hand = np.full(int(n_periods), float(hand))
        if hand.ndim != 1 or not np.all(np.isfinite(hand)):
            raise ValueError("hand_torque_Nm must be a finite scalar or 1-D array")
        for name in record:
            if not hasattr(S, name):
                raise ValueError(f"unknown state slot {name!r}; valid: {S.names}")
        self._load_commands(commands, 0.0)
        n = hand.size
        nf = self._rng.uniform(-1.0, 1.0, (n, self._n_loop))
        na = self._rng.standard_normal(n)
        rec = tuple(record) + (_MEAS_SLOTS if self.latency_periods else ())
        idx = np.array([getattr(S, nm) for nm in rec], dtype=np.int64)
        out = np.empty((n, idx.size))
        t0 = self._s[S.T]
        emulator_run(self._s, self._p, self._g_theta, self._g_torque, self._cmd, hand, nf, na, idx, out)
        t = t0 + self.control_period_s * np.arange(1, n + 1)
        signals = {nm: out[:, j].copy() for j, nm in enumerate(record)}
        if self.latency_periods and n:
            signals.update(self._delay_run(t, out[:, len(record) :], record))
        return Trace(t, signals)

    def state(self) -> dict[str, float]:
        """All state slots by name (SI, hinge frame unless the name says FRP)."""
        return {nm: float(self._s[i]) for i, nm in enumerate(S.names)}

    def save_state(self) -> tuple:
        """A snapshot (state, random state, noise block) to branch runs from."""
        return (
            self._s.copy(),
            self._rng.bit_generator.state,
            self._noise_f.copy(),
            self._noise_a.copy(),
            self._noise_i,
            self._last_cmd,
            self._cmd.copy(),
            tuple(self._pending),
            self._delivered,
        )

    def restore_state(self, saved: tuple) -> None:
        """Return exactly to a :meth:`save_state` snapshot (same future for same inputs)."""
        s, rng_state, nf, na, ni, last, cmd, pending, delivered = saved
        self._s = s.copy()
        self._rng.bit_generator.state = rng_state
        self._noise_f, self._noise_a, self._noise_i = nf.copy(), na.copy(), ni
        self._last_cmd, self._cmd = last, cmd.copy()
        self._pending, self._delivered = deque(pending), delivered

    @property
    def params(self) -> np.ndarray:
        return self._p

    @property
    def gravity_table_hinge(self) -> tuple[np.ndarray, np.ndarray]:
        return self._g_theta, self._g_torque

    # -- internals --------------------------------------------------------------------
    def _load_commands(self, commands: Commands, hand_torque_Nm: float) -> None:
        if not isinstance(commands, Commands):
            raise TypeError(f"commands must be hardware.backend.Commands, got {type(commands).__name__}")
        if not isinstance(hand_torque_Nm, (int, float, np.floating)) or not math.isfinite(hand_torque_Nm):
            raise ValueError(f"hand_torque_Nm must be a finite number, got {hand_torque_Nm!r}")
        if commands is not self._last_cmd:
            commands.validate(self.travel_rad)
            command_vector(
                self._cmd[0],
                float(commands.friction_setting),
                float(commands.damping_numerator),
                float(commands.damping_denominator),
                float(commands.scale_percent),
                float(commands.force_offset_Nm),
                float(commands.trim_rad),
                bool(commands.move_back),
                *self.command_constants,
            )
            self._last_cmd = commands

    def take_noise(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Sensor noise for the next ``n`` periods, exactly as ``n`` calls of ``exchange``
        would consume it (for loops that call the kernel directly)."""
        parts_f, parts_a = [], []
        need = n
        while need > 0:
            if self._noise_i >= self._noise_a.size:
                self._noise_f = self._rng.uniform(-1.0, 1.0, (self._NOISE_BLOCK, self._n_loop))
                self._noise_a = self._rng.standard_normal(self._NOISE_BLOCK)
                self._noise_i = 0
            i = self._noise_i
            m = min(need, self._noise_a.size - i)
            parts_f.append(self._noise_f[i : i + m])
            parts_a.append(self._noise_a[i : i + m])
            self._noise_i += m
            need -= m
        if len(parts_f) == 1:
            return parts_f[0], parts_a[0]
        return np.concatenate(parts_f), np.concatenate(parts_a)

    def invalidate_command_cache(self) -> None:
        """Forget the last Commands object (after a loop wrote the command vector itself)."""
        self._last_cmd = None

    @property
    def command_constants(self) -> tuple[float, float, float]:
        """(FRP radius m, friction N per CLS unit, damping N s/m at setting 1): how this
        emulator turns Commands into its kernel inputs (:func:`command_vector`)."""
        fl = self.config.feel
        return self.config.lever.frp_radius_m, fl.friction_N_per_unit, fl.damping_base_Ns_per_mm * 1e3

    @property
    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(state, params, gravity angle, gravity torque, command row) for fused loops."""
        return self._s, self._p, self._g_theta, self._g_torque, self._cmd[0]

    def measurement(self) -> Measurement:
        """The latest measurement (what the last exchange returned)."""
        if self.latency_periods:
            assert self._delivered is not None
            return self._delivered
        return self._measurement()

    def _delay(self, now: Measurement) -> Measurement:
        """The measurement of ``latency_periods`` periods before ``now``, arriving now."""
        self._pending.append(now)
        old = self._pending.popleft()
        self._delivered = Measurement(
            time_s=now.time_s,
            hinge_angle_rad=old.hinge_angle_rad,
            hinge_torque_Nm=old.hinge_torque_Nm,
            hinge_rate_rad_s=old.hinge_rate_rad_s,
            accel_frp_mps2=old.accel_frp_mps2,
        )
        return self._delivered

    def _delay_run(self, t: np.ndarray, meas: np.ndarray, record: tuple[str, ...]) -> dict[str, np.ndarray]:
        """:meth:`run`'s ``MEAS_*`` columns (``meas``: one column per ``_MEAS_SLOTS``, as
        taken) as delivered with the latency; the pending measurements move on."""
        d = self.latency_periods
        n = t.size
        older = np.array(
            [
                [m.hinge_angle_rad, m.hinge_torque_Nm, m.hinge_rate_rad_s, m.accel_frp_mps2]
                for m in self._pending
            ]
        ).reshape(d, len(_MEAS_SLOTS))
        times = np.r_[[m.time_s for m in self._pending], t]
        seq = np.concatenate([older, meas])  # every measurement in the order taken
        delivered = seq[:n]
        self._pending = deque(
            Measurement(float(tk), *map(float, row)) for tk, row in zip(times[n:], seq[n:], strict=True)
        )
        last = delivered[-1]
        self._delivered = Measurement(float(self._s[S.T]), *map(float, last))
        return {nm: delivered[:, j].copy() for j, nm in enumerate(_MEAS_SLOTS) if nm in record}

    def _next_noise(self) -> tuple[np.ndarray, float]:
        if self._noise_i >= self._noise_a.size:
            self._noise_f = self._rng.uniform(-1.0, 1.0, (self._NOISE_BLOCK, self._n_loop))
            self._noise_a = self._rng.standard_normal(self._NOISE_BLOCK)
            self._noise_i = 0
        i = self._noise_i
        self._noise_i += 1
        return self._noise_f[i], float(self._noise_a[i])

    def _measurement(self) -> Measurement:
        s = self._s
        return Measurement(
            time_s=float(s[S.T]),
            hinge_angle_rad=float(s[S.MEAS_TH]),
            hinge_torque_Nm=float(s[S.MEAS_TQ]),
            hinge_rate_rad_s=float(s[S.MEAS_RATE]),
            accel_frp_mps2=float(s[S.MEAS_ACC]),
        )
