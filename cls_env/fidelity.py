"""Verdicts on a recorded run: force-feel conformance to the spec, rendering fidelity to the
identified parameters, vibration, workload and task performance.

Every verdict compares what was measured with a reference that does not come from the unit
under test (docs/verdicts.md): the **feel specification** (:class:`cls_env.feel_spec.FeelSpec`),
or, as the paper's Figure 22, the parameters **identified** from measurements of the unit
(``cls-env identify --json``). The recording is the env's, one row per control period
(:meth:`CLSCollectiveEnv.recorded_arrays`).

Force source
------------
The pilot's force is what the pilot applies at the grip: the synthetic pilot's own force
(``"grip"``, an instrumented grip, as a Part 60 force gauge), or the force injected over the
CLS2Sim link (``"injected"``: the same number, realised by the CLS's force offset). For a human
on real hardware nothing but the hinge load cell exists (``"load_cell"``): its reading minus
the estimated weight ``W(x)``; it also contains the lever's own inertia. The output says which.

Force error (spec conformance and rendering fidelity)
----------------------------------------------------
Per control period the required grip force at the measured position ``x``, velocity ``v``
and acceleration ``a`` is (:mod:`cls_env.feel_spec`)::

    F_ref = s * spring(x - trim) + c v + F_d sign(v) + m a - W(x) - F_offset

with ``s`` the commanded profile scale (0 while the spring is released), the detent a stiff
spring (preload / half-width, 16 N/mm by default) -- not a band --, ``W`` the gravity profile
the host estimated from its trim ramps and ``F_offset`` the host's anti-gravity command (the
weight is felt with the spring engaged and compensated while released; ``weight = "none"``
drops both). The friction is set-valued at rest (``|v|`` below the rest speed): any force
within ``+-F_d``, so the error there is ``max(|e| - F_d, 0)``.

Filters. Acceleration cannot be taken by differencing (differentiated velocity noise times
100 kg is tens of newtons), so every force term -- the pilot's force, the spring, friction and
weight terms (evaluated on the raw signals first), the velocity and the offset -- passes
through one causal 2nd-order Butterworth low-pass ``H`` at 3 Hz (ten times the feel's natural
frequency, exact ZOH discretisation), and ``a`` is the exact derivative of ``H v``. Both sides
see the same linear ``H``, so ``H F_pilot - H F_ref = H (F_pilot - F_ref)``: only feel errors
below the corner remain. What the filter hides above 3 Hz the vibration check judges.

* **breakout start**: the first sample after the CLS has initialised at which the pilot's
  (filtered) force reaches the spec's breakout (preload), or the spring is released. The
  paper compares "from the breakout force on".
* **judged samples**: from the breakout start on, with a fresh measurement and the lever inside
  the spec's travel less 2 mm (the CLS's own travel limits act beyond). The **maximum** is over
  all judged samples; the **mean** over the judged samples in which the lever moves (filtered
  speed at or above the rest speed): there every term of the feel is exercised. Samples at rest
  carry the set-valued friction and would dilute the mean with zeros; they are judged by the
  maximum only. Samples before the breakout are not judged at all.
* **engaged time**: judged time with the lever beyond the detent or the spring released.
* **status**: ``"insufficient"`` if the engaged time is below ``min(min_engaged_s,
  min_engaged_fraction x duration)`` of the spec (5 s or 20 % of the run) or nothing moved;
  else ``"pass"`` if mean <= the spec's mean limit (0.5 N) and max <= its max limit (2 N);
  else ``"fail"``.

* **timing**: a unit whose replies arrive late (a reply latency) shows the motion later than
  the grip force that caused it; compared sample by sample, a 15 ms skew already reads as a
  feel error (the 100 kg mass makes the force a steep function of time). So the grip force is
  first delayed by the **measurement lag** (:func:`measurement_lag`: the shift that best
  aligns the load cell's rate of change with the grip force's, found without any feel model,
  so a wrong mass or spring cannot hide in it), and the lag itself is judged against Part
  60's transport-delay limit for Levels C and D (100 ms): ``measurement_lag_ms``,
  ``measurement_lag_status``. The healthy emulator shows 1 ms (one control period).

*Spec conformance* (``reference: "spec"``) uses the spec's spring, damping map, mass, friction
and weight mode. *Rendering fidelity* (``reference: "identified"``) uses the identified damping,
friction, mass and gravity profile (:func:`identified_feel`), the spring and tolerances of the
spec (identification does not give a spring).

Vibration
---------
The synthetic pilots are force sources: a buzzing or limit-cycling loader shows in the lever's
motion, not in the grip force. The check takes what the CLS's sensors see: the FRP
accelerometer minus the acceleration the pilot's force explains (grip force / spec mass),
band-passed 5-50 Hz (4th-order Butterworth, zero phase), rms over the run from 1 s after the
CLS initialised: ``vibration_rms_mps2``, and ``vibration_rms_N`` = that times the spec mass.
``"pass"`` if at most the spec's ``vibration_limit_mps2`` (three times the healthy emulated
unit's maximum over 10 seeds, :data:`cls_env.feel_spec.VIBRATION_LIMIT_MPS2`); ``"unavailable"``
without an accelerometer (CLS2Sim reports none).

Workload proxies
----------------
rms grip force and rms grip-force rate (the grip force sampled at the agent rate, where the
hand acts), rms lever rate and lever travel per second, number of trim-beep uses (rising
edges of the trim moving or frozen by a beep while the spring is active) and FTR uses
(rising edges of ``ftr_active``), and the time any height standard is outside its desired
limit (from the task's scoring).

JSON
----
:meth:`RunMetrics.as_json` gives the top-level ``force_error_mean_N``, ``force_error_max_N``,
``force_error_status`` (spec conformance, ``reference: "spec"``), ``rendering_fidelity`` (an
object with the same keys and ``reference: "identified"``, or null), ``vibration_rms_mps2``,
``vibration_rms_N``, ``vibration_status`` and ``force_source``. No NaN: a figure that cannot
be computed is null (with ``force_error_status: "insufficient"``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import signal
from scipy.linalg import expm

from .feel_spec import FeelSpec
from .jsonsafe import finite_or_none
from .tasks import TaskScore

__all__ = [
    "FORCE_ERROR_MEAN_LIMIT_N",
    "FORCE_ERROR_MAX_LIMIT_N",
    "FORCE_SOURCES",
    "ForceError",
    "Vibration",
    "Workload",
    "RunMetrics",
    "feel_lowpass",
    "force_comparison",
    "force_error",
    "vibration",
    "identified_feel",
    "measurement_lag",
    "workload",
    "performance",
    "evaluate_run",
    "finite_or_none",
]

#: the paper's acceptance of the force error (the nominal spec's default limits), N
FORCE_ERROR_MEAN_LIMIT_N = 0.5
FORCE_ERROR_MAX_LIMIT_N = 2.0
#: where the pilot's force comes from (module docstring)
FORCE_SOURCES = ("grip", "injected", "load_cell")
#: the comparison filter's corner (module docstring), Hz
CORNER_HZ = 3.0
#: the vibration check's band, Hz
VIBRATION_BAND_HZ = (5.0, 50.0)
#: the travel margin inside which samples are judged, m
_TRAVEL_MARGIN_M = 2e-3


@dataclass(frozen=True)
class ForceError:
    """Force error of a run against one reference (module docstring).

    Attributes
    ----------
    mean_N, max_N : float
        Mean over the moving judged samples and maximum over all judged samples [N] (NaN if
        none).
    status : str
        ``"pass"``, ``"fail"`` or ``"insufficient"``.
    reference : str
        ``"spec"`` or ``"identified"``.
    force_source : str
        ``"grip"``, ``"injected"`` or ``"load_cell"``.
    breakout_time_s, max_time_s : float
        Start of the comparison and time of the maximum [s] (NaN if none).
    engaged_s, required_engaged_s : float
        Judged time beyond the detent or released, and the time needed for a verdict [s].
    judged_s, mean_s : float
        Time of the judged samples and of those in the mean [s].
    mean_limit_N, max_limit_N : float
        The limits applied (the spec's).
    note : str
        How the reference was made (e.g. the identified damping's origin).
    """

    mean_N: float
    max_N: float
    status: str
    reference: str
    force_source: str
    breakout_time_s: float
    max_time_s: float
    engaged_s: float
    required_engaged_s: float
    judged_s: float
    mean_s: float
    mean_limit_N: float = FORCE_ERROR_MEAN_LIMIT_N
    max_limit_N: float = FORCE_ERROR_MAX_LIMIT_N
    note: str = ""

    @property
    def passed(self) -> bool:
        return self.status == "pass"

    def as_json(self) -> dict[str, Any]:
        return finite_or_none(
            {
                "force_error_mean_N": self.mean_N,
                "force_error_max_N": self.max_N,
                "force_error_status": self.status,
                "reference": self.reference,
                "force_source": self.force_source,
                "breakout_time_s": self.breakout_time_s,
                "max_time_s": self.max_time_s,
                "engaged_s": self.engaged_s,
                "required_engaged_s": self.required_engaged_s,
                "judged_s": self.judged_s,
                "mean_s": self.mean_s,
                "mean_limit_N": self.mean_limit_N,
                "max_limit_N": self.max_limit_N,
                "note": self.note,
            }
        )


@dataclass(frozen=True)
class Vibration:
    """The vibration check of a run (module docstring)."""

    rms_mps2: float
    rms_N: float
    limit_mps2: float
    status: str
    window_s: float

    def as_json(self) -> dict[str, Any]:
        return finite_or_none(
            {
                "vibration_rms_mps2": self.rms_mps2,
                "vibration_rms_N": self.rms_N,
                "vibration_limit_mps2": self.limit_mps2,
                "vibration_status": self.status,
                "vibration_window_s": self.window_s,
            }
        )


@dataclass(frozen=True)
class Workload:
    """Workload proxies of a run (module docstring); rates per second of run time."""

    grip_force_rms_N: float
    grip_force_rate_rms_N_per_s: float
    lever_rate_rms_mps: float
    lever_travel_per_s_mps: float
    trim_beep_uses: int
    ftr_uses: int
    time_outside_desired_s: float


@dataclass(frozen=True)
class RunMetrics:
    """Everything judged about one run."""

    force_error: ForceError
    workload: Workload
    score: TaskScore | None
    duration_s: float
    vibration: Vibration | None = None
    rendering: ForceError | None = None
    #: how much later the measurements arrived than the grip force (:func:`measurement_lag`)
    measurement_lag_s: float = 0.0

    @property
    def lag_status(self) -> str:
        """``"pass"`` if the measurement lag is within Part 60's 100 ms, else ``"fail"``."""
        return "pass" if self.measurement_lag_s <= MEASUREMENT_LAG_LIMIT_S + 1e-9 else "fail"

    @property
    def performance(self) -> str:
        """Overall task grade in lower case (``desired``/``adequate``/``inadequate``), or ``"n/a"``."""
        return self.score.overall.name.lower() if self.score is not None else "n/a"

    @property
    def passed(self) -> bool:
        """Spec conformance, vibration (if measured) and rendering fidelity (if judged) pass."""
        ok = self.force_error.passed
        if self.vibration is not None and self.vibration.status != "unavailable":
            ok = ok and self.vibration.status == "pass"
        if self.rendering is not None:
            ok = ok and self.rendering.passed
        return ok and self.lag_status == "pass"

    def as_json(self) -> dict[str, Any]:
        """The verdict keys of the module docstring (JSON-ready, no NaN)."""
        fe = self.force_error.as_json()
        out: dict[str, Any] = {
            "force_error_mean_N": fe["force_error_mean_N"],
            "force_error_max_N": fe["force_error_max_N"],
            "force_error_status": fe["force_error_status"],
            "reference": "spec",
            "force_source": self.force_error.force_source,
            "force_error": fe,
            "rendering_fidelity": self.rendering.as_json() if self.rendering is not None else None,
        }
        vib = (
            self.vibration.as_json()
            if self.vibration is not None
            else Vibration(math.nan, math.nan, math.nan, "unavailable", 0.0).as_json()
        )
        out.update(vib)
        out["measurement_lag_ms"] = round(self.measurement_lag_s * 1e3, 3)
        out["measurement_lag_limit_ms"] = MEASUREMENT_LAG_LIMIT_S * 1e3
        out["measurement_lag_status"] = self.lag_status
        return out

    def as_row(self) -> dict[str, Any]:
        """A flat dict of scalars (one CSV row)."""
        fe = self.force_error
        row: dict[str, Any] = {
            "force_error_mean_N": fe.mean_N,
            "force_error_max_N": fe.max_N,
            "force_error_status": fe.status,
            "force_source": fe.force_source,
            "breakout_time_s": fe.breakout_time_s,
            "engaged_s": fe.engaged_s,
        }
        r = self.rendering
        row["rendering_mean_N"] = r.mean_N if r is not None else math.nan
        row["rendering_max_N"] = r.max_N if r is not None else math.nan
        row["rendering_status"] = r.status if r is not None else "not judged"
        v = self.vibration
        row["vibration_rms_mps2"] = v.rms_mps2 if v is not None else math.nan
        row["vibration_status"] = v.status if v is not None else "unavailable"
        row["measurement_lag_ms"] = self.measurement_lag_s * 1e3
        row.update(asdict(self.workload))
        row["performance"] = self.performance
        row["complete"] = bool(self.score.complete) if self.score is not None else False
        if self.score is not None:
            for q, sr in self.score.standards.items():
                row[f"{q}_value_{sr.unit}"] = sr.value
                row[f"{q}_grade"] = sr.grade.name.lower()
        row["duration_s"] = self.duration_s
        return row


def _arrays(rec: Mapping[str, np.ndarray], names: tuple[str, ...]) -> dict[str, np.ndarray]:
    missing = [n for n in names if n not in rec]
    if missing:
        raise ValueError(
            f"recording is missing {missing}; pass env.unwrapped.recorded_arrays() of a run made with record=True"
        )
    out = {n: np.asarray(rec[n], dtype=float) for n in names}
    n0 = out[names[0]].shape
    for n, a in out.items():
        if a.ndim != 1 or a.shape != n0:
            raise ValueError(f"recording array {n!r} has shape {a.shape}; expected 1-D like time_s {n0}")
    if n0[0] < 2:
        raise ValueError(f"recording needs at least 2 samples, got {n0[0]}")
    t = out["time_s"]
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        raise ValueError("recording time_s must be finite and strictly increasing")
    return out


def _durations(t: np.ndarray) -> np.ndarray:
    return np.diff(t, prepend=t[0] - (t[1] - t[0]))


def feel_lowpass(u: np.ndarray, dt_s: float, corner_hz: float = CORNER_HZ) -> tuple[np.ndarray, np.ndarray]:
    """The comparison filter ``H`` (module docstring) along the last axis of ``u``.

    A 2nd-order Butterworth low-pass, discretised exactly (zero-order hold) at ``dt_s``, started
    in steady state at the first sample; the output of sample k includes sample k's input.
    Returns ``(H u, d/dt H u)``.
    """
    if not (dt_s > 0 and 0 < corner_hz < 0.25 / dt_s):
        raise ValueError(f"need dt_s > 0 and 0 < corner_hz < 0.25 / dt_s, got {dt_s}, {corner_hz}")
    w = 2.0 * math.pi * corner_hz
    A = np.array([[0.0, 1.0], [-w * w, -math.sqrt(2.0) * w]])
    B = np.array([[0.0], [w * w]])
    M = expm(np.block([[A, B], [np.zeros((1, 3))]]) * dt_s)
    Phi, Gam = M[:2, :2], M[:2, 2:]
    u = np.asarray(u, dtype=float)
    out = []
    for row in (0, 1):
        # output after the update: z (zI - Phi)^-1 Gam, i.e. (n1 + n2 z^-1) / (1 + d1 z^-1 + d2 z^-2)
        num, den = signal.ss2tf(Phi, Gam, np.eye(2)[row : row + 1], np.zeros((1, 1)))
        b, a = num[0, 1:], den
        zi = signal.lfilter_zi(b, a)
        zi_u = zi * u[..., :1] if u.ndim > 1 else zi * u[0]
        y, _ = signal.lfilter(b, a, u, axis=-1, zi=zi_u)
        out.append(y)
    return out[0], out[1]


_COMPARE = (
    "time_s",
    "position_frp_m",
    "velocity_measured_frp_mps",
    "trim_position_frp_m",
    "force_offset_N",
    "scale_percent",
    "move_back",
    "spring_released",
    "initialised",
)


def _pilot_force(rec: Mapping[str, np.ndarray], force_source: str, gravity_table) -> np.ndarray:
    if force_source not in FORCE_SOURCES:
        raise ValueError(f"force_source must be one of {list(FORCE_SOURCES)}, got {force_source!r}")
    if force_source == "load_cell":
        a = _arrays(rec, ("time_s", "force_frp_N", "position_frp_m"))
        gx, gG = gravity_table
        return a["force_frp_N"] - np.interp(a["position_frp_m"], gx, gG)
    return _arrays(rec, ("time_s", "grip_force_applied_N"))["grip_force_applied_N"]


def _check_table(gravity_table) -> tuple[np.ndarray, np.ndarray]:
    try:
        gx, gG = (np.asarray(v, dtype=float) for v in gravity_table)
    except (TypeError, ValueError):
        raise ValueError("gravity_table must be (positions_m, forces_N)") from None
    if (
        gx.ndim != 1
        or gx.shape != gG.shape
        or gx.size < 2
        or np.any(np.diff(gx) <= 0)
        or not np.all(np.isfinite(gG))
    ):
        raise ValueError(
            "gravity_table must be (positions_m, forces_N): 1-D, equal lengths >= 2, increasing positions"
        )
    return gx, gG


#: the longest reply lag looked for, s
MAX_LAG_S = 1.0
#: Part 60's transport delay limit for Levels C and D: the measurement lag a verdict accepts, s
MEASUREMENT_LAG_LIMIT_S = 0.1


def measurement_lag(rec: Mapping[str, np.ndarray], max_lag_s: float = MAX_LAG_S) -> float:
    """How much later the measurements arrive than the grip force was applied [s].

    The grip force and the hinge load cell see the same hand: the lag is the shift (0 to
    ``max_lag_s``, whole control periods) that best aligns the load cell's rate of change with
    the grip force's (cross-correlation). It uses no feel model, so a wrong mass, spring or
    damping cannot hide in it. 0 where there is no grip force or no load-cell reading.
    """
    if "force_frp_N" not in rec or "grip_force_applied_N" not in rec:
        return 0.0
    a = _arrays(rec, ("time_s", "force_frp_N", "grip_force_applied_N"))
    t = a["time_s"]
    dt = float(np.median(np.diff(t)))
    g = np.diff(a["grip_force_applied_N"])
    f = np.diff(a["force_frp_N"])
    if not (np.all(np.isfinite(f)) and np.any(g != 0.0)):
        return 0.0
    n = g.size
    nmax = min(int(round(max_lag_s / dt)), n - 1)
    size = 1 << int(np.ceil(np.log2(2 * n)))
    xc = np.fft.irfft(np.fft.rfft(f, size) * np.conj(np.fft.rfft(g, size)), size)[: nmax + 1]
    return float(np.argmax(xc)) * dt


def force_comparison(
    rec: Mapping[str, np.ndarray],
    spec: FeelSpec,
    *,
    damping_setting: float,
    gravity_table: tuple[Any, Any],
    force_source: str = "grip",
    corner_hz: float = CORNER_HZ,
    lag_s: float | None = None,
) -> dict[str, np.ndarray]:
    """The filtered pilot force and the reference of ``spec`` per sample (module docstring).

    A grip force (``"grip"``, ``"injected"``) is first delayed by the measurement lag
    (:func:`measurement_lag`, or ``lag_s``) so that it meets the measurements it caused: a unit
    whose replies arrive late is judged on its feel, and its lag by the timing check.

    Returns arrays ``time_s``, ``pilot_N`` (``H F_pilot``), ``reference_N`` (``H F_ref``),
    ``band_N`` (the set-valued friction's half-width through ``H``), ``error_N`` (band-aware
    absolute error), ``velocity_mps`` (``H v``) and ``acceleration_mps2``, and ``lag_s``.
    """
    if not isinstance(spec, FeelSpec):
        raise ValueError(f"spec must be a FeelSpec, got {type(spec).__name__}")
    gx, gG = _check_table(gravity_table)
    a = _arrays(rec, _COMPARE)
    f_pilot = _pilot_force(rec, force_source, (gx, gG))
    t = a["time_s"]
    dt = float(np.median(np.diff(t)))
    if force_source == "load_cell":
        lag_s = 0.0  # the load cell shares the measurements' clock
    elif lag_s is None:
        lag_s = measurement_lag(rec)
    k = int(round(lag_s / dt))
    if k > 0:
        f_pilot = np.r_[np.full(k, f_pilot[0]), f_pilot[:-k]]
    x = a["position_frp_m"]
    v_raw = a["velocity_measured_frp_mps"]
    if not np.all(np.isfinite(v_raw)):
        v_raw = np.r_[0.0, np.diff(x) / dt]  # a backend without a rate: backward difference
    gain = a["scale_percent"] / 100.0 * (a["move_back"] > 0.5)
    spring = gain * spec.spring_N(x - a["trim_position_frp_m"])
    rest = np.abs(v_raw) < spec.rest_speed_mps
    fric_c = np.where(rest, 0.0, np.sign(v_raw) * spec.friction_N)
    fric_b = np.where(rest, spec.friction_N, 0.0)
    if spec.weight == "drive_model":
        weight = np.interp(x, gx, gG) + a["force_offset_N"]
    else:
        weight = np.zeros_like(x)
    u = np.vstack([f_pilot, spring, fric_c, fric_b, weight, v_raw])
    y, dy = feel_lowpass(u, dt, corner_hz)
    c = spec.damping_Ns_per_m(damping_setting)
    v_f, a_f = y[5], dy[5]
    ref = y[1] + y[2] + c * v_f + spec.mass_kg * a_f - y[4]
    band = np.maximum(y[3], 0.0)
    err = np.maximum(np.abs(y[0] - ref) - band, 0.0)
    return {
        "time_s": t,
        "pilot_N": y[0],
        "reference_N": ref,
        "band_N": band,
        "error_N": err,
        "velocity_mps": v_f,
        "acceleration_mps2": a_f,
        "lag_s": np.float64(k * dt),
    }


def force_error(
    rec: Mapping[str, np.ndarray],
    spec: FeelSpec,
    *,
    damping_setting: float,
    gravity_table: tuple[Any, Any],
    force_source: str = "grip",
    reference: str = "spec",
    note: str = "",
    lag_s: float | None = None,
) -> ForceError:
    """The force error of a run against ``spec`` (module docstring).

    Parameters
    ----------
    rec : mapping of str to ndarray
        A recording (``env.unwrapped.recorded_arrays()``), per control period.
    spec : FeelSpec
        The reference feel and the limits (for rendering fidelity: :func:`identified_feel`).
    damping_setting : float
        The CLS damping setting the host commanded (the spec's damping map is read there).
    gravity_table : (positions_m, forces_N)
        The weight profile ``W`` the host estimated from its trim ramps (the env's
        ``gravity_table``); for rendering fidelity the identified one.
    force_source : str
        ``"grip"``, ``"injected"`` or ``"load_cell"`` (module docstring).
    reference, note : str
        Labels carried into the result.
    lag_s : float, optional
        The measurement lag to align the grip force by (default: :func:`measurement_lag`).
    """
    cmp = force_comparison(
        rec, spec, damping_setting=damping_setting, gravity_table=gravity_table, force_source=force_source,
        lag_s=lag_s,
    )  # fmt: skip
    a = _arrays(rec, _COMPARE)
    t = a["time_s"]
    dur = _durations(t)
    run_s = float(t[-1] - t[0] + dur[0])
    required = min(spec.min_engaged_s, spec.min_engaged_fraction * run_s)
    released = a["spring_released"] > 0.5
    init = a["initialised"] > 0.5
    fresh = (
        np.asarray(rec["measurement_fresh"], float) > 0.5
        if "measurement_fresh" in rec
        else np.ones_like(init)
    )
    broke = init & (released | (np.abs(cmp["pilot_N"]) >= spec.preload_N))
    limits = (spec.force_error_mean_limit_N, spec.force_error_max_limit_N)
    if not np.any(broke):
        return ForceError(
            math.nan, math.nan, "insufficient", reference, force_source, math.nan, math.nan, 0.0, required,
            0.0, 0.0, *limits, note or "no breakout: the pilot never reached the breakout force",
        )  # fmt: skip
    i0 = int(np.argmax(broke))
    after = np.arange(t.size) >= i0
    x = a["position_frp_m"]
    judged = after & fresh & init & (np.abs(x) <= spec.half_travel_m - _TRAVEL_MARGIN_M)
    moving = judged & (np.abs(cmp["velocity_mps"]) >= spec.rest_speed_mps)
    beyond = np.abs(x - a["trim_position_frp_m"]) > spec.detent_half_width_m
    engaged_s = float(np.sum(dur[judged & (released | beyond)]))
    e = cmp["error_N"]
    mx = float(np.max(e[judged])) if np.any(judged) else math.nan
    t_mx = float(t[judged][np.argmax(e[judged])]) if np.any(judged) else math.nan
    mean = float(np.mean(e[moving])) if np.any(moving) else math.nan
    if engaged_s < required or not np.any(moving):
        status = "insufficient"
    elif mean <= limits[0] and mx <= limits[1]:
        status = "pass"
    else:
        status = "fail"
    return ForceError(
        mean, mx, status, reference, force_source, float(t[i0]), t_mx, engaged_s, required,
        float(np.sum(dur[judged])), float(np.sum(dur[moving])), *limits, note,
    )  # fmt: skip


def vibration(
    rec: Mapping[str, np.ndarray], spec: FeelSpec, *, force_source: str = "grip", gravity_table=None
) -> Vibration:
    """The vibration check of a run (module docstring)."""
    if "accelerometer_frp_mps2" not in rec:
        return Vibration(math.nan, math.nan, spec.vibration_limit_mps2, "unavailable", 0.0)
    a = _arrays(rec, ("time_s", "accelerometer_frp_mps2", "initialised"))
    acc = a["accelerometer_frp_mps2"]
    t = a["time_s"]
    if not np.all(np.isfinite(acc)):
        return Vibration(math.nan, math.nan, spec.vibration_limit_mps2, "unavailable", 0.0)
    table = gravity_table if gravity_table is not None else (np.array([-1.0, 1.0]), np.zeros(2))
    f = _pilot_force(rec, force_source, _check_table(table))
    dt = float(np.median(np.diff(t)))
    lo, hi = VIBRATION_BAND_HZ
    if hi >= 0.5 / dt:
        raise ValueError(f"the vibration band needs a control rate above {2 * hi:g} Hz, got {1 / dt:g} Hz")
    init = a["initialised"] > 0.5
    window = np.zeros(t.size, bool)
    if np.any(init):
        window = t >= t[int(np.argmax(init))] + 1.0
    n = int(np.sum(window))
    if n < int(1.0 / dt):  # under a second to judge
        return Vibration(math.nan, math.nan, spec.vibration_limit_mps2, "insufficient", n * dt)
    sos = signal.butter(4, [lo, hi], btype="bandpass", fs=1.0 / dt, output="sos")
    r = signal.sosfiltfilt(sos, acc - f / spec.mass_kg)
    rms = float(np.sqrt(np.mean(r[window] ** 2)))
    status = "pass" if rms <= spec.vibration_limit_mps2 else "fail"
    return Vibration(rms, rms * spec.mass_kg, spec.vibration_limit_mps2, status, n * dt)


def _finite(row: Mapping[str, Any], key: str) -> float:
    v = row.get(key)
    return (
        float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else math.nan
    )


def identified_feel(
    identified: Mapping[str, Any],
    spec: FeelSpec,
    damping_setting: float,
    friction_setting: float,
    *,
    where: str = "identification",
) -> tuple[FeelSpec, tuple[np.ndarray, np.ndarray], str]:
    """The reference of rendering fidelity from ``cls-env identify --json`` output.

    Damping: the least-squares estimate at ``damping_setting`` if it was identified; a setting
    between identified ones is interpolated on the damping map ``c = b / setting`` (``b`` the
    least-squares fit over the identified settings); a setting outside them is refused. Friction:
    the least-squares dynamic friction, scaled from the identified friction setting to
    ``friction_setting`` (CLS units; the setting is proportional to the friction). Mass: the
    middle of the set-membership interval (mean over the settings; the paper gives no
    least-squares mass), else the dynamic data set's least squares. Gravity: the identified profile. The spring and every tolerance
    are the spec's. Truth columns (``*_true_*``, an emulator's) are never read.

    Returns ``(feel, gravity_table, note)``; raises ValueError naming ``where`` and the key.
    """
    if not isinstance(identified, Mapping) or "rows" not in identified:
        raise ValueError(f"{where}: not the JSON of cls-env identify (no 'rows')")
    rows = [r for r in identified["rows"] if isinstance(r, Mapping)]
    pts = [(_finite(r, "damping_setting"), _finite(r, "c_ls_Ns_per_mm")) for r in rows]
    pts = [(s, c) for s, c in pts if math.isfinite(s) and math.isfinite(c) and s > 0 and c > 0]
    if not pts:
        raise ValueError(f"{where}: no row has a damping_setting and a c_ls_Ns_per_mm estimate")
    settings = sorted(s for s, _ in pts)
    exact = [c for s, c in pts if abs(s - damping_setting) <= 1e-9 * max(1.0, s)]
    if exact:
        c_mm = exact[0]
        notes = [f"damping identified at setting {damping_setting:g}"]
    elif settings[0] <= damping_setting <= settings[-1]:
        inv = np.array([1.0 / s for s, _ in pts])
        cs = np.array([c for _, c in pts])
        b = float(np.sum(cs * inv) / np.sum(inv * inv))
        c_mm = b / damping_setting
        notes = [f"damping interpolated on the map c = {b:.5g} N s/mm / setting (identified at {settings})"]
    else:
        raise ValueError(
            f"{where}: damping setting {damping_setting:g} lies outside the identified settings {settings}; "
            f"rendering fidelity is refused there (identify at that setting, or fly one in "
            f"[{settings[0]:g}, {settings[-1]:g}])"
        )
    fr = identified.get("friction") or {}
    f_ls, f_set = _finite(fr, "friction_ls_N"), _finite(fr, "friction_setting")
    if not (math.isfinite(f_ls) and math.isfinite(f_set) and f_set > 0):
        raise ValueError(f"{where}: 'friction' needs friction_ls_N and friction_setting > 0")
    friction = max(f_ls * friction_setting / f_set, 0.0)
    # the mass as the paper gives it: the set-membership interval (its Table 1 has no LS mass)
    mids = [0.5 * (_finite(r, "m_min_Ns2_per_mm") + _finite(r, "m_max_Ns2_per_mm")) for r in rows]
    mids = [m for m in mids if math.isfinite(m) and m > 0]
    m_ls = [_finite(r, "m_ls_Ns2_per_mm") for r in rows]
    m_ls = [m for m in m_ls if math.isfinite(m) and m > 0]
    if mids:
        mass = float(np.mean(mids)) * 1e3
        notes.append("mass: the middle of the set-membership interval")
    elif m_ls:
        mass = float(np.mean(m_ls)) * 1e3
        notes.append("mass: the dynamic least squares (no set-membership interval)")
    else:
        raise ValueError(f"{where}: no mass estimate (m_min/m_max or m_ls_Ns2_per_mm) in any row")
    g = identified.get("gravity") or {}
    try:
        table = _check_table((g["position_m"], g["force_N"]))
    except (KeyError, TypeError, ValueError):
        raise ValueError(
            f"{where}: 'gravity' needs position_m and force_N lists (increasing positions)"
        ) from None
    feel = spec.replace(
        name=f"identified ({spec.name} spring)",
        damping_Ns_per_mm_at_setting_1=c_mm * damping_setting,
        friction_N=friction,
        mass_kg=mass,
        source=f"{where}: " + "; ".join(notes),
    )
    return feel, table, "; ".join(notes)


def workload(
    rec: Mapping[str, np.ndarray], agent_hz: float = 100.0, score: TaskScore | None = None
) -> Workload:
    """Workload proxies of a recorded run (module docstring).

    Parameters
    ----------
    rec : mapping of str to ndarray
        A recording, per control period.
    agent_hz : float
        The rate at which the hand acts [Hz]; the grip force is sampled there for its rate.
    score : TaskScore, optional
        The task score, for the time outside the desired limits.
    """
    names = ("time_s", "grip_force_applied_N", "position_frp_m", "velocity_frp_mps", "trim_position_frp_m")
    names += ("spring_released", "ftr_active", "trim_frozen", "initialised")
    a = _arrays(rec, names)
    if not (math.isfinite(agent_hz) and agent_hz > 0):
        raise ValueError(f"agent_hz must be > 0, got {agent_hz!r}")
    t = a["time_s"]
    dt = float(np.median(np.diff(t)))
    run_s = float(t[-1] - t[0] + dt)
    step = max(int(round(1.0 / (agent_hz * dt))), 1)
    g = a["grip_force_applied_N"][step - 1 :: step]
    g_rate = np.diff(g) * agent_hz if g.size > 1 else np.zeros(1)
    x = a["position_frp_m"]
    active = (a["initialised"] > 0.5) & (a["spring_released"] < 0.5)
    trim_moves = np.r_[False, np.abs(np.diff(a["trim_position_frp_m"])) > 1e-9]
    beeping = active & (trim_moves | (a["trim_frozen"] > 0.5))
    beeping &= np.r_[False, active[:-1]]  # the first active sample's trim step is the release's
    ftr = a["ftr_active"] > 0.5
    outside = score.time_outside_desired_s if score is not None else math.nan
    return Workload(
        grip_force_rms_N=float(np.sqrt(np.mean(g**2))),
        grip_force_rate_rms_N_per_s=float(np.sqrt(np.mean(g_rate**2))),
        lever_rate_rms_mps=float(np.sqrt(np.mean(a["velocity_frp_mps"] ** 2))),
        lever_travel_per_s_mps=float(np.sum(np.abs(np.diff(x))) / run_s),
        trim_beep_uses=int(np.sum(beeping & ~np.r_[False, beeping[:-1]])),
        ftr_uses=int(np.sum(ftr & ~np.r_[False, ftr[:-1]])),
        time_outside_desired_s=float(outside),
    )


def performance(rec: Mapping[str, np.ndarray], task: Any, agent_hz: float = 100.0) -> TaskScore:
    """The task's score (:meth:`cls_env.tasks.Task.score`) of the recorded height.

    The height is scored at the agent rate (every ``1/agent_hz``, ending on the last
    control period); the horizontal path and heading are flown by the scripted autopilot
    and are not scored here (``not_evaluated``).
    """
    a = _arrays(rec, ("time_s", "aircraft_height_m"))
    t = a["time_s"]
    dt = float(np.median(np.diff(t)))
    step = max(int(round(1.0 / (agent_hz * dt))), 1)
    sel = slice((t.size - 1) % step, None, step)
    return task.score(t[sel], a["aircraft_height_m"][sel])


def evaluate_run(
    rec: Mapping[str, np.ndarray],
    task: Any = None,
    *,
    spec: FeelSpec,
    damping_setting: float,
    gravity_table: tuple[Any, Any],
    agent_hz: float = 100.0,
    force_source: str = "grip",
    identified: Mapping[str, Any] | None = None,
    friction_setting: float | None = None,
    identified_source: str = "identification",
) -> RunMetrics:
    """Every verdict on one recorded run (module docstring).

    ``identified`` (``cls-env identify --json`` output) adds rendering fidelity; it needs the
    host's ``friction_setting`` (CLS units). ``task`` adds the performance grade.
    """
    score = performance(rec, task, agent_hz) if task is not None else None
    lag = measurement_lag(rec) if force_source != "load_cell" else 0.0
    fe = force_error(
        rec, spec, damping_setting=damping_setting, gravity_table=gravity_table, force_source=force_source,
        lag_s=lag,
    )  # fmt: skip
    rendering = None
    if identified is not None:
        if friction_setting is None:
            raise ValueError("rendering fidelity needs the host's friction_setting (CLS units)")
        feel, table, note = identified_feel(
            identified, spec, damping_setting, friction_setting, where=identified_source
        )
        rendering = force_error(
            rec, feel, damping_setting=damping_setting, gravity_table=table, force_source=force_source,
            reference="identified", note=note, lag_s=lag,
        )  # fmt: skip
    vib = vibration(rec, spec, force_source=force_source, gravity_table=gravity_table)
    wl = workload(rec, agent_hz, score)
    t = np.asarray(rec["time_s"], dtype=float)
    return RunMetrics(fe, wl, score, float(t[-1]), vib, rendering, lag)
