"""Accelerometer cross-check of the damping and friction estimates.

Paper, section "Experimental set-up and parameters estimation" (Figures 13-15): a 3-axis
accelerometer at the FRP, z axis along the force direction d2. Its signal is median
filtered (impulsive noise, peaks preserved) and low-pass filtered, synchronised with the
CLS samples, the gravity component on z (a function of the FRP position) is subtracted,
the result is integrated to velocity with a cumulative trapezoid, and the least squares of
(2) is repeated with that velocity. The paper finds at most 10 % discrepancy with the
CLS-only estimates.

Choices made here
-----------------
* Low-pass: Butterworth, applied forwards and backwards (``sosfiltfilt``): zero phase,
  so the filter adds no lag between acceleration and the CLS force.
* Synchronisation: accelerometer samples are interpolated (``np.interp``) at the CLS time
  stamps. A constant clock offset can be estimated by cross-correlating the
  accelerometer with the CLS acceleration (second Savitzky-Golay derivative of the
  position), with parabolic refinement of the peak; the estimate is iterated with the
  gravity subtraction (which itself needs the offset) until it stops moving.
* Drift removal: integration turns the bias (and the low-frequency noise) into a drift.
  It is removed by a **piecewise-linear detrend anchored where the CLS velocity is close
  to zero** (the reversal points and rests of the manoeuvre): at each such cluster the
  drift is taken as the mean of ``v_acc - v_cls`` and interpolated linearly in between.
  Near ``v = 0`` the CLS velocity is accurate in absolute terms, so the anchors use very
  little CLS information; between anchors the velocity is the accelerometer's own. A
  high-pass filter was not chosen because it would distort the slow (0.2-1 Hz) manoeuvre
  itself; a single linear detrend would leave the random-walk part of the drift.

Sampling requirement (issue 6)
------------------------------
The integration assumes that ``sum(a_k) * Ts`` is the velocity change, i.e. each sample is
the **mean specific force over its sample interval** (what an accelerometer's own
anti-alias filter delivers). A point sample is not enough when the acceleration has a
transient inside each interval: a hand force that steps at every control period (the
scripted, zero-order-hold hand on the emulator) first accelerates the lever alone until
the servo takes over, and a sample over the end of the period reads ``a - kappa dF/dt``.
Integrated, that is a velocity error ``-kappa (F - F_0)``; with ``F ~ c v + m a`` a
velocity scale error ``kappa c`` (damping overestimated by it, 7-10 % at the highest
damping on the emulator when it sampled the last outer-loop step only) and an apparent lag
``kappa m`` (~17 ms with the 100 kg model mass: the clock-offset estimate came out
-11..-14 ms although the clocks agree). The transient is aliased at the sensor, so no
filtering here can undo it; see tests/cls_env/test_identification_accelerometer_sampling.py.
A period-mean sample belongs to the middle of its period: the estimated offset is then
``-Ts/2`` (-0.5 ms at 1 kHz), not a bias.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.signal import butter, correlate, medfilt, savgol_filter, sosfiltfilt

from .least_squares import (
    DEFAULT_V_THRESHOLD_M_PER_S,
    GravityProfile,
    LeastSquaresResult,
    _as_1d,
    fit_damping_friction,
    gravity_force,
    velocity_from_position,
)

__all__ = [
    "AccelerometerCrossCheck",
    "accelerometer_cross_check",
    "estimate_time_offset",
    "filter_acceleration",
    "remove_drift",
    "synchronise",
]

AccelGravity = Callable[[np.ndarray], np.ndarray] | tuple[np.ndarray, np.ndarray] | None
"""Gravity component on the accelerometer z axis [m/s^2] vs FRP position [m]."""


def _check_times(name: str, t: np.ndarray) -> np.ndarray:
    t = _as_1d(name, t)
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError(f"{name} must be strictly increasing with at least 2 samples")
    return t


def filter_acceleration(
    acc_m_per_s2: np.ndarray, Ts_s: float, median_kernel: int = 5, cutoff_Hz: float = 10.0, order: int = 4
) -> np.ndarray:
    """Median filter then zero-phase Butterworth low-pass (paper, Figure 13).

    Parameters
    ----------
    acc_m_per_s2 : ndarray, shape (n,)
        Raw z acceleration [m/s^2] at a constant sample time.
    Ts_s : float
        Accelerometer sample time [s].
    median_kernel : int
        Odd median-filter length [samples].
    cutoff_Hz, order : float, int
        Low-pass cut-off [Hz] (below Nyquist) and Butterworth order.
    """
    a = _as_1d("acc_m_per_s2", acc_m_per_s2)
    if not np.isfinite(Ts_s) or Ts_s <= 0:
        raise ValueError(f"Ts_s must be a finite positive sample time in s, got {Ts_s}")
    if median_kernel < 1 or median_kernel % 2 == 0:
        raise ValueError(f"median_kernel must be an odd positive integer, got {median_kernel}")
    if not 0 < cutoff_Hz < 0.5 / Ts_s:
        raise ValueError(f"cutoff_Hz must be in (0, {0.5 / Ts_s} Hz), got {cutoff_Hz}")
    sos = butter(order, cutoff_Hz, fs=1.0 / Ts_s, output="sos")
    if a.size <= 3 * (2 * sos.shape[0] + 1):
        raise ValueError(f"too few samples ({a.size}) for a zero-phase order-{order} filter")
    return sosfiltfilt(sos, medfilt(a, median_kernel))


def synchronise(
    t_acc_s: np.ndarray, acc_m_per_s2: np.ndarray, t_cls_s: np.ndarray, offset_s: float = 0.0
) -> np.ndarray:
    """Accelerometer values at the CLS time stamps, ``t_true = t_acc + offset_s``."""
    t_acc = _check_times("t_acc_s", t_acc_s)
    a = _as_1d("acc_m_per_s2", acc_m_per_s2)
    t_cls = _check_times("t_cls_s", t_cls_s)
    if a.shape != t_acc.shape:
        raise ValueError(f"acc_m_per_s2 and t_acc_s must have equal lengths, got {a.size} and {t_acc.size}")
    return np.interp(t_cls, t_acc + offset_s, a)


def estimate_time_offset(
    t_acc_s: np.ndarray,
    acc_m_per_s2: np.ndarray,
    t_cls_s: np.ndarray,
    acc_cls_m_per_s2: np.ndarray,
    max_lag_s: float = 0.1,
) -> float:
    """Constant clock offset [s] by cross-correlation (``t_true = t_acc + offset``).

    The accelerometer is interpolated on the (uniform) CLS grid, both signals have their
    mean removed, and the lag of the cross-correlation peak within ``+-max_lag_s`` is
    refined by a parabola through the three best samples.
    """
    t_cls = _check_times("t_cls_s", t_cls_s)
    ref = _as_1d("acc_cls_m_per_s2", acc_cls_m_per_s2)
    if ref.shape != t_cls.shape:
        raise ValueError("acc_cls_m_per_s2 must have the length of t_cls_s")
    dt = float(np.median(np.diff(t_cls)))
    lag_n = int(np.ceil(max_lag_s / dt))
    if lag_n < 1 or 2 * lag_n >= t_cls.size:
        raise ValueError(f"max_lag_s = {max_lag_s} s must span >= 1 sample and less than half the record")
    a = synchronise(t_acc_s, acc_m_per_s2, t_cls)
    a = a - a.mean()
    r = ref - ref.mean()
    core = slice(lag_n, t_cls.size - lag_n)
    lags = np.arange(-lag_n, lag_n + 1)
    # corr(L) = sum_t r(t) a(t + L); the accelerometer shows at t + L what happened at t.
    # By FFT: a loop of BLAS dot products is as fast but thrashes threads on a busy machine.
    corr = correlate(a, r[core], mode="valid", method="fft")
    i = int(np.argmax(corr))
    frac = 0.0
    if 0 < i < lags.size - 1:
        y0, y1, y2 = corr[i - 1], corr[i], corr[i + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den != 0 else 0.0
    # a(t + L) matches r(t): the accelerometer stamp t + L belongs to true time t
    return float(-(lags[i] + frac) * dt)


def remove_drift(
    t_s: np.ndarray,
    v_raw_m_per_s: np.ndarray,
    v_ref_m_per_s: np.ndarray,
    anchor_threshold_m_per_s: float = 5e-3,
) -> np.ndarray:
    """Piecewise-linear drift removal anchored where the reference velocity is ~0.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Time stamps [s].
    v_raw_m_per_s : ndarray, shape (n,)
        Integrated accelerometer velocity [m/s] (with drift).
    v_ref_m_per_s : ndarray, shape (n,)
        CLS velocity [m/s]; only its samples with ``|v| < anchor_threshold`` are used.

    Returns
    -------
    ndarray
        ``v_raw - drift`` [m/s]. Before the first and after the last anchor the drift is
        extrapolated with the slope of the end segment (less reliable: the cross-check
        only uses the anchored span).
    """
    t = _check_times("t_s", t_s)
    v = _as_1d("v_raw_m_per_s", v_raw_m_per_s)
    ref = _as_1d("v_ref_m_per_s", v_ref_m_per_s)
    if not (v.shape == ref.shape == t.shape):
        raise ValueError("t_s, v_raw_m_per_s and v_ref_m_per_s must have equal lengths")
    slow = np.abs(ref) < anchor_threshold_m_per_s
    if not np.any(slow):
        raise ValueError(
            f"no sample with |v_cls| < {anchor_threshold_m_per_s} m/s: the drift "
            f"cannot be anchored (the manoeuvre needs reversals or rests)"
        )
    idx = np.flatnonzero(slow)
    breaks = np.flatnonzero(np.diff(idx) > 1) + 1
    clusters = np.split(idx, breaks)
    ta = np.array([t[c].mean() for c in clusters])
    da = np.array([(v[c] - ref[c]).mean() for c in clusters])
    drift = np.interp(t, ta, da)
    if ta.size >= 2:  # continue the end segments' slopes instead of holding the value
        before, after = t < ta[0], t > ta[-1]
        drift[before] = da[0] + (t[before] - ta[0]) * (da[1] - da[0]) / (ta[1] - ta[0])
        drift[after] = da[-1] + (t[after] - ta[-1]) * (da[-1] - da[-2]) / (ta[-1] - ta[-2])
    return v - drift


@dataclass(frozen=True)
class AccelerometerCrossCheck:
    """Result of :func:`accelerometer_cross_check`.

    Attributes
    ----------
    cls_only, accelerometer : LeastSquaresResult
        Joint LS of (2) with CLS-derived and with accelerometer-derived velocity, both on
        the samples between the first and the last drift anchor.
    velocity_cls_m_per_s, velocity_acc_m_per_s : ndarray
        The two velocities at the CLS time stamps [m/s].
    time_offset_s : float
        Clock offset used (estimated or given).
    damping_discrepancy, friction_discrepancy : float
        ``|acc - cls| / |cls|`` (fractions; the paper reports at most 0.10).
    """

    cls_only: LeastSquaresResult
    accelerometer: LeastSquaresResult
    velocity_cls_m_per_s: np.ndarray
    velocity_acc_m_per_s: np.ndarray
    time_offset_s: float
    damping_discrepancy: float
    friction_discrepancy: float


def accelerometer_cross_check(
    t_cls_s: np.ndarray,
    position_m: np.ndarray,
    force_N: np.ndarray,
    t_acc_s: np.ndarray,
    acc_z_m_per_s2: np.ndarray,
    acc_gravity: AccelGravity = None,
    force_gravity: GravityProfile = None,
    *,
    time_offset_s: float | None = None,
    max_lag_s: float = 0.1,
    median_kernel: int = 5,
    cutoff_Hz: float = 10.0,
    velocity_window_s: float = 0.051,
    v_threshold_m_per_s: float = DEFAULT_V_THRESHOLD_M_PER_S,
    anchor_threshold_m_per_s: float = 5e-3,
) -> AccelerometerCrossCheck:
    """Repeat the LS of (2) with accelerometer-derived velocity; compare with CLS-only.

    Parameters
    ----------
    t_cls_s, position_m, force_N : ndarray, shape (n,)
        CLS time stamps [s] (uniform), FRP position [m] and force [N].
    t_acc_s, acc_z_m_per_s2 : ndarray, shape (n_a,)
        Accelerometer time stamps [s] (its own clock, uniform) and z acceleration [m/s^2].
    acc_gravity : callable or (x_m, a_m_per_s2) table, optional
        Gravity component on z as a function of FRP position, subtracted after
        synchronisation.
    force_gravity : callable or (x_m, G_N) table, optional
        Gravity profile of the force (subtracted in both fits).
    time_offset_s : float, optional
        Known clock offset; if None it is estimated by cross-correlation within
        ``+-max_lag_s``.
    """
    t_cls = _check_times("t_cls_s", t_cls_s)
    x = _as_1d("position_m", position_m)
    f = _as_1d("force_N", force_N)
    t_acc = _check_times("t_acc_s", t_acc_s)
    a_raw = _as_1d("acc_z_m_per_s2", acc_z_m_per_s2)
    if not (x.shape == f.shape == t_cls.shape):
        raise ValueError("t_cls_s, position_m and force_N must have equal lengths")
    if a_raw.shape != t_acc.shape:
        raise ValueError("t_acc_s and acc_z_m_per_s2 must have equal lengths")
    ts_cls = float(np.median(np.diff(t_cls)))
    ts_acc = float(np.median(np.diff(t_acc)))
    v_cls = velocity_from_position(x, ts_cls, velocity_window_s)
    a_f = filter_acceleration(a_raw, ts_acc, median_kernel, cutoff_Hz)

    def gravity_free(offset: float) -> np.ndarray:
        a_sync = synchronise(t_acc, a_f, t_cls, offset)
        return a_sync - gravity_force(acc_gravity, x)

    if time_offset_s is None:
        n_win = int(round(2 * velocity_window_s / ts_cls)) | 1
        a_cls = savgol_filter(x, max(n_win, 5), 2, deriv=2, delta=ts_cls, mode="interp")
        # The gravity component is subtracted at the CLS position of the *assumed* time, so
        # a wrong offset leaves a residual ~ dG/dx * v * error in quadrature with the
        # acceleration, which shifts the correlation peak: iterate to the fixed point.
        time_offset_s = 0.0
        for _ in range(5):
            step = estimate_time_offset(t_cls, gravity_free(time_offset_s), t_cls, a_cls, max_lag_s)
            time_offset_s += step
            if abs(step) < 0.05 * ts_cls:
                break
    a = gravity_free(float(time_offset_s))
    v_raw = cumulative_trapezoid(a, t_cls, initial=0.0)
    v_acc = remove_drift(t_cls, v_raw, v_cls, anchor_threshold_m_per_s)
    # both fits on the anchored span (outside it the drift is extrapolated)
    anchored = np.flatnonzero(np.abs(v_cls) < anchor_threshold_m_per_s)
    span = slice(anchored[0], anchored[-1] + 1)
    cls = fit_damping_friction(f[span], v_cls[span], x[span], force_gravity, v_threshold_m_per_s)
    acc = fit_damping_friction(f[span], v_acc[span], x[span], force_gravity, v_threshold_m_per_s)
    return AccelerometerCrossCheck(
        cls_only=cls,
        accelerometer=acc,
        velocity_cls_m_per_s=v_cls,
        velocity_acc_m_per_s=v_acc,
        time_offset_s=float(time_offset_s),
        damping_discrepancy=abs(acc.damping_N_s_per_m - cls.damping_N_s_per_m) / abs(cls.damping_N_s_per_m),
        friction_discrepancy=abs(acc.friction_N - cls.friction_N) / abs(cls.friction_N),
    )
