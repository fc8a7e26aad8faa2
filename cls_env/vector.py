"""Many emulated CLS envs stepped in one compiled, parallel call.

:class:`CLSCollectiveVectorEnv` is a gymnasium ``VectorEnv`` of ``num_envs`` copies of
``CLSCollective-v0`` (same options, own seeds). Every env's state lives in one row of
stacked arrays, and :func:`fused_batch_step` runs what :func:`cls_env.period.fused_agent_step`
— the single env's step — runs, for blocks of up to ``hardware.emulator.LANES`` rows side by
side, the blocks in parallel threads (``numba.prange``): each period, every row's host part
(the single env's functions), then the emulator for the whole block in one call of the lane
kernel :func:`hardware.emulator.emulator_period_lanes` (the single env's physics, the same
compiled pieces, scheduled across the lanes so that they run in SIMD registers; it agrees
with the single env's :func:`hardware.emulator.emulator_period` to rounding, tested in
``tests/hardware/test_lanes.py``).
Resets use the single env's own logic (one ``CLSCollectiveEnv`` per row, whose state is
copied into the row), so a batch env starts exactly where a single env would.

Autoreset follows gymnasium's default ``NEXT_STEP`` mode: the step after an episode ends
resets that env (its action is ignored) and returns the first observation.

Random numbers. Each row draws its sensor noise and gusts from its own env's generators,
exactly the numbers a single env seeded the same way would use, inside the compiled call
(numba's ``np.random.Generator`` gives NumPy's numbers, and advances the generator object
itself): the gusts per step, as the single env's ``GustGenerator.block`` draws them, and the
sensor noise in the backend's blocks (``EmulatorBackend.noise_stream``), each drawn up to
half a block ahead of need, the rows' leads spread so that after the first step only about
``num_envs / (block / periods per step / 2)`` rows draw a block per step. The gust stream
is never drawn ahead, and the noise is drawn ahead only from a generator that the row's
next reset replaces (every env reset seeds a new backend generator), so a reset without a
seed (autoreset) draws the same initial state a single env would, and the row keeps
reproducing the single env.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit, prange
from numba.typed import List

from hardware.bundles import load_row, stack
from hardware.emulator import LANE_ROWS, LANES, lane_block, lanes_period
from hardware.emulator import S as ES
from hardware.fastcall import FastCall
from hardware.noalloc import njit_noalloc

from .aircraft import S_H, S_W, heave_row
from .env import CLSCollectiveEnv, observe, real_array
from .gust import GUST_P_SIZE, GUST_STATE_SIZE, dryden_step
from .jitnotice import VECTOR_KERNELS, compile_notice, silenced
from .period import (
    SIG,
    Disturbances,
    HostArrays,
    TrimButtons,
    aircraft_period,
    emulator_measurement,
    hand_force,
    host_period_pre,
    host_post,
    host_row,
)
from .tasks import step_reward_compiled

__all__ = ["CLSCollectiveVectorEnv", "fused_batch_step", "BatchStep", "LaneScratch", "RowStreams"]


@njit_noalloc(cache=True)
def _copy_row(src, dst):
    for j in range(src.shape[0]):
        dst[j] = src[j]


class BatchStep(NamedTuple):
    """One agent step's per-row inputs and outputs of the batch kernel.

    Fields
    ------
    ftr, ptr, trim_up, trim_down:
        ``(rows,)`` bool: the trim buttons each row holds (:class:`~cls_env.period.TrimButtons`).
    u_hand:
        ``(rows,)``: each row's grip force (N) or hand position target (m), by the arm's mode.
    active:
        ``(rows,)`` bool: the rows to step (the others are done and wait for their reset).
    offset:
        ``(rows,)`` int64: where each row's periods start in its sensor-noise buffer
        (:attr:`RowStreams.pos`, the same array: the kernel advances it).
    rec:
        ``(rows, periods, SIG.size)``: gets each row's signal vector per period.
    """

    ftr: np.ndarray
    ptr: np.ndarray
    trim_up: np.ndarray
    trim_down: np.ndarray
    u_hand: np.ndarray
    active: np.ndarray
    offset: np.ndarray
    rec: np.ndarray


class RowStreams(NamedTuple):
    """Each row's random streams and the disturbances drawn from them (module doc), for
    :func:`fused_batch_step`. ``N`` rows; ``B`` the backend's noise block in periods.

    Fields
    ------
    noise_rng, gust_rng:
        numba typed lists of ``N`` ``np.random.Generator``: each row's backend generator
        (its sensor noise, ``EmulatorBackend.noise_stream``) and env generator (its gusts,
        ``GustGenerator``); the kernel advances the generator objects themselves.
    noise_force, noise_accel:
        ``(N, cap, n_loop)``, ``(N, cap)``: each row's sensor noise not yet used, periods
        ``[pos, end)``; ``cap`` is the largest ``lead`` plus ``B``.
    pos, end:
        ``(N,)`` int64: the unused periods of each row's noise buffer.
    lead:
        ``(N,)`` int64: a row draws noise blocks when fewer than ``lead`` periods remain,
        until ``lead`` do (at least a step's periods, at most half a block's or a step's;
        spread over the rows).
    block:
        ``B``, the backend's noise block in periods.
    gust_state:
        ``(N, GUST_STATE_SIZE)``: each row's Dryden filter state (``GustGenerator.state``).
    gust_p:
        The Dryden filter's parameters (``GustGenerator.p``; every row flies the same options).
    gust_mps:
        ``(N, periods)``: each row's gusts of this step (m/s), drawn by the kernel.
    """

    noise_rng: Any
    gust_rng: Any
    noise_force: np.ndarray
    noise_accel: np.ndarray
    pos: np.ndarray
    end: np.ndarray
    lead: np.ndarray
    block: int
    gust_state: np.ndarray
    gust_p: np.ndarray
    gust_mps: np.ndarray


def _generator_list(generators: list) -> Any:
    """A numba typed list of the generators (RowStreams). Built and changed by compiled,
    cached functions: a typed list built or changed from Python compiles numba's list methods
    in every process (about 1 s on the reference machine); these load from the cache."""
    out = _new_generator_list(generators[0], len(generators))
    for i, g in enumerate(generators[1:], start=1):
        _set_generator(out, i, g)
    return out


@njit(cache=True, fastmath=False)
def _new_generator_list(g, n):
    out = List()
    for _ in range(n):
        out.append(g)
    return out


@njit(cache=True, fastmath=False)
def _set_generator(lst, i, g):
    lst[i] = g


class StreamBuffers(NamedTuple):
    """:class:`RowStreams` without its generators (the arrays, same fields and meanings), for
    the compiled pieces that run without numba's runtime."""

    noise_force: np.ndarray
    noise_accel: np.ndarray
    pos: np.ndarray
    end: np.ndarray
    lead: np.ndarray
    block: int
    gust_state: np.ndarray
    gust_p: np.ndarray
    gust_mps: np.ndarray


