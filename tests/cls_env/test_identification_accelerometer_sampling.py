"""Accelerometer sampling: the root cause of the issue-6 bias at the highest damping.

The emulated CLS steps the hand force at the start of every control period (the scripted
hand is a zero-order hold); the lever's acceleration then has a transient inside each
period (the step first accelerates the lever, until the servo takes over). A **point
sample** of that acceleration (the emulator used to report the mean over the last
outer-loop step, 0.2 ms of the 1 ms period) misses part of each transient: it reads
``a - kappa dF/dt``. Integrated, that is a velocity error ``-kappa (F - F_0)``: with
``F ~ c v + m a`` a scale error ``kappa c`` (7.6 % at c = 0.44 N s/mm, 0.8 % at
0.049 N s/mm) and an apparent lag ``kappa m`` (~17 ms with the 100 kg model mass, which the
clock-offset estimator took for a -11..-13 ms offset). No offline processing can undo it
(the transient is aliased at the sensor); an **anti-aliased sample** (the mean specific
force over the period, as a MEMS accelerometer's own filter delivers) integrates exactly
to the velocity increment, and the cross-check then agrees with the CLS-only fit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cls_env.identification import accelerometer_cross_check
from cls_env.identification.experiments import stroke_reference

G = 9.80665
R = 0.5
ELEV = math.radians(20.0)
TS = 1e-3  # control period (CLS and accelerometer samples)
N_SUB = 20  # fine steps per period (the emulator's 20 kHz current loop)
C_HIGH = 14.64 / 0.033  # highest damping [N s/m]
M_MODEL = 100.0  # model-follower mass [kg]


def _acc_gravity(x_m):
    return G * np.cos(ELEV + np.arcsin(np.asarray(x_m) / R))


def _synthetic(seed, c=C_HIGH, m_eff=1.1, tau_s=2e-4):
    """CLS samples and two accelerometer samplings of the same lever.

    The manoeuvre is the damping data set's (velocity-plateau strokes of +-40 mm at 20-80
    mm/s, rests between them), the force ``c v + m a`` (hand on the model follower). Inside
    period k (from ``t_k - TS`` to ``t_k``) the acceleration is the smooth one plus a
    transient ``dF_k / m_eff * (exp(-tau / tau_s) - its period mean)``: zero mean over the
    period, so the velocity at the period ends is the smooth one. ``dF_k`` is the step of
    the (zero-order-hold) force at the start of the period.
    """
    rng = np.random.default_rng(seed)
    ref = stroke_reference([0.02, 0.04, 0.06, 0.08], 0.04, TS, ramp_s=0.8, pause_s=0.4)
    x, v, a = ref["position_m"], ref["velocity_m_per_s"], ref["acceleration_m_per_s2"]
    t = np.arange(1, x.size + 1) * TS
    force = c * v + M_MODEL * a
    f_meas = np.round((force + rng.uniform(-0.05, 0.05, t.size)) / 0.01) * 0.01
    x_meas = np.round(x / 1e-5) * 1e-5
    tau = (np.arange(N_SUB) + 0.5) * TS / N_SUB  # fine-step centres inside a period
    shape = np.exp(-tau / tau_s)
    shape -= shape.mean()
    dF = np.diff(np.r_[force[0], force])
    t_fine = (t[:, None] - TS) + tau[None, :]
    af = np.interp(t_fine, t, a)
    xf = np.interp(t_fine, t, x)
    specific = af + dF[:, None] / m_eff * shape[None, :] + _acc_gravity(xf)
    noise = 0.05 + 0.02 * rng.standard_normal(t.size)
    point = specific[:, -N_SUB // 5 :].mean(axis=1) + noise  # last outer-loop step (old emulator)
    mean = specific.mean(axis=1) + noise  # whole period (anti-aliased)
    return t, x_meas, f_meas, point, mean


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_point_sampled_accelerometer_is_biased_at_high_damping(seed):
    t, x, f, point, _ = _synthetic(seed)
    xt = np.linspace(-0.045, 0.045, 91)
    res = accelerometer_cross_check(t, x, f, t, point, (xt, _acc_gravity(xt)))
    # the velocity scale error kappa c and the apparent lag kappa m of the module notes
    assert res.damping_discrepancy > 0.05
    assert res.time_offset_s < -0.005


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("c", [C_HIGH, 14.64 / 0.3])
def test_period_mean_accelerometer_matches_the_cls_velocity(seed, c):
    t, x, f, _, mean = _synthetic(seed, c=c)
    xt = np.linspace(-0.045, 0.045, 91)
    res = accelerometer_cross_check(t, x, f, t, mean, (xt, _acc_gravity(xt)))
    assert res.damping_discrepancy < 0.02
    # the period mean belongs to the middle of the period: true offset -TS/2
    assert res.time_offset_s == pytest.approx(-TS / 2, abs=1.5e-3)


def test_emulator_accelerometer_integrates_to_the_lever_velocity():
    from cls_env.host import damping_fraction
    from hardware.backend import Commands
    from hardware.emulator import EmulatorBackend
    from hardware.params import EmulatorConfig

    cfg = EmulatorConfig(sensor_noise=False)
    be = EmulatorBackend(cfg)
    rest = be.reset(seed=0)  # at mid travel, the hinge reads the lever's gravity torque
    num, den = damping_fraction(0.033)
    cmd = Commands(
        friction_setting=0.0, damping_numerator=float(num), damping_denominator=float(den),
        scale_percent=0.0, force_offset_Nm=-rest.hinge_torque_Nm, trim_rad=0.0, move_back=False,
    )  # fmt: skip
    n = 5000
    tt = np.arange(n) * be.control_period_s
    hand_N = C_HIGH * 0.06 * np.sin(2 * np.pi * 0.4 * tt) * np.sin(np.pi * tt / tt[-1]) ** 2
    tr = be.run(cmd, hand_N * cfg.lever.frp_radius_m, record=("MEAS_ACC", "TH_L", "OM_L"))
    r = cfg.lever.frp_radius_m
    g = cfg.sensors.gravity_mps2 * np.cos(math.radians(cfg.lever.lever_elevation_deg) + tr["TH_L"])
    g_mid = 0.5 * (g + np.r_[g[0], g[:-1]])  # gravity over the period (trapezoid)
    v_int = np.cumsum(tr["MEAS_ACC"] - g_mid) * be.control_period_s
    v_true = r * tr["OM_L"]  # tangential velocity: what the z axis integrates
    peak = np.abs(v_true).max()
    assert peak > 0.03
    assert np.abs(v_int - v_true).max() < 0.01 * peak
