"""XV-15 tiltrotor in helicopter mode, hover: the heave axis driven by the collective lever.

The model is the linear heave derivative model of docs/parameters.md §4 (height ``h`` and climb rate
``w`` both up positive)::

    ẇ = Z_w (w − w_g) + Z_θ0 (θ0_f − θ0_trim)
    ḣ = w
    θ̇0_f = (θ0(t − τ) − θ0_f) / τ_i

``θ0`` is the blade collective commanded by the lever (full lever travel ↔
``collective_travel_deg`` of blade pitch, linear), ``τ`` a pure transport delay, ``τ_i`` the
first-order inflow lag of the rotor and ``w_g`` the vertical gust velocity (up positive): the
heave damping acts on the climb rate relative to the air mass, so an updraft ``w_g > 0`` lifts
the aircraft (Padfield, *Helicopter Flight Dynamics*, 2nd ed., §3.2 and §5.3, the
heave-damping/collective-sensitivity model of hover).

Sources of the defaults (docs/parameters.md §4): momentum/blade-element estimate for the XV-15
(|Z_w| ≈ 0.19 1/s, Z_θ0 ≈ 3.5 ft/s² = 1.07 m/s² per degree, inflow lag ≈ 0.05 s); flight
identification on other rotorcraft (OH-58D Z_w = −0.41 1/s with 0.079 s delay, Lynx
Z_w = −0.29 1/s); chosen default Z_w = −0.25 1/s, pure delay 0.08 s. The step response of
``w`` to collective is then first order with T = 4 s and an equivalent delay ≈ 0.13 s, inside
the ADS-33E-PRF Level 1 heave boundary (T ≤ 5 s, delay ≤ 0.2 s).

Ground (docs/parameters.md §4, "lift-off needs thrust above weight"): ``h ≥ 0``. On the ground
(``h = 0``, ``w = 0``) the aircraft stays down unless the net heave acceleration is upward.
Touchdown is inelastic (the undercarriage is not modelled): ``h`` and ``w`` are set to zero
and the sink rate at touchdown is recorded in the state for tasks that judge landings.

Discretisation
--------------
The system is linear, so each step uses the exact zero-order-hold discretisation at ``dt``
(matrix exponential, computed once by :meth:`HeaveParams.to_array`). A delay that is not a
whole number of steps, ``τ = (n + ε) dt``, is discretised exactly as well: over one step the
delayed input is the sample ``n + 1`` steps old for the first ``ε dt`` and the sample ``n``
steps old for the rest (Franklin, Powell & Workman, *Digital Control of Dynamic Systems*,
3rd ed., §4.3.4, "systems with delay"). Only the ground contact is nonlinear; it is applied
after the linear update.

Compiled step
-------------
:func:`heave_step` is a numba ``@njit(cache=True)`` function on flat float64 arrays, for the
fused 1 kHz loop. Layouts (module-level index constants):

state (``STATE_SIZE`` = 7, float64)
    ``S_THETA_LAG`` lagged blade collective minus trim [deg];
    ``S_W`` climb rate [m/s]; ``S_H`` height [m];
    ``S_ON_GROUND`` 1.0 on the ground, 0.0 airborne;
    ``S_BUF_IDX`` next write index of the delay ring buffer (a whole number);
    ``S_TOUCHDOWN_SINK_MPS`` sink rate at the last touchdown [m/s, positive down], 0 if none;
    ``S_THETA_CMD`` blade collective commanded at the last step, minus trim [deg].

delay buffer (float64, length ``int(p[P_DELAY_STEPS]) + 2``)
    ring buffer of commanded blade collective minus trim [deg], one entry per step.

parameter vector ``p`` (``P_SIZE`` = 25, float64, from :meth:`HeaveParams.to_array`)
    ``P_DT`` step [s]; ``P_Z_W`` [1/s]; ``P_Z_THETA`` [m/s² per deg];
    ``P_TRAVEL_DEG`` blade collective for full lever travel [deg];
    ``P_TRIM_FRACTION`` lever fraction at hover trim [-];
    ``P_DELAY_STEPS`` whole steps ``n`` of the delay; ``P_DELAY_FRACTION`` the rest ``ε``;
    ``P_PHI`` … ``P_PHI + 8`` the 3×3 transition matrix, row-major, state order
    (θ_lag, w, h); ``P_G_OLD``, ``P_G_NEW``, ``P_G_GUST`` (3 each) the input vectors of the
    older delayed sample, the newer delayed sample and the gust velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.linalg import expm

from hardware.fastcall import FastCall
from hardware.noalloc import njit_noalloc

__all__ = [
    "HeaveParams",
    "HeaveModel",
    "HeaveArrays",
    "heave_step",
    "heave_row",
    "heave_reset",
    "make_delay_buffer",
    "STATE_SIZE",
    "S_THETA_LAG",
    "S_W",
    "S_H",
    "S_ON_GROUND",
    "S_BUF_IDX",
    "S_TOUCHDOWN_SINK_MPS",
    "S_THETA_CMD",
    "P_SIZE",
    "P_DT",
    "P_Z_W",
    "P_Z_THETA",
    "P_TRAVEL_DEG",
    "P_TRIM_FRACTION",
    "P_DELAY_STEPS",
    "P_DELAY_FRACTION",
    "P_PHI",
    "P_G_OLD",
    "P_G_NEW",
    "P_G_GUST",
]

# State layout (see module docstring).
S_THETA_LAG = 0
S_W = 1
S_H = 2
S_ON_GROUND = 3
S_BUF_IDX = 4
S_TOUCHDOWN_SINK_MPS = 5
S_THETA_CMD = 6
STATE_SIZE = 7

# Parameter-vector layout (see module docstring).
P_DT = 0
P_Z_W = 1
P_Z_THETA = 2
P_TRAVEL_DEG = 3
P_TRIM_FRACTION = 4
P_DELAY_STEPS = 5
P_DELAY_FRACTION = 6
P_PHI = 7
P_G_OLD = 16
P_G_NEW = 19
P_G_GUST = 22
P_SIZE = 25

# A delay within this many steps of a whole number is treated as whole: float round-off in
# τ/dt (0.08/0.001 = 79.99999999999999) must not create a spurious fractional part.
_DELAY_SNAP_STEPS = 1e-9


def _check_finite(name: str, value: float, expected: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} is not finite; expected {expected}")
    return value


@dataclass(frozen=True)
class HeaveParams:
    """Heave-axis parameters of the XV-15 in hover (docs/parameters.md §4).

    Attributes
    ----------
    z_w_per_s : float
        Heave damping Z_w [1/s], negative. Default −0.25 1/s (chosen, docs/parameters.md §4: between
        the XV-15 momentum estimate −0.19 1/s and the flight-identified OH-58D −0.41 1/s and
        Lynx −0.29 1/s), so the climb-rate time constant is 1/|Z_w| = 4 s.
    z_theta0_mps2_per_deg : float
        Collective sensitivity Z_θ0 [m/s² per degree of blade collective], positive (more
        collective climbs). Default 1.07 m/s²/deg (3.5 ft/s²/deg, docs/parameters.md §4, momentum /
        blade-element estimate for the XV-15).
    pure_delay_s : float
        Transport delay τ of the collective path [s], ≥ 0. Default 0.08 s (docs/parameters.md §4; cf.
        the 0.079 s identified for the OH-58D).
    inflow_lag_s : float
        First-order inflow time constant τ_i on the collective input [s], > 0. Default
        0.05 s (docs/parameters.md §4).
    collective_travel_deg : float
        Blade collective for the full lever travel [deg], > 0; the map is linear. Default 17°
        (chosen, docs/parameters.md §4).
    trim_collective_fraction : float
        Lever fraction (0 = fully down, 1 = fully up) at which the aircraft holds hover, in
        (0, 1). Default 0.5 (chosen). θ0_trim = this × ``collective_travel_deg``; the blade
        pitch at the lower stop does not enter the linear model.
    """

    z_w_per_s: float = -0.25
    z_theta0_mps2_per_deg: float = 1.07
    pure_delay_s: float = 0.08
    inflow_lag_s: float = 0.05
    collective_travel_deg: float = 17.0
    trim_collective_fraction: float = 0.5

    def __post_init__(self) -> None:
        z_w = _check_finite("z_w_per_s", self.z_w_per_s, "a negative heave damping in 1/s")
        if z_w >= 0.0:
            raise ValueError(
                f"z_w_per_s = {z_w} must be negative (a hovering rotor damps heave); expected e.g. -0.25 1/s"
            )
        z_t = _check_finite("z_theta0_mps2_per_deg", self.z_theta0_mps2_per_deg, "a positive sensitivity")
        if z_t <= 0.0:
            raise ValueError(
                f"z_theta0_mps2_per_deg = {z_t} must be positive (more collective climbs); "
                "expected e.g. 1.07 m/s² per degree"
            )
        tau = _check_finite("pure_delay_s", self.pure_delay_s, "a delay >= 0 s")
        if tau < 0.0:
            raise ValueError(f"pure_delay_s = {tau} must be >= 0 s")
        lag = _check_finite("inflow_lag_s", self.inflow_lag_s, "a time constant > 0 s")
        if lag <= 0.0:
            raise ValueError(
                f"inflow_lag_s = {lag} must be > 0 s (use a small value such as 1e-4 s to "
                "make the lag negligible)"
            )
        travel = _check_finite("collective_travel_deg", self.collective_travel_deg, "> 0 deg")
        if travel <= 0.0:
            raise ValueError(f"collective_travel_deg = {travel} must be > 0 deg")
        trim = _check_finite(
            "trim_collective_fraction", self.trim_collective_fraction, "a fraction in (0, 1)"
        )
        if not 0.0 < trim < 1.0:
            raise ValueError(
                f"trim_collective_fraction = {trim} must lie strictly between 0 (lever down) and 1 (lever up)"
            )

    @property
    def time_constant_s(self) -> float:
        """Climb-rate time constant 1/|Z_w| [s]."""
        return -1.0 / self.z_w_per_s

    @property
    def heave_sensitivity_mps2_per_fraction(self) -> float:
        """Steady heave acceleration per unit lever fraction, Z_θ0 × travel [m/s²]."""
        return self.z_theta0_mps2_per_deg * self.collective_travel_deg

    @property
    def steady_climb_mps_per_fraction(self) -> float:
        """Steady climb rate per unit lever fraction, Z_θ0 × travel / |Z_w| [m/s].

        At fly-by-wire (100 mm travel) with the defaults: 1.07 × 17 / 0.25 / 100 ≈ 0.73 m/s
        per mm of lever (docs/parameters.md §4, "≈ 0.7 m/s per mm").
        """
        return self.heave_sensitivity_mps2_per_fraction / -self.z_w_per_s

    def continuous_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time matrices with the delayed blade collective as input.

        Returns
        -------
        A : ndarray, shape (3, 3)
            State order (θ_lag − θ_trim [deg], w [m/s], h [m]).
        B : ndarray, shape (3, 2)
            Inputs (delayed blade collective − θ_trim [deg], gust velocity w_g [m/s]).
        """
        lag = self.inflow_lag_s
        a = np.array(
            [
                [-1.0 / lag, 0.0, 0.0],
                [self.z_theta0_mps2_per_deg, self.z_w_per_s, 0.0],
                [0.0, 1.0, 0.0],
            ]
        )
        b = np.array([[1.0 / lag, 0.0], [0.0, -self.z_w_per_s], [0.0, 0.0]])
        return a, b

    def to_array(self, dt_s: float) -> np.ndarray:
        """Build the parameter vector of :func:`heave_step`, discretised exactly at ``dt_s``.

        Parameters
        ----------
        dt_s : float
            Step [s], > 0 (the control period, 1 ms by default in the env).

        Returns
        -------
        ndarray, shape (P_SIZE,)
            Layout in the module docstring.
        """
        dt = _check_finite("dt_s", dt_s, "a step > 0 s")
        if dt <= 0.0:
            raise ValueError(f"dt_s = {dt} must be > 0 s (e.g. 1e-3 for the 1 kHz loop)")
        steps = self.pure_delay_s / dt
        n = math.floor(steps + _DELAY_SNAP_STEPS)
        eps = steps - n
        if eps < _DELAY_SNAP_STEPS:
            eps = 0.0
        a, b = self.continuous_matrices()
        phi, gam_new_full = _zoh(a, b, dt)
        # Fractional delay: the older sample acts for eps·dt, the newer for (1 − eps)·dt.
        phi_rest, gam_new = _zoh(a, b[:, :1], (1.0 - eps) * dt)
        _, gam_old_head = _zoh(a, b[:, :1], eps * dt)
        gam_old = phi_rest @ gam_old_head
        p = np.zeros(P_SIZE)
        p[P_DT] = dt
        p[P_Z_W] = self.z_w_per_s
        p[P_Z_THETA] = self.z_theta0_mps2_per_deg
        p[P_TRAVEL_DEG] = self.collective_travel_deg
        p[P_TRIM_FRACTION] = self.trim_collective_fraction
        p[P_DELAY_STEPS] = n
        p[P_DELAY_FRACTION] = eps
        p[P_PHI : P_PHI + 9] = phi.ravel()
        p[P_G_OLD : P_G_OLD + 3] = gam_old[:, 0]
        p[P_G_NEW : P_G_NEW + 3] = gam_new[:, 0]
        p[P_G_GUST : P_G_GUST + 3] = gam_new_full[:, 1]
        return p