@njit_noalloc(cache=True)
def _draw_row(noise_rng, gust_rng, buffers, i, white):
    """Row ``i``'s disturbances of its next step, from its generators ``noise_rng`` (the
    backend's) and ``gust_rng`` (the env's): a block of sensor noise when fewer than
    ``buffers.lead[i]`` periods remain (drawn as ``EmulatorBackend`` draws it: the block's
    uniform(-1, 1) force noise, then its standard normal accelerometer noise), and the
    step's gusts (2 standard normals a period, as ``GustGenerator.block`` draws them,
    through the compiled Dryden step). ``white`` is a (2,) scratch. Without numba's runtime:
    the batch's arrays are shared by the threads, and counting references to them on every
    call made the two threads fight over their cache lines."""
    nf = buffers.noise_force
    na = buffers.noise_accel
    p0 = buffers.pos[i]
    r = buffers.end[i] - p0
    if r < buffers.lead[i]:
        n_loop = nf.shape[2]
        for k in range(r):  # the unused periods to the front, the new blocks after them
            for j in range(n_loop):
                nf[i, k, j] = nf[i, p0 + k, j]
            na[i, k] = na[i, p0 + k]
        b = buffers.block
        e = r
        while e < buffers.lead[i]:
            for k in range(e, e + b):
                for j in range(n_loop):
                    nf[i, k, j] = noise_rng.uniform(-1.0, 1.0)
            for k in range(e, e + b):
                na[i, k] = noise_rng.standard_normal()
            e += b
        buffers.pos[i] = 0
        buffers.end[i] = e
    gs = buffers.gust_state
    out = buffers.gust_mps
    for k in range(out.shape[1]):
        white[0] = gust_rng.standard_normal()
        white[1] = gust_rng.standard_normal()
        out[i, k] = _dryden_row(gs, i, buffers.gust_p, white)


