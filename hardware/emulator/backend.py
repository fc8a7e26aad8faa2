"""The emulated CLS as a :class:`~hardware.backend.Backend`: commands in, measurements
out, with the reply latency of the faults, noise streams, snapshots and fast paths."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from ..backend import Commands, Measurement
from ..fastcall import FastCall
from ..params import EmulatorConfig
from .kernels import emulator_period, emulator_run
from .packing import C, EmulatorArrays, P, S, command_vector, pack_params
from .pieces import _encoder_angle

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
        (:attr:`kernel_bundle`) cannot delay: check :attr:`supports_fused` first.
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
        # the kernels' bundle: the same arrays for the backend's life (reset and
        # restore_state write into them), so that a fused loop may hold it
        self._emu = EmulatorArrays(self._s, self._p, self._g_theta, self._g_torque, self._cmd[0])
        self._period = FastCall(emulator_period)  # exchange's call: fixed types, no dispatch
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
        self._s[:] = s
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
        self._period(self._emu, float(hand_torque_Nm), nf, na)
        if self.latency_periods:
            return self._delay(self._measurement())
        return self._measurement()

    def exchange_trims(self, commands: Commands, trim_rad, hand_torque_Nm: float = 0.0) -> np.ndarray:
        """``len(trim_rad)`` calls of :meth:`exchange` with ``commands`` whose ``trim_rad`` is
        each value in turn (a trim ramp: a gravity-table estimate), in one compiled call: the
        same state, sensor noise and measurements, to the bit (tested). Returns ``(n, 4)``:
        each period's hinge angle, hinge torque, hinge rate and accelerometer reading (the
        :class:`~hardware.backend.Measurement` fields after the time)."""
        trim = np.asarray(trim_rad, dtype=float)
        if trim.ndim != 1 or not np.all(np.isfinite(trim)) or (trim.size and np.max(np.abs(trim)) > self.travel_rad):
            raise ValueError(
                f"trim_rad must be a 1-D array of finite hinge angles within +-{self.travel_rad:.5f} rad"
            )
        out = np.empty((trim.size, 4))
        if self.latency_periods:  # the delay line lives in exchange
            for k, tr in enumerate(trim.tolist()):
                m = self.exchange(replace(commands, trim_rad=tr), hand_torque_Nm)
                out[k] = (m.hinge_angle_rad, m.hinge_torque_Nm, m.hinge_rate_rad_s, m.accel_frp_mps2)
            return out
        self._load_commands(commands, hand_torque_Nm)  # checks all but the trims (checked above)
        c = commands
        rows = np.empty((trim.size, C.size))
        head = (float(c.friction_setting), float(c.damping_numerator), float(c.damping_denominator),
                float(c.scale_percent), float(c.force_offset_Nm))  # fmt: skip
        tail = (bool(c.move_back), *self.command_constants)
        for k, tr in enumerate(trim.tolist()):
            command_vector(rows[k], *head, tr, *tail)
        self._last_cmd = None  # the command vector is the last trim's, not ``commands``'
        if trim.size:
            nf, na = self.take_noise(trim.size)
            idx = np.array([getattr(S, nm) for nm in _MEAS_SLOTS], dtype=np.int64)
            hand = np.full(trim.size, float(hand_torque_Nm))
            emulator_run(self._emu, rows, hand, np.ascontiguousarray(nf), np.ascontiguousarray(na), idx, out)
        return out

    @property
    def supports_fused(self) -> bool:
        """Whether a loop may call the kernel itself (:attr:`kernel_bundle`, :meth:`take_noise`)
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
        emulator_run(self._emu, self._cmd, hand, nf, na, idx, out)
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
        self._s[:] = s
        self._rng.bit_generator.state = rng_state
        self._noise_f, self._noise_a, self._noise_i = nf.copy(), na.copy(), ni
        self._last_cmd = last
        self._cmd[:] = cmd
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
        i = self._noise_i
        if i + n <= self._noise_a.size:  # inside the current block (the common case): views
            self._noise_i = i + n
            return self._noise_f[i : i + n], self._noise_a[i : i + n]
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

    @property
    def noise_block_periods(self) -> int:
        """Periods of sensor noise drawn per block (:meth:`take_noise`, :meth:`noise_stream`)."""
        return self._NOISE_BLOCK

    def noise_stream(self) -> tuple[np.random.Generator, np.ndarray, np.ndarray]:
        """Where this backend's sensor noise continues, for a loop that draws it itself:
        ``(rng, force, accel)``, the generator and the current block's unused periods
        (``(m, n_loop)`` and ``(m,)`` copies). After them the stream is blocks of
        :attr:`noise_block_periods` periods, each drawn as ``rng.uniform(-1, 1, (block,
        n_loop))`` then ``rng.standard_normal(block)``: a loop that draws them in that order
        gets the numbers :meth:`take_noise` would return. The backend's own block is stale
        after such a loop until its next :meth:`reset`. A loop that draws blocks ahead of
        its need reproduces the backend only while each reset replaces the generator
        (``reset(seed=...)``, as the env's resets do)."""
        i = self._noise_i
        return self._rng, self._noise_f[i:].copy(), self._noise_a[i:].copy()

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
    def kernel_bundle(self) -> EmulatorArrays:
        """The kernels' :class:`~hardware.emulator.packing.EmulatorArrays` of this emulator,
        for loops that call the kernel themselves (:attr:`supports_fused`): the same arrays
        for the backend's life, advanced in place."""
        return self._emu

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
