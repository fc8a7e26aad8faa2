"""Test stand-ins: a minimal CLS, a step-counting CLS, and a fault-injecting UDP proxy.

None of this is the emulator. :class:`LinearLeverBackend` is a 1-DOF spring–damper lever (explicit Euler at the
control period) that honours the :class:`hardware.backend.Backend` contract closely
enough to check that bytes reach the model and come back: trim, scale, move-back,
friction, damping and force offset all change its motion in the right direction. Its
numbers are not calibrated against anything. Protocol tests use it because it is fast
and needs no compiled code; physics tests use :class:`hardware.emulator.EmulatorBackend`.

:class:`CountingBackend` reports its own step count in both the position and the force,
in disjoint ranges, so that a test can tell from any value which quantity and which step
it is (:func:`decode_position_step`, :func:`decode_force_step`): the truth for checking
that a client never takes one reply for another.

:class:`FaultProxy` is a UDP proxy on 127.0.0.1 between a client and a server that drops,
delays, jitters, duplicates and reorders datagrams with a seeded generator. It is bounded:
it stops by itself after ``max_seconds`` or ``max_datagrams``.
"""

from __future__ import annotations

import heapq
import ipaddress
import math
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..backend import Commands, Measurement
from ..params import SpringProfile, get_profile
from .calibration import travel_rad_for_profile

__all__ = [
    "LinearLeverBackend",
    "linear_lever_factory",
    "CountingBackend",
    "counting_factory",
    "decode_position_step",
    "decode_force_step",
    "FaultProxy",
    "ProxyFaults",
]


class LinearLeverBackend:
    """1-DOF lever: ``J a = offset + hand - k s (x - trim) BP - c v - f sign(v)``.

    Parameters
    ----------
    profile:
        Spring profile; only its travel is used (``travel_rad``).
    control_period_s:
        Step, s.
    inertia_kgm2, stiffness_Nm_per_rad, damping_Nms_per_rad_per_setting,
    friction_Nm_per_unit:
        Model constants (arbitrary but physically signed).
    """

    def __init__(
        self,
        profile: str | SpringProfile = "fly-by-wire",
        control_period_s: float = 1e-3,
        inertia_kgm2: float = 25.0,
        stiffness_Nm_per_rad: float = 80.0,
        damping_Nms_per_rad_per_setting: float = 2.0,
        friction_Nm_per_unit: float = 0.05,
    ) -> None:
        self.profile = get_profile(profile)
        self.travel_rad = travel_rad_for_profile(self.profile)
        self.control_period_s = control_period_s
        self._J = inertia_kgm2
        self._k = stiffness_Nm_per_rad
        self._c = damping_Nms_per_rad_per_setting
        self._f = friction_Nm_per_unit
        self._x = 0.0
        self._v = 0.0
        self._t = 0.0
        self._torque = 0.0
        self.steps = 0
        self.last_commands: Commands | None = None
        self.last_hand_torque_Nm = 0.0

    def reset(self, *, seed: int | None = None, hinge_angle_rad: float | None = None) -> Measurement:
        _ = np.random.default_rng(seed)  # deterministic model; seed accepted for the contract
        self._x = 0.0 if hinge_angle_rad is None else float(hinge_angle_rad)
        self._v = 0.0
        self._t = 0.0
        self._torque = 0.0
        self.steps = 0
        return self._measure()

    def exchange(self, commands: Commands, hand_torque_Nm: float = 0.0) -> Measurement:
        commands.validate(self.travel_rad)
        dt = self.control_period_s
        spring = (
            self._k * commands.scale_percent / 100.0 * (self._x - commands.trim_rad)
            if commands.move_back
            else 0.0
        )
        damping = self._c / commands.damping_setting * self._v
        fric = self._f * commands.friction_setting * math.tanh(self._v / 1e-3)
        a = (commands.force_offset_Nm + hand_torque_Nm - spring - damping - fric) / self._J
        self._v += a * dt
        self._x += self._v * dt
        lim = 1.05 * self.travel_rad  # soft stops just beyond the travel
        if abs(self._x) > lim:
            self._x = math.copysign(lim, self._x)
            self._v = 0.0
        # The hinge load cell sees the hand (the emulator adds gravity and inertia).
        self._torque = hand_torque_Nm
        self._t += dt
        self.steps += 1
        self.last_commands = commands
        self.last_hand_torque_Nm = hand_torque_Nm
        return self._measure()

    def _measure(self) -> Measurement:
        return Measurement(self._t, self._x, self._torque, hinge_rate_rad_s=self._v)

    def close(self) -> None:
        pass


