"""The simulator host's control period: drive model -> backend -> gearing -> aircraft.

This is the loop of docs/architecture.md §1 at the control rate (default 1 kHz). It works with any
:class:`hardware.backend.Backend` (the in-process emulator or the CLS2Sim UDP client) in
the same way, which is what lets the UDP env reproduce the emulator env.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hardware.backend import Backend, Commands
from hardware.fastcall import FastCall
from hardware.params import DAMPING_BASE_NS_PER_MM, SpringProfile

from .drive_model import DriveModel, DriveParams
from .envelope import ForceEnvelope
from .gearing import Gearing, lut
from .period import CMD, HC, SIG, HostArrays, TrimButtons, hand_torque, host_post, host_pre
from .reference_force import FeelModel, ReferenceForce

__all__ = ["HostSettings", "ClsHost", "estimate_gravity_table", "damping_fraction"]


def damping_fraction(setting: float, max_denominator: int = 1000) -> tuple[int, int]:
    """The damping setting as numerator/denominator with the smallest denominator <= 1000."""
    from fractions import Fraction

    f = Fraction(setting).limit_denominator(max_denominator)
    return f.numerator, f.denominator


@dataclass(frozen=True)
class HostSettings:
    """What the host configures on the CLS and assumes about its feel."""

    profile: SpringProfile
    damping_setting: float = 0.1
    friction_N: float = 1.0
    friction_N_per_unit: float = 0.1  # CLS "Constant Friction" calibration (FeelParams)
    reference_mass_kg: float = 100.0
    drive: DriveParams = field(default_factory=DriveParams)

    @property
    def damping_Ns_per_m(self) -> float:
        return DAMPING_BASE_NS_PER_MM * 1e3 / self.damping_setting

    def feel(self) -> FeelModel:
        p = self.profile
        return FeelModel(
            p.preload_N,
            p.gradient_N_per_m,
            p.detent_half_width_m,
            self.damping_Ns_per_m,
            self.friction_N,
            self.reference_mass_kg,
        )


class ClsHost:
    """One control period at a time, through any backend. Signals in SI at the FRP.

    The period's arithmetic is compiled and shared with the fused emulator loop
    (:mod:`cls_env.period`); this class adds the backend exchange in between.
    """

    def __init__(
        self, backend: Backend, gearing: Gearing, settings: HostSettings,
        gravity_x_m: np.ndarray, gravity_F_N: np.ndarray, envelope: ForceEnvelope | None = None,
        *, warm: bool = True,
    ):  # fmt: skip
        self.backend = backend
        #: bounds the pilot's force before it is injected (:mod:`cls_env.envelope`); None: off
        self.envelope = envelope
        #: link counters summed over the periods since :meth:`reset_link_counts` (the env: one
        #: agent step): lost periods (a request unanswered), retries, stale replies, alarms
        self.link_counts = {"lost_periods": 0, "retries": 0, "stale_replies": 0, "link_alarms": 0}
        self.gearing = gearing
        self.settings = settings
        #: the drive model (its state advances in place, in the loops' compiled pieces)
        self.drive = DriveModel(settings.drive, gravity_x_m, gravity_F_N)
        self.gx, self.gy = self.drive.gx, self.drive.gy
        self._d = self.drive.state
        num, den = damping_fraction(settings.damping_setting)
        self.ref = ReferenceForce(settings.feel(), backend.control_period_s)
        hc = np.zeros(HC.size)
        hc[HC.FRICTION] = settings.friction_N / settings.friction_N_per_unit
        hc[HC.NUM], hc[HC.DEN] = float(num), float(den)
        hc[HC.HALF] = settings.drive.half_travel_m
        hc[HC.START_TRIM] = settings.drive.starting_trim_m
        # how an emulator turns commands into its kernel inputs (used by the fused loops
        # only): the emulator's own configuration, never the host's beliefs
        cc = getattr(backend, "command_constants", None)
        if cc is None:
            cc = (
                float(gearing.torque_from_force(1.0)),
                settings.friction_N_per_unit,
                DAMPING_BASE_NS_PER_MM * 1e3,
            )
        hc[HC.R_FRP], hc[HC.F_PER_UNIT], hc[HC.DAMP_BASE] = cc
        self.hc = hc
        self.tables = gearing.tables
        self._cmd = np.zeros(CMD.size)
        # the last Commands object and the command vector it was made from: the same object
        # again while the commands do not change, so that the backend's own cache (keyed on
        # identity: validation, conversion) holds
        self._cmd_obj: Commands | None = None
        self._cmd_key = b""
        self._sig = np.zeros(SIG.size)
        # the period pieces' bundle: the same arrays for the host's life (reset and
        # restore_state write into them), so that a fused loop may hold it
        self._host = HostArrays(self.drive.bundle, self.tables, self.ref.bundle, hc, self._cmd, self._sig)
        # one call site each, of fixed argument types: no per-call type dispatch (FastCall)
        self._pre, self._post, self._hand = FastCall(host_pre), FastCall(host_post), FastCall(hand_torque)
        self._trim = TrimButtons(False, False, False, False)
        self._m = None
        self._m_stale = False  # a fused loop advanced the backend: _m is read on demand
        self._warmed = False  # warm_kernels ran (before the first exchange)
        #: compile the period-by-period pieces at the first reset (warm_kernels); False for a
        #: loop that runs them only inlined in a fused kernel (the env's fused step), whose
        #: reset then computes the first signals in Python: the same numbers (the piece's own
        #: source, calling the compiled lookups and filter that the fused kernel needs anyway)
        self.warm = bool(warm)

    @property
    def signals(self) -> dict[str, float]:
        return dict(zip(SIG.names, self._sig.tolist(), strict=True))

    @property
    def signal_vector(self) -> np.ndarray:
        return self._sig

    @property
    def command_vector(self) -> np.ndarray:
        """This period's commands (layout ``cls_env.period.CMD``), written by the loops."""
        return self._cmd

    @property
    def kernel_bundle(self) -> HostArrays:
        """The period pieces' :class:`~cls_env.period.HostArrays` of this host, for loops
        that call them in compiled code (the env's fused step, the qualification rig): the
        same arrays for the host's life, advanced in place."""
        return self._host

    def reset(self, *, seed: int | None = None, hinge_angle_rad: float | None = None) -> dict[str, float]:
        if not self._warmed and self.warm:  # every user of the loop (env, rig, bench-loop)
            self.warm_kernels()
        self._d[:] = 0.0
        self._m = self.backend.reset(seed=seed, hinge_angle_rad=hinge_angle_rad)
        self._m_stale = False
        m = self._m
        x0 = float(lut(float(m.hinge_angle_rad), self.tables.hinge_rad, self.tables.frp_m))
        # the filter starts at the lever's position at rest: without a rate sensor (the
        # CLS2Sim client) the first velocity is a difference from this position
        self.ref.reset(x0=x0)
        self._sig[:] = 0.0
        meas = (float(m.hinge_angle_rad), float(m.hinge_torque_Nm), 0.0, float(m.accel_frp_mps2))
        post = self._post if self._warmed else getattr(host_post, "py_func", host_post)  # (no-JIT mode)
        post(self._host, meas, float(m.injected_torque_Nm), True, 0.0)
        self.ref.reset(x0=x0)  # the first real period primes the filter
        return self.signals

    def step(self, ftr: bool, ptr: bool, tb_up: bool, tb_down: bool, hand_force_N: float) -> dict[str, float]:
        """Run one control period; returns the signals (FRP, SI) after it."""
        self.step_vector(ftr, ptr, tb_up, tb_down, hand_force_N)
        return self.signals

    def step_vector(
        self, ftr: bool, ptr: bool, tb_up: bool, tb_down: bool, hand_force_N: float
    ) -> np.ndarray:
        """As :meth:`step`, returning the signal vector (layout ``cls_env.period.SIG``)."""
        c = self._cmd
        if self._m_stale:
            self._refresh_measurement()
        key = (bool(ftr), bool(ptr), bool(tb_up), bool(tb_down))
        trim = self._trim
        if key != trim:  # the buttons change rarely: keep the bundle while they hold
            trim = self._trim = TrimButtons(*key)
        self._pre(self._host, trim, float(self._m.hinge_angle_rad))
        env = self.envelope
        if env is not None:
            x = float(lut(float(self._m.hinge_angle_rad), self.tables.hinge_rad, self.tables.frp_m))
            hand_force_N = env.apply(
                hand_force_N, x, self.settings.drive.half_travel_m, self.backend.control_period_s
            )
            if env.stopped:
                c[CMD.OFFSET_NM] = 0.0  # emergency stop: no force offset at all
        key = c.tobytes()
        if key != self._cmd_key or self._cmd_obj is None:
            self._cmd_obj = Commands(
                friction_setting=float(c[CMD.FRICTION]), damping_numerator=float(c[CMD.NUM]),
                damping_denominator=float(c[CMD.DEN]), scale_percent=float(c[CMD.SCALE]),
                force_offset_Nm=float(c[CMD.OFFSET_NM]), trim_rad=float(c[CMD.TRIM_RAD]),
                move_back=bool(c[CMD.BP]),
            )  # fmt: skip
            self._cmd_key = key
        cmd = self._cmd_obj
        hand_Nm = float(self._hand(self.tables, float(hand_force_N)))
        m = self.backend.exchange(cmd, hand_Nm)
        self._m = m
        if m.lost_requests or m.retries or m.stale_replies or m.alarms:
            lc = self.link_counts
            lc["lost_periods"] += 1 if m.lost_requests else 0
            lc["retries"] += m.retries
            lc["stale_replies"] += m.stale_replies
            lc["link_alarms"] += m.alarms
        meas = (float(m.hinge_angle_rad), float(m.hinge_torque_Nm), float(m.hinge_rate_rad_s), float(m.accel_frp_mps2))
        self._post(self._host, meas, float(m.injected_torque_Nm), bool(m.fresh), float(hand_force_N))
        return self._sig

    def warm_kernels(self) -> None:
        """Compile this loop's pieces now, on copies of its arrays (no exchange, state
        unchanged). With a cold numba cache the first period would otherwise compile for
        seconds between two exchanges with a CLS2Sim: the link pauses and the CLS's watchdog
        takes the axis back in the first seconds of the episode."""
        saved, cmd = self.save_state(), self._cmd.copy()
        try:
            self._pre(self._host, TrimButtons(False, False, False, False), 0.0)
            self._post(self._host, (0.0, 0.0, 0.0, 0.0), 0.0, True, 0.0)
            self._hand(self.tables, 0.0)
            lut(0.0, self.tables.hinge_rad, self.tables.frp_m)
        finally:
            self.restore_state(saved)
            self._cmd[:] = cmd
        self._warmed = True

    def reset_link_counts(self) -> None:
        for k in self.link_counts:
            self.link_counts[k] = 0

    def sync_after_kernel(self) -> None:
        """After a fused loop advanced the emulator directly: the last measurement is the
        backend's latest (read when next needed), and its command cache is stale."""
        self._m_stale = True
        self.backend.invalidate_command_cache()

    def _refresh_measurement(self) -> None:
        self._m = self.backend.measurement()
        self._m_stale = False

    def save_state(self):
        """A snapshot of the host's own state (drive model, last measurement, filters)."""
        if self._m_stale:
            self._refresh_measurement()
        return self._d.copy(), self._m, self.ref.save_state(), self._sig.copy()

    def restore_state(self, saved) -> None:
        d, m, ref, sig = saved
        self._d[:], self._m, self._sig[:] = d, m, sig
        self._m_stale = False
        self.ref.restore_state(ref)