@njit_noalloc(cache=True, inline="always")
def _dryden_row(gs, i, p, white):
    """:func:`~cls_env.gust.dryden_step` on row ``i`` of the filter states ``gs``."""
    return dryden_step(gs[i], p, white)


@njit_noalloc(cache=True)
def _advance(pos, rows, n):
    for q in range(rows.shape[0]):
        pos[rows[q]] += n


class LaneScratch(NamedTuple):
    """The caller's scratch for one block of up to ``LANES`` rows (:func:`_group_step`
    allocates nothing). ``m`` below is the block's row count.

    Fields
    ------
    state, command:
        ``(m, S.size)``, ``(m, C.size)``: the block's emulator rows, gathered for the lane
        kernel and scattered back.
    hand_torque_Nm, hand_N:
        ``(m,)``: each row's hand torque at the hinge and grip force at the FRP.
    noise_force, noise_accel:
        ``(m, n_loop)``, ``(m,)``: the period's sensor noise of each row.
    work:
        ``(LANE_ROWS, LANES)``: the lane kernel's working rows.
    """

    state: np.ndarray
    command: np.ndarray
    hand_torque_Nm: np.ndarray
    hand_N: np.ndarray
    noise_force: np.ndarray
    noise_accel: np.ndarray
    work: np.ndarray


@njit_noalloc(cache=True)
def _group_step(rows, scratch, emu, host, heave, dist, arm, step):
    """:func:`cls_env.period.fused_agent_step` for the rows ``rows`` (at most ``LANES``)
    side by side: per period, each row's host part (the same functions), then one call of
    the lane kernel :func:`hardware.emulator.lanes_period` for all of them. ``emu``,
    ``host``, ``heave`` and ``dist`` are the batch's bundles (one row per env; ``dist``
    holds each row's sensor noise from period ``step.offset[i]`` and its step's gusts), ``step`` the
    :class:`BatchStep`; ``scratch`` is a :class:`LaneScratch`: the function allocates
    nothing, so that it runs without numba's reference counting (:mod:`hardware.noalloc`),
    which in this loop would cost more than the host part."""
    sb, cb, hb, hand, nfb, nab = (
        scratch.state, scratch.command, scratch.hand_torque_Nm, scratch.hand_N, scratch.noise_force,
        scratch.noise_accel,
    )  # fmt: skip
    es, ecmd = emu.state, emu.command
    offset, rec = step.offset, step.rec
    lanes = lane_block(emu, sb, cb)  # the block's emulators: its own state and command rows
    m = rows.shape[0]
    n = rec.shape[1]
    for q in range(m):  # element loops: a slice assignment may allocate a temporary
        _copy_row(es[rows[q]], sb[q])
        _copy_row(ecmd[rows[q]], cb[q])
    for k in range(n):
        for q in range(m):
            i = rows[q]
            o = offset[i] + k
            hi = host_row(host, i)
            h = hand_force(arm, step.u_hand[i], hi.signals)
            hand[q] = h
            trim = TrimButtons(step.ftr[i], step.ptr[i], step.trim_up[i], step.trim_down[i])
            hb[q] = host_period_pre(hi, trim, sb[q, ES.MEAS_TH], h, cb[q])
            _copy_row(dist.noise_force[i, o], nfb[q])
            nab[q] = dist.noise_accel[i, o]
        lanes_period(scratch.work, lanes, hb, nfb, nab)
        for q in range(m):
            i = rows[q]
            hi = host_row(host, i)
            host_post(hi, emulator_measurement(sb[q]), 0.0, True, hand[q])
            aircraft_period(heave_row(heave, i), dist.gust_mps[i, k], hi.signals, rec[i, k])
    for q in range(m):
        _copy_row(sb[q], es[rows[q]])
        _copy_row(cb[q], ecmd[rows[q]])