def linear_lever_factory(profile: SpringProfile, seed: int | None = None) -> LinearLeverBackend:
    """Backend factory for :class:`~hardware.cls2sim.server.Cls2SimServer` (picklable)."""
    return LinearLeverBackend(profile)


# ------------------------------------------------------------------------ counting CLS

#: Step encoding of :class:`CountingBackend`: normalised position 0.25 + s / 2**16 and
#: normalised force -(0.25 + s / 2**16), s = step count mod 2**15 (exact in float32).
_STEP_SCALE = 2.0**-16
_STEP_WRAP = 2**15
_FORCE_FULL_SCALE_NM = 20.0  # Calibration.force_full_scale_Nm (the default)


class CountingBackend:
    """A CLS whose measurements are its step count: position and force say which step
    they were taken at, and which quantity they are (position > 0, force < 0).

    Works with the default :class:`~hardware.cls2sim.calibration.Calibration`
    (``force_full_scale_Nm`` 20 N m). Commands are accepted and ignored.
    """

    def __init__(self, profile: str | SpringProfile = "fly-by-wire", control_period_s: float = 1e-3) -> None:
        self.profile = get_profile(profile)
        self.travel_rad = travel_rad_for_profile(self.profile)
        self.control_period_s = control_period_s
        self.steps = 0

    def reset(self, *, seed: int | None = None, hinge_angle_rad: float | None = None) -> Measurement:
        self.steps = 0
        return self._measure()

    def exchange(self, commands: Commands, hand_torque_Nm: float = 0.0) -> Measurement:
        self.steps += 1
        return self._measure()

    def _measure(self) -> Measurement:
        k = (self.steps % _STEP_WRAP) * _STEP_SCALE
        return Measurement(
            self.steps * self.control_period_s,
            (0.25 + k) * self.travel_rad,
            -(0.25 + k) * _FORCE_FULL_SCALE_NM,
        )

    def close(self) -> None:
        pass


def counting_factory(profile: SpringProfile, seed: int | None = None) -> CountingBackend:
    """Backend factory for :class:`~hardware.cls2sim.server.Cls2SimServer` (picklable)."""
    return CountingBackend(profile)


def decode_position_step(hinge_angle_rad: float, travel_rad: float) -> int | None:
    """The step a :class:`CountingBackend` position came from, or None if it is not one
    (e.g. a force value taken for a position)."""
    k = (hinge_angle_rad / travel_rad - 0.25) / _STEP_SCALE
    s = round(k)
    return s if 0 <= s < _STEP_WRAP and abs(k - s) < 1e-3 else None


def decode_force_step(
    hinge_torque_Nm: float, force_full_scale_Nm: float = _FORCE_FULL_SCALE_NM
) -> int | None:
    """The step a :class:`CountingBackend` force came from, or None if it is not one."""
    k = (-hinge_torque_Nm / force_full_scale_Nm - 0.25) / _STEP_SCALE
    s = round(k)
    return s if 0 <= s < _STEP_WRAP and abs(k - s) < 1e-3 else None


# ------------------------------------------------------------------------ fault proxy


@dataclass
class ProxyFaults:
    """Fault rates of a :class:`FaultProxy`, per datagram, in both directions.

    Attributes
    ----------
    drop, duplicate, reorder:
        Probabilities (0..1). A duplicate is a second copy with its own delay; a reordered
        datagram is held until the next one in its direction has gone (or ``hold_s``).
    delay_s, jitter_s:
        Every datagram is forwarded after ``delay_s + U(0, jitter_s)``.
    hold_s:
        Longest hold of a reordered datagram, s.
    """

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    hold_s: float = 0.002

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"ProxyFaults.{name} must be a probability in [0, 1], got {v}")
        for name in ("delay_s", "jitter_s", "hold_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"ProxyFaults.{name} must be in [0, 1] s, got {v}")


@dataclass
class _Counts:
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    seen: int = 0
    by_direction: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})