def estimate_gravity_table(
    backend: Backend,
    gearing: Gearing,
    half_travel_m: float,
    *,
    rate_mm_per_s: float = 10.0,
    n_breakpoints: int = 21,
    settle_s: float = 1.0,
    seed: int | None = None,
    progress: Any = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Gravity profile at the FRP from trim ramps (paper Figure 8).

    ``progress``: ``None`` shows a tqdm bar on a terminal (stderr a TTY) when the backend is
    paced in real time (a CLS2Sim: the ramps take about 20 s); ``True`` always, ``False``
    never; a callable is called as ``progress(done, total)`` (periods) every 0.1 s of ramp.

    The trim (spring active, no hand) ramps from one travel limit to the other and back;
    the lever follows the anchor and the hinge force, which is gravity minus the lever's
    (small) inertial force, is sampled against the measured position. Up and down ramps are
    binned separately and averaged (the paper's two nonlinear profiles), giving a
    piecewise-linear table. Returns ``(x_m, G_N, raw)`` with the raw samples in ``raw``.
    """
    if not (rate_mm_per_s > 0 and n_breakpoints >= 3 and half_travel_m > 0):
        raise ValueError("rate_mm_per_s > 0, n_breakpoints >= 3 and half_travel_m > 0 are required")
    dt = backend.control_period_s
    lim = half_travel_m - 1e-3
    m = backend.reset(seed=seed, hinge_angle_rad=float(gearing.hinge_from_position(-lim)))
    step = rate_mm_per_s * 1e-3 * dt
    ramp = np.arange(-lim, lim, step)
    n_settle = int(settle_s / dt)
    trims = np.concatenate([np.full(n_settle, -lim), ramp, np.full(n_settle, lim), ramp[::-1]])
    direction = np.concatenate(
        [np.zeros(n_settle), np.ones(ramp.size), np.zeros(n_settle), -np.ones(ramp.size)]
    )
    xs = np.empty(trims.size)
    fs = np.empty(trims.size)
    report = _ramp_progress(progress, backend, trims.size, dt)
    every = max(int(round(0.1 / dt)), 1)
    fx, hr = gearing.frp_m, gearing.hinge_rad
    trims_rad = [lut(tr, fx, hr) for tr in trims.tolist()]  # gearing.hinge_from_position's
    ramp_run = getattr(backend, "exchange_trims", None)
    # the ramp's commands: the spring active, no damping or friction, the trim moving
    base = Commands(friction_setting=0.0, damping_numerator=1.0, damping_denominator=10.0,
                    scale_percent=100.0, trim_rad=0.0, move_back=True)  # fmt: skip
    if ramp_run is not None and report is None:
        # an emulator: the same exchanges in one compiled call, the same numbers; the scalar
        # lookups are Gearing's own (lut), without its per-call checks
        meas = ramp_run(base, np.array(trims_rad), 0.0)
        tq, fN = gearing.torque_Nm, gearing.force_N
        for k, (th, t) in enumerate(meas[:, :2].tolist()):
            xs[k] = lut(th, hr, fx)
            fs[k] = lut(t, tq, fN)
    else:
        for k, tr_rad in enumerate(trims_rad):
            if report is not None and k % every == 0:
                report(k, trims.size)
            cmd = replace(base, trim_rad=tr_rad)
            m = backend.exchange(cmd, 0.0)
            xs[k] = gearing.position_m(m.hinge_angle_rad)
            fs[k] = gearing.force_N_from_torque(m.hinge_torque_Nm)
    if report is not None:
        report(trims.size, trims.size)
        getattr(report, "close", lambda: None)()
    edges = np.linspace(-lim, lim, n_breakpoints + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    prof = []
    for sgn in (1, -1):
        sel = direction == sgn
        idx = np.digitize(xs[sel], edges) - 1
        # an empty bin (a lever that jumped it) is left out, not averaged
        vals = np.full(n_breakpoints, np.nan)
        for i in range(n_breakpoints):
            hit = idx == i
            if np.any(hit):
                vals[i] = np.mean(fs[sel][hit])
        prof.append(vals)
    both = np.vstack(prof)
    seen = np.isfinite(both)
    g = np.where(
        seen.any(axis=0), np.where(seen, both, 0.0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1), np.nan
    )
    ok = np.isfinite(g)
    xc, g_ok = centres[ok], g[ok]
    # extend to just past the stops by linear extrapolation of the end segments
    x_lo, x_hi = -half_travel_m - 0.005, half_travel_m + 0.005
    g_lo = g_ok[0] + (g_ok[1] - g_ok[0]) / (xc[1] - xc[0]) * (x_lo - xc[0])
    g_hi = g_ok[-1] + (g_ok[-1] - g_ok[-2]) / (xc[-1] - xc[-2]) * (x_hi - xc[-1])
    x_tab = np.r_[x_lo, xc, x_hi]
    g_tab = np.r_[g_lo, g_ok, g_hi]
    return (
        x_tab,
        g_tab,
        {"position_m": xs, "force_N": fs, "direction": direction, "up": prof[0], "down": prof[1]},
    )


def _ramp_progress(progress: Any, backend: Backend, total: int, dt: float) -> Any:
    """The ``progress(done, total)`` reporter of :func:`estimate_gravity_table` (or None)."""
    import sys

    if callable(progress):
        return progress
    show = progress if isinstance(progress, bool) else (
        sys.stderr.isatty() and bool(getattr(backend, "pace", False))
    )  # fmt: skip
    if not show:
        return None
    from tqdm import tqdm

    bar = tqdm(total=round(total * dt, 1), unit="s", desc="gravity ramps (trim, paper Figure 8)",
               file=sys.stderr, leave=False, bar_format="{desc}: {bar} {n:.0f}/{total:.0f} s of ramp")  # fmt: skip

    class _Bar:
        def __call__(self, done: int, n: int) -> None:
            bar.n = round(done * dt, 1)
            bar.refresh()

        def close(self) -> None:
            bar.close()

    return _Bar()