@njit(cache=True, fastmath=False)
def _drawn_group_step(rows, scratch, emu, host, heave, streams, arm, step):
    """:func:`_group_step` for the rows ``rows`` after drawing their disturbances
    (:func:`_draw_row`); then each row's noise position advances by the step's periods."""
    white = np.empty(2)
    noise_rng, gust_rng = streams.noise_rng, streams.gust_rng
    buffers = StreamBuffers(
        streams.noise_force, streams.noise_accel, streams.pos, streams.end, streams.lead, streams.block,
        streams.gust_state, streams.gust_p, streams.gust_mps,
    )  # fmt: skip
    for q in range(rows.shape[0]):
        i = rows[q]
        _draw_row(noise_rng[i], gust_rng[i], buffers, i, white)
    dist = Disturbances(streams.noise_force, streams.noise_accel, streams.gust_mps)
    _group_step(rows, scratch, emu, host, heave, dist, arm, step)
    _advance(streams.pos, rows, step.rec.shape[1])


@njit(cache=True, parallel=True, fastmath=False)
def _parallel_blocks(emu, drive, gearing, reference, constants, commands, signals, heave, streams, arm, step):
    """:func:`fused_batch_step`'s parallel loop over the blocks of ``LANES`` rows. A
    parallel loop takes its bundles as arguments and flat (numba 0.60-0.68 refuses a
    bundle of bundles, or one unpacked from another, there), so the host bundle comes in
    as its parts and is put together again in the loop."""
    N = emu.state.shape[0]
    active = step.active
    n_groups = (N + LANES - 1) // LANES
    for g in prange(n_groups):
        host = HostArrays(drive, gearing, reference, constants, commands, signals)
        rows = np.empty(LANES, np.int64)
        m = 0
        for i in range(g * LANES, min(N, (g + 1) * LANES)):
            if active[i]:
                rows[m] = i
                m += 1
        if m == 0:
            continue
        v = np.empty((3, m))
        scratch = LaneScratch(
            np.empty((m, emu.state.shape[1])), np.empty((m, emu.command.shape[1])), v[0], v[1],
            np.empty((m, streams.noise_force.shape[2])), v[2], np.empty((LANE_ROWS, LANES)),
        )  # fmt: skip
        _drawn_group_step(rows[:m], scratch, emu, host, heave, streams, arm, step)


@njit(cache=True, fastmath=False)
def fused_batch_step(emu, host, heave, streams, arm, step):
    """:func:`cls_env.period.fused_agent_step` for every row ``i`` with ``step.active[i]``:
    the active rows of each block of ``LANES`` rows side by side (:func:`_group_step`), the
    blocks in parallel threads, each row's disturbances drawn in the same thread
    (:func:`_draw_row`).

    ``emu``, ``host`` and ``heave`` are batches of the single env's bundles
    (:mod:`hardware.bundles`: one row per env); ``streams`` the :class:`RowStreams`
    (row ``i``'s sensor noise is used from ``step.offset[i]``, which is ``streams.pos``);
    ``arm`` is shared; ``step`` is the :class:`BatchStep`."""
    _parallel_blocks(
        emu, host.drive, host.gearing, host.reference, host.constants, host.commands, host.signals, heave,
        streams, arm, step,
    )  # fmt: skip


class TaskGrid(NamedTuple):
    """The task on the agent-step grid (the single env's table, ``CLSCollectiveEnv``): at
    the end of agent step ``k``, time ``time_s[k - 1]``, the reference height and climb rate."""

    time_s: np.ndarray
    height_m: np.ndarray
    climb_mps: np.ndarray
    crash_height_error_m: float
    end_s: float