def _zoh(a: np.ndarray, b: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold pair (e^{At}, ∫₀ᵗ e^{As} ds B) via one augmented exponential."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * t
    aug[:n, n:] = b * t
    e = expm(aug)
    return e[:n, :n], e[:n, n:]


def make_delay_buffer(p: np.ndarray) -> np.ndarray:
    """Allocate the delay ring buffer for parameter vector ``p`` (length n + 2, zeros)."""
    return np.zeros(int(p[P_DELAY_STEPS]) + 2)


@njit(cache=True, fastmath=False)
def heave_reset(
    state: np.ndarray,
    delay_buf: np.ndarray,
    p: np.ndarray,
    h0_m: float,
    w0_mps: float,
    collective_fraction0: float,
) -> None:
    """Put the model in the steady condition of a constant lever held since t = −∞.

    Parameters
    ----------
    state : ndarray, shape (STATE_SIZE,)
        Overwritten.
    delay_buf : ndarray, shape (n + 2,)
        Overwritten with the held collective (the delay line carries its history).
    p : ndarray, shape (P_SIZE,)
        From :meth:`HeaveParams.to_array`.
    h0_m : float
        Initial height [m], ≥ 0.
    w0_mps : float
        Initial climb rate [m/s]; must be ≥ 0 on the ground (h0 = 0).
    collective_fraction0 : float
        Lever fraction held before t = 0, in [0, 1].
    """
    if not (h0_m >= 0.0 and math.isfinite(h0_m)):
        raise ValueError("h0_m must be finite and >= 0 m (height above ground)")
    if not math.isfinite(w0_mps):
        raise ValueError("w0_mps must be finite")
    if h0_m == 0.0 and w0_mps < 0.0:
        raise ValueError("w0_mps must be >= 0 on the ground (h0_m = 0): no sinking through it")
    if not (0.0 <= collective_fraction0 <= 1.0):
        raise ValueError("collective_fraction0 must be in [0, 1] (0 = lever fully down)")
    u = (collective_fraction0 - p[P_TRIM_FRACTION]) * p[P_TRAVEL_DEG]
    delay_buf[:] = u
    state[S_THETA_LAG] = u
    state[S_W] = w0_mps
    state[S_H] = h0_m
    state[S_ON_GROUND] = 1.0 if (h0_m == 0.0 and w0_mps == 0.0) else 0.0
    state[S_BUF_IDX] = 0.0
    state[S_TOUCHDOWN_SINK_MPS] = 0.0
    state[S_THETA_CMD] = u


class HeaveArrays(NamedTuple):
    """The heave model's compiled state, as :func:`heave_step` takes it. Built by
    :attr:`HeaveModel.bundle`; a batch stacks ``state`` and ``delay_buf`` by row
    (:func:`heave_row` picks one).

    Fields
    ------
    state:
        ``(STATE_SIZE,)`` float64 (a batch: ``(rows, STATE_SIZE)``), layout in the module
        docstring (lagged collective deg, climb rate m/s, height m, ground flag, buffer
        index, touchdown sink rate m/s, commanded collective deg). Advanced in place.
    delay_buf:
        ``(n + 2,)`` float64 (a batch: ``(rows, n + 2)``): the delay ring buffer (deg).
    params:
        ``(P_SIZE,)`` float64, from :meth:`HeaveParams.to_array` (exact discretisation at
        one ``dt``).
    dt_s:
        The step, s; must equal the one ``params`` was built for (checked each step).
    """

    state: np.ndarray
    delay_buf: np.ndarray
    params: np.ndarray
    dt_s: float

    #: the fields a batch stacks by row (:mod:`hardware.bundles`)
    ROW_FIELDS = ("state", "delay_buf")


@njit_noalloc(cache=True, inline="always")
def heave_row(heave, i):
    """Row ``i`` of a batch's :class:`HeaveArrays` (views: the batch's state advances)."""
    return HeaveArrays(heave.state[i], heave.delay_buf[i], heave.params, heave.dt_s)


@njit_noalloc(cache=True)
def heave_step(heave, collective_fraction: float, w_gust_mps: float) -> None:
    """Advance the heave model by one step of ``heave.dt_s`` seconds, in place.

    Parameters
    ----------
    heave : HeaveArrays
        State and delay buffer updated in place; ``dt_s`` must equal the step the
        parameter vector was discretised for (checked, since the discretisation depends
        on it).
    collective_fraction : float
        Lever position, held over the step, in [0, 1] (0 = fully down).
    w_gust_mps : float
        Vertical gust velocity, up positive [m/s], held over the step.
    """
    state, delay_buf, p, dt_s = heave
    if abs(dt_s - p[P_DT]) > 1e-12 * p[P_DT]:
        raise ValueError("dt_s differs from the step p was discretised for: rebuild p")
    if not (0.0 <= collective_fraction <= 1.0):
        raise ValueError("collective_fraction must be in [0, 1] (0 = lever fully down)")
    if not math.isfinite(w_gust_mps):
        raise ValueError("w_gust_mps must be finite")
    u = (collective_fraction - p[P_TRIM_FRACTION]) * p[P_TRAVEL_DEG]
    size = delay_buf.shape[0]
    n = int(p[P_DELAY_STEPS])
    idx = int(state[S_BUF_IDX])
    delay_buf[idx] = u
    u_new = delay_buf[(idx - n) % size]
    u_old = delay_buf[(idx - n - 1) % size]
    state[S_BUF_IDX] = float((idx + 1) % size)
    state[S_THETA_CMD] = u

    x0 = state[S_THETA_LAG]
    x1 = state[S_W]
    x2 = state[S_H]
    g = w_gust_mps
    y0 = (
        p[P_PHI] * x0
        + p[P_PHI + 1] * x1
        + p[P_PHI + 2] * x2
        + p[P_G_OLD] * u_old
        + p[P_G_NEW] * u_new
        + p[P_G_GUST] * g
    )
    y1 = (
        p[P_PHI + 3] * x0
        + p[P_PHI + 4] * x1
        + p[P_PHI + 5] * x2
        + p[P_G_OLD + 1] * u_old
        + p[P_G_NEW + 1] * u_new
        + p[P_G_GUST + 1] * g
    )
    y2 = (
        p[P_PHI + 6] * x0
        + p[P_PHI + 7] * x1
        + p[P_PHI + 8] * x2
        + p[P_G_OLD + 2] * u_old
        + p[P_G_NEW + 2] * u_new
        + p[P_G_GUST + 2] * g
    )
    state[S_THETA_LAG] = y0
    if state[S_ON_GROUND] != 0.0:
        # Lift-off needs thrust above weight at the start of the step and a rise over it.
        accel = p[P_Z_THETA] * x0 - p[P_Z_W] * w_gust_mps
        if accel > 0.0 and y2 > 0.0:
            state[S_ON_GROUND] = 0.0
            state[S_W] = y1
            state[S_H] = y2
        else:
            state[S_W] = 0.0
            state[S_H] = 0.0
    elif y2 <= 0.0:
        state[S_ON_GROUND] = 1.0
        state[S_TOUCHDOWN_SINK_MPS] = max(-y1, 0.0)
        state[S_W] = 0.0
        state[S_H] = 0.0
    else:
        state[S_W] = y1
        state[S_H] = y2


def _python(f):
    """A compiled function's Python source (the function itself with NUMBA_DISABLE_JIT=1)."""
    return getattr(f, "py_func", f)


class HeaveModel:
    """XV-15 heave axis stepped at a fixed ``dt`` (Python facade over :func:`heave_step`).

    Parameters
    ----------
    params : HeaveParams, optional
        Defaults to ``HeaveParams()`` (docs/parameters.md §4).
    dt_s : float
        Step [s], > 0. Default 1 ms (the control period).

    Examples
    --------
    >>> m = HeaveModel(HeaveParams(), 1e-3)
    >>> m.reset(h0_m=3.0)
    >>> h, w = m.step(0.55, 0.0)
    """

    def __init__(self, params: HeaveParams | None = None, dt_s: float = 1e-3) -> None:
        self.params = HeaveParams() if params is None else params
        if not isinstance(self.params, HeaveParams):
            raise ValueError(f"params must be a HeaveParams, got {type(params).__name__}")
        self.p = self.params.to_array(dt_s)
        self.dt_s = float(self.p[P_DT])
        self.state = np.zeros(STATE_SIZE)
        self.delay_buf = make_delay_buffer(self.p)
        self._bundle = HeaveArrays(self.state, self.delay_buf, self.p, self.dt_s)
        self._step = FastCall(heave_step)  # fixed argument types: no per-call dispatch
        self.reset()

    @property
    def bundle(self) -> HeaveArrays:
        """This model's :class:`HeaveArrays` (the same arrays for its life)."""
        return self._bundle

    def reset(
        self,
        h0_m: float = 0.0,
        w0_mps: float = 0.0,
        collective_fraction0: float | None = None,
    ) -> None:
        """Start in the steady condition of a lever held at ``collective_fraction0``.

        Parameters
        ----------
        h0_m : float
            Initial height [m], ≥ 0. Default 0 (on the ground).
        w0_mps : float
            Initial climb rate [m/s], ≥ 0 on the ground. Default 0.
        collective_fraction0 : float, optional
            Lever fraction held before t = 0, in [0, 1]; default the hover trim.
        """
        cf0 = (
            self.params.trim_collective_fraction
            if collective_fraction0 is None
            else float(collective_fraction0)
        )
        # in Python (its own source: the same numbers): a reset is rare, and compiled it would
        # cost a cold start 0.3 s of compile for a function no compiled code calls
        _python(heave_reset)(self.state, self.delay_buf, self.p, float(h0_m), float(w0_mps), cf0)

    def step(self, collective_fraction: float, w_gust_mps: float = 0.0) -> tuple[float, float]:
        """Advance one step; return ``(height_m, climb_rate_mps)`` at its end.

        Parameters
        ----------
        collective_fraction : float
            Lever position in [0, 1] (0 = fully down), held over the step.
        w_gust_mps : float
            Vertical gust velocity, up positive [m/s], held over the step.
        """
        cf = float(collective_fraction)
        if not 0.0 <= cf <= 1.0:
            raise ValueError(
                f"collective_fraction = {cf!r} is outside [0, 1] (0 = lever fully down, 1 = fully up)"
            )
        self._step(self._bundle, cf, float(w_gust_mps))
        return float(self.state[S_H]), float(self.state[S_W])

    @property
    def height_m(self) -> float:
        """Height above ground [m]."""
        return float(self.state[S_H])

    @property
    def climb_rate_mps(self) -> float:
        """Climb rate, up positive [m/s]."""
        return float(self.state[S_W])

    @property
    def on_ground(self) -> bool:
        """True while the aircraft rests on the ground."""
        return bool(self.state[S_ON_GROUND] != 0.0)

    @property
    def touchdown_sink_rate_mps(self) -> float:
        """Sink rate at the last touchdown [m/s, positive down]; 0 if none since reset."""
        return float(self.state[S_TOUCHDOWN_SINK_MPS])

    def save_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (state, delay buffer), for branching runs from one condition."""
        return self.state.copy(), self.delay_buf.copy()

    def restore_state(self, saved: tuple[np.ndarray, np.ndarray]) -> None:
        """Restore what :meth:`save_state` returned."""
        state, buf = saved
        if state.shape != self.state.shape or buf.shape != self.delay_buf.shape:
            raise ValueError(
                f"saved shapes {state.shape}, {buf.shape} do not match this model's "
                f"{self.state.shape}, {self.delay_buf.shape}"
            )
        self.state[:] = state
        self.delay_buf[:] = buf

    def linear_model(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Continuous-time (A, B, C) of the airborne heave axis, without the pure delay.

        States (θ_lag − θ_trim [deg], w [m/s], h [m]); inputs (lever fraction − trim fraction
        [-], gust velocity w_g [m/s]); outputs (h [m], w [m/s]). The inflow lag is included.

        To add the delay τ = ``params.pure_delay_s`` for design, put a Padé approximant in
        series with the collective input, e.g. first order
        e^{−τs} ≈ (1 − τs/2)/(1 + τs/2), whose realisation is
        ż = −(2/τ) z + u, u_d = (4/τ) z − u: augment A with the state z and drive column 0
        of B with u_d instead of u (``scipy.signal.tf2ss`` of a higher-order Padé
        numerator/denominator from ``scipy.interpolate.pade`` works the same way).

        Returns
        -------
        A : ndarray, shape (3, 3)
        B : ndarray, shape (3, 2)
        C : ndarray, shape (2, 3)
        """
        a, b = self.params.continuous_matrices()
        b = b.copy()
        b[:, 0] *= self.params.collective_travel_deg
        c = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
        return a, b, c