class FaultProxy:
    """A seeded, bounded UDP fault injector on 127.0.0.1 between one client and a server.

    The client sends to :attr:`port`; the proxy forwards to ``server_port`` from its own
    socket and sends the replies back to the client's address (the last one seen).

    Parameters
    ----------
    server_port:
        The server's UDP port on 127.0.0.1.
    faults:
        :class:`ProxyFaults` (default: none, a plain relay).
    seed:
        Seed of the fault generator.
    max_seconds, max_datagrams:
        The proxy stops by itself after this long or this many datagrams received.
    """

    def __init__(
        self,
        server_port: int,
        faults: ProxyFaults | None = None,
        *,
        seed: int = 0,
        max_seconds: float = 60.0,
        max_datagrams: int = 1_000_000,
        server_host: str = "127.0.0.1",
    ) -> None:
        if not ipaddress.ip_address(server_host).is_loopback:
            raise ValueError(f"FaultProxy works on loopback only, got server_host={server_host!r}")
        if not (math.isfinite(max_seconds) and 0 < max_seconds <= 3600):
            raise ValueError(f"max_seconds must be in (0, 3600], got {max_seconds}")
        self.faults = faults or ProxyFaults()
        self.counts = _Counts()
        self._rng = random.Random(seed)
        self._server = (server_host, server_port)
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(("127.0.0.1", 0))
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.bind(("127.0.0.1", 0))
        self._client: tuple[str, int] | None = None
        self._max_seconds = max_seconds
        self._max_datagrams = max_datagrams
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._held: dict[str, tuple[float, bytes] | None] = {"up": None, "down": None}
        self._seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fault-proxy", daemon=True)

    @property
    def port(self) -> int:
        """The port clients send to."""
        return self._front.getsockname()[1]

    def start(self) -> FaultProxy:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self._front.close()
        self._back.close()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _schedule(self, direction: str, data: bytes, now: float) -> None:
        f = self.faults
        self._seq += 1
        t = now + f.delay_s + (self._rng.random() * f.jitter_s if f.jitter_s else 0.0)
        heapq.heappush(self._queue, (t, self._seq, direction, data))

    def _accept(self, direction: str, data: bytes, now: float) -> None:
        f, rng, c = self.faults, self._rng, self.counts
        c.seen += 1
        c.by_direction[direction] += 1
        if f.drop and rng.random() < f.drop:
            c.dropped += 1
            return
        copies = 2 if f.duplicate and rng.random() < f.duplicate else 1
        c.duplicated += copies - 1
        held = self._held[direction]
        if held is None and f.reorder and rng.random() < f.reorder:
            c.reordered += 1
            self._held[direction] = (now + f.hold_s, data)
            if copies == 2:
                self._schedule(direction, data, now)
            return
        for _ in range(copies):
            self._schedule(direction, data, now)
        if held is not None:  # the held one goes after this one
            self._held[direction] = None
            self._seq += 1
            last = max((q[0] for q in self._queue if q[2] == direction), default=now)
            heapq.heappush(self._queue, (last, self._seq, direction, held[1]))

    def _release_held(self, now: float) -> None:
        for d, held in self._held.items():
            if held is not None and held[0] <= now:
                self._held[d] = None
                self._schedule(d, held[1], now)

    def _send_due(self, now: float) -> None:
        q = self._queue
        while q and q[0][0] <= now:
            _, _, direction, data = heapq.heappop(q)
            try:
                if direction == "up":
                    self._back.sendto(data, self._server)
                elif self._client is not None:
                    self._front.sendto(data, self._client)
                self.counts.forwarded += 1
            except OSError:
                pass

    def _run(self) -> None:
        end = time.monotonic() + self._max_seconds
        socks = [self._front, self._back]
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= end or self.counts.seen >= self._max_datagrams:
                break
            due = [end]
            if self._queue:
                due.append(self._queue[0][0])
            due += [h[0] for h in self._held.values() if h is not None]
            timeout = min(max(min(due) - now, 0.0), 0.05)
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):
                break
            now = time.monotonic()
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self._front:
                    if addr[0] != "127.0.0.1":
                        continue
                    self._client = (addr[0], addr[1])
                    self._accept("up", data, now)
                elif (addr[0], addr[1]) == self._server:
                    self._accept("down", data, now)
            self._release_held(now)
            self._send_due(now)