class StepOutcome(NamedTuple):
    """What one batch step returns per row (written by :func:`step_outcome`).

    Fields
    ------
    obs:
        ``(N, n_obs)`` float32 observations (clipped to the space).
    reward, terminated, truncated:
        ``(N,)``.
    reason:
        ``(N,)`` int64: 0 none, 1 ground contact, 2 height error (:data:`REASONS`).
    href, climb_ref:
        ``(N,)``: the reference height (m) and climb rate (m/s) at each row's time.
    """

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    reason: np.ndarray
    href: np.ndarray
    climb_ref: np.ndarray


#: the actions :func:`read_actions` takes (anything else goes through the checked parser)
_GRIP_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
_BUTTON_DTYPE = np.dtype(np.int64)

#: termination reasons by :attr:`StepOutcome.reason`
REASONS = np.array([None, "ground_contact", "height_error"], dtype=object)
_T, _HGT, _CLB = SIG.time_s, SIG.aircraft_height_m, SIG.aircraft_climb_rate_mps


@njit_noalloc(cache=True)
def step_outcome(sig, hs, k, airborne, grid, obs_index, obs_low, obs_high, rp, lookup, out):
    """Each row's observation, reward and termination after a batch step: the single env's
    rules (``CLSCollectiveEnv.step``: :func:`~cls_env.env.observe`, the task's termination,
    :func:`~cls_env.tasks.step_reward` with the reward constants ``rp``). ``sig`` and ``hs``
    are the rows' signals and heave states, ``k`` their agent steps since reset, ``airborne``
    (updated) whether each has left the ground; ``grid`` the :class:`TaskGrid`. With
    ``lookup`` the references come from the grid, and a row whose time is not on it makes
    the function return False before anything but the references is written (the caller
    then fills ``out.href`` and ``out.climb_ref`` from the task and calls again without)."""
    n_rows = sig.shape[0]
    if lookup:
        for i in range(n_rows):
            j = k[i] - 1
            t = sig[i, _T]
            if j < 0 or j >= grid.time_s.shape[0] or grid.time_s[j] != t:
                return False
            out.href[i] = grid.height_m[j]
            out.climb_ref[i] = grid.climb_mps[j]
    for i in range(n_rows):
        si = sig[i]
        t = si[_T]
        h = hs[i, S_H]
        w = hs[i, S_W]
        si[_HGT] = h
        si[_CLB] = w
        href = out.href[i]
        observe(si, href, obs_index, obs_low, obs_high, out.obs[i])
        if h > 0.05:
            airborne[i] = True
        code = 0
        if airborne[i]:
            if h <= 0.0:
                code = 1
            elif abs(h - href) > grid.crash_height_error_m:
                code = 2
        term = code != 0
        out.reason[i] = code
        out.terminated[i] = term
        out.truncated[i] = (not term) and t >= grid.end_s
        out.reward[i] = step_reward_compiled(
            rp, h, href, out.climb_ref[i], w, si[SIG.grip_force_applied_N], si[SIG.force_frp_filtered_N],
            si[SIG.reference_force_N], si[SIG.reference_force_band_N], term, k[i],
        )  # fmt: skip
    return True


@njit(cache=True, fastmath=False)
def read_actions(grip, ftr, ptr, trim, scale, step, clipped):
    """The batch's actions into ``step`` (a :class:`BatchStep`: the buttons and ``u_hand`` =
    the grip clipped to [-1, 1] times ``scale``) and ``clipped``; 0, or the first bad
    action's number (1 a grip not finite, 2-4 ftr, ptr, trim out of range), which leaves
    the step's arrays partly written."""
    for i in range(grip.shape[0]):
        g = float(grip[i])
        if not math.isfinite(g):
            return 1
        clipped[i] = g < -1.0 or g > 1.0
        step.u_hand[i] = min(max(g, -1.0), 1.0) * scale
        f, p, t = ftr[i], ptr[i], trim[i]
        if f < 0 or f > 1:
            return 2
        if p < 0 or p > 1:
            return 3
        if t < 0 or t > 2:
            return 4
        step.ftr[i] = f == 1
        step.ptr[i] = p == 1
        step.trim_up[i] = t == 1
        step.trim_down[i] = t == 2
    return 0


class CLSCollectiveVectorEnv(VectorEnv):
    """``num_envs`` emulated CLS envs in one compiled parallel step (see module doc).

    Parameters
    ----------
    num_envs:
        Number of envs (rows).
    **env_options:
        Options of :class:`cls_env.env.CLSCollectiveEnv` (the emulator backend only).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, **env_options: Any):
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if env_options.get("backend", "emulator") != "emulator":
            raise ValueError("the vector env batches the emulator backend only")
        env_options = {**env_options, "fused": True, "record": False}
        compile_notice("the batch kernels", 25, VECTOR_KERNELS)  # one line, only on a cold cache
        # the rows never run the single env's step: its kernels' notice would be a false one
        with silenced("the emulator"):
            self.envs = [CLSCollectiveEnv(**env_options) for _ in range(num_envs)]
        e0 = self.envs[0]
        self.num_envs = num_envs
        self.single_observation_space = e0.observation_space
        self.single_action_space = e0.action_space
        self.observation_space = batch_space(e0.observation_space, num_envs)
        self.action_space = batch_space(e0.action_space, num_envs)
        self._key = e0._hand_key
        self._n = e0.n_sub
        n_loop = e0.backend.config.rates.n_loop
        N = num_envs
        # the batch's bundles (hardware.bundles): each env's state in one row, the
        # read-only arrays shared with env 0
        self.emu = stack(e0.backend.kernel_bundle, N)
        self.hostb = stack(e0.host.kernel_bundle, N)
        self.heaveb = stack(e0.heave.bundle, N)
        self.hs = self.heaveb.state
        self.sig = self.hostb.signals
        self.rec = np.zeros((N, self._n, SIG.size))
        # each row's random streams, drawn in the kernel (module doc, RowStreams)
        B = e0.backend.noise_block_periods
        n = self._n
        # the rows' leads spread over half a block, so that few rows draw one on any step
        spread = max(B // n // 2, 1)
        lead = n * (1 + np.arange(N, dtype=np.int64) % spread)
        cap = int(lead.max()) + B
        if not (np.all(lead >= n) and np.all(lead + B <= cap)):  # _draw_row relies on it
            raise RuntimeError(f"noise leads {lead.min()}..{lead.max()} do not fit steps of {n} in {cap}")
        self._noise_rng = [e.backend.noise_stream()[0] for e in self.envs]  # kept alive here
        self._gust_rng = [e.np_random for e in self.envs]
        self.streams = RowStreams(
            _generator_list(self._noise_rng), _generator_list(self._gust_rng), np.zeros((N, cap, n_loop)),
            np.zeros((N, cap)), np.zeros(N, np.int64), np.zeros(N, np.int64), lead, B,
            np.zeros((N, GUST_STATE_SIZE)), np.zeros(GUST_P_SIZE), np.zeros((N, n)),
        )  # fmt: skip
        self._pos = self.streams.pos
        self._batch_step = FastCall(fused_batch_step)
        self._done = np.zeros(N, dtype=bool)
        self._airborne = np.zeros(N, dtype=bool)
        self._k = np.zeros(N, dtype=np.int64)  # agent steps since each row's reset
        # the step's outcome (step_outcome): the task on the step grid, the observation
        # layout, the reward constants and the output rows
        grid_t = np.asarray(e0._href_t, dtype=float)
        self._grid = TaskGrid(
            grid_t, np.asarray(e0._href_v, dtype=float),
            np.broadcast_to(np.asarray(e0.task.reference_climb_rate_mps(grid_t), dtype=float), grid_t.shape).copy(),
            float(e0.task.crash_height_error_m), float(e0._t_end),
        )  # fmt: skip
        self._obs_index, self._obs_low, self._obs_high = e0._obs_index, e0._obs_low, e0._obs_high
        self._rp = e0._reward.params
        n_obs = self._obs_index.size
        self._out = StepOutcome(
            np.zeros((N, n_obs), np.float32), np.zeros(N), np.zeros(N, bool), np.zeros(N, bool),
            np.zeros(N, np.int64), np.zeros(N), np.zeros(N),
        )  # fmt: skip
        self._outcome = FastCall(step_outcome)
        fmax = e0.max_grip_force_N
        # the action's scale: the hand position target (m) or the grip force (N) at +-1
        self._u_scale = (e0.half_travel_m + fmax / e0.arm[2]) if e0.action_mode == "hand" else fmax
        self._step = BatchStep(
            np.zeros(N, bool), np.zeros(N, bool), np.zeros(N, bool), np.zeros(N, bool), np.zeros(N),
            np.zeros(N, bool), self._pos, self.rec,
        )  # fmt: skip
        #: agent steps of a whole episode (every row flies the same task)
        self.max_episode_steps = e0.max_episode_steps
        self.metadata = {**type(self).metadata, "render_fps": e0.agent_hz}

    # -- pickling: numba's typed lists do not pickle; they are made again from the
    # generators, which pickle with the envs that own them (the same objects)
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["streams"] = self.streams._replace(noise_rng=None, gust_rng=None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.streams = self.streams._replace(
            noise_rng=_generator_list(self._noise_rng), gust_rng=_generator_list(self._gust_rng)
        )

    # -- row <-> single env ----------------------------------------------------------
    def _load_row(self, i: int) -> None:
        e = self.envs[i]
        load_row(self.emu, i, e.backend.kernel_bundle)
        load_row(self.hostb, i, e.host.kernel_bundle)
        load_row(self.heaveb, i, e.heave.bundle)

    def _reset_row(self, i: int, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        e = self.envs[i]
        ob = e.reset(seed=seed, options=options)[0]
        self._load_row(i)
        self._airborne[i] = e._airborne
        self._k[i] = 0
        # the row's streams continue where the reset env's are: the backend's new generator
        # (and any noise it has drawn), the env's generator and its gust filter
        st = self.streams
        rng, nf, na = e.backend.noise_stream()
        r = na.shape[0]
        st.noise_force[i, :r] = nf
        st.noise_accel[i, :r] = na
        st.pos[i] = 0
        st.end[i] = r
        gust = e._gust
        if gust.rng is not self._gust_rng[i]:
            self._gust_rng[i] = gust.rng
            _set_generator(st.gust_rng, i, gust.rng)
        self._noise_rng[i] = rng
        _set_generator(st.noise_rng, i, rng)
        st.gust_state[i] = gust.state
        st.gust_p[:] = gust.p
        return ob

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            if len(seed) != self.num_envs:
                raise ValueError(f"seed must be an int or a list of {self.num_envs} ints, got {len(seed)}")
            seeds = list(seed)
        obs = np.zeros((self.num_envs, *self.single_observation_space.shape), np.float32)
        for i, s in enumerate(seeds):
            obs[i] = self._reset_row(i, s, options)
        self._done[:] = False
        return obs, {}

    def _parse_actions(self, actions) -> tuple[BatchStep, np.ndarray]:
        """The step's :class:`BatchStep` and the rows whose grip action was clipped; a
        ValueError naming the action for anything the action space does not hold."""
        N = self.num_envs
        if not isinstance(actions, dict) or set(actions) != {self._key, "ftr", "ptr", "trim"}:
            got = sorted(map(str, actions)) if isinstance(actions, dict) else type(actions).__name__
            raise ValueError(
                f"actions must be a dict with keys {sorted([self._key, 'ftr', 'ptr', 'trim'])}, got {got}"
            )
        grip = real_array(actions[self._key], f"actions[{self._key!r}]").reshape(N)
        if not np.all(np.isfinite(grip)):
            raise ValueError(f"actions[{self._key!r}] must be finite")
        clipped = (grip < -1) | (grip > 1)
        grip = np.clip(grip, -1.0, 1.0)
        ints = {}
        for name, hi in (("ftr", 2), ("ptr", 2), ("trim", 3)):
            a = np.asarray(actions[name]).reshape(N)
            if a.dtype.kind not in "iubf" or (a.dtype.kind == "f" and not np.array_equal(a, np.round(a))):
                raise ValueError(f"actions[{name!r}] must be integers in 0..{hi - 1}")
            if N and (a.min() < 0 or a.max() >= hi):
                raise ValueError(f"actions[{name!r}] must be integers in 0..{hi - 1}")
            ints[name] = a.astype(np.int64)
        step = BatchStep(
            ints["ftr"] == 1, ints["ptr"] == 1, ints["trim"] == 1, ints["trim"] == 2, grip * self._u_scale,
            ~self._done, self._pos, self.rec,
        )  # fmt: skip
        return step, clipped

    def _fast_actions(self, actions) -> tuple[BatchStep, np.ndarray] | None:
        """:meth:`_parse_actions` for the common well-formed actions (C-contiguous numpy
        arrays: the grip float32 or float64 of shape (N, 1) or (N,), the buttons int64 of
        shape (N,), as the action space samples them) in compiled code
        (:func:`read_actions`); None sends anything else, and any value out of range, to
        :meth:`_parse_actions`, which names what is wrong."""
        N = self.num_envs
        if type(actions) is not dict or len(actions) != 4:
            return None
        try:
            g, f, p, tr = actions[self._key], actions["ftr"], actions["ptr"], actions["trim"]
        except KeyError:
            return None
        # the dtypes and layouts read_actions is compiled for (cls-env warmup compiles both)
        if type(g) is not np.ndarray or g.dtype not in _GRIP_DTYPES or g.shape not in ((N, 1), (N,)):
            return None
        if not g.flags.c_contiguous:
            return None
        for b in (f, p, tr):
            if type(b) is not np.ndarray or b.dtype != _BUTTON_DTYPE or b.shape != (N,) or not b.flags.c_contiguous:
                return None
        st = self._step
        np.logical_not(self._done, out=st.active)
        clipped = np.empty(N, bool)
        if read_actions(g.reshape(N), f, p, tr, self._u_scale, st, clipped) != 0:
            return None
        return st, clipped

    def step(self, actions: dict[str, np.ndarray]):
        e0 = self.envs[0]
        parsed = self._fast_actions(actions)
        step, clipped = parsed if parsed is not None else self._parse_actions(actions)
        active = step.active
        self._batch_step(self.emu, self.hostb, self.heaveb, self.streams, e0.arm_model, step)
        self._k += active
        # observation, reward and termination of every row in compiled code, by the single
        # env's rules (step_outcome); a row off the task's step grid takes the task's functions
        out = self._out
        if not self._outcome(
            self.sig, self.hs, self._k, self._airborne, self._grid, self._obs_index, self._obs_low,
            self._obs_high, self._rp, True, out,
        ):  # fmt: skip
            t = self.sig[:, SIG.time_s]
            out.href[:] = e0.task.reference_height_m(t)
            out.climb_ref[:] = e0.task.reference_climb_rate_mps(t)
            self._outcome(
                self.sig, self.hs, self._k, self._airborne, self._grid, self._obs_index, self._obs_low,
                self._obs_high, self._rp, False, out,
            )  # fmt: skip
        obs, rew = out.obs.copy(), out.reward.copy()
        term, trunc = out.terminated.copy(), out.truncated.copy()
        reasons = REASONS[out.reason]
        for i in np.nonzero(self._done)[0]:  # NEXT_STEP autoreset of the envs done last step
            obs[i] = self._reset_row(int(i))
            rew[i] = 0.0
            term[i] = trunc[i] = False
            reasons[i] = None
        self._done = term | trunc
        infos = {
            "aircraft_height_m": self.hs[:, 2].copy(),
            "position_frp_m": self.sig[:, SIG.position_frp_m].copy(),
            "force_frp_N": self.sig[:, SIG.force_frp_N].copy(),
            "reference_force_N": self.sig[:, SIG.reference_force_N].copy(),
            "action_clipped": clipped,
            "termination_reason": reasons,
        }
        return obs, rew, term, trunc, infos

    def close_extras(self, **kwargs: Any) -> None:
        for e in self.envs:
            e.close()
