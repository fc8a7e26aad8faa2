"""The CLS2Sim UDP client: a :class:`hardware.backend.Backend` for a real or emulated CLS.

:class:`Cls2SimBackend` drives one collective axis (bit 0x08) of a CLS2Sim (Brunner's
remote-control protocol v2, ``shared/design/CLS2SIM_PROTOCOL.md``) or of the project's
:class:`~hardware.cls2sim.server.Cls2SimServer`.

One control period (:meth:`Cls2SimBackend.exchange`)
------------------------------------------------------
1. write the settings whose wire value changed since the last acknowledged write
   (trim 0x90, scale 0x20, friction 0x26 or 0x25, move-back 0x40, damping pair if
   configured), and the force offset 0xD0 **every** period, because it carries the
   injected hand torque: offset sent = ``commands.force_offset_Nm + hand_torque_Nm``;
2. read the applied force (0xD0 / 0x21 normalised, or 0x20 internal units);
3. read the position (0xD0 / 0x11) **last**: the project server's lock-step mode
   advances one control period on that read.

All replies of a period must arrive within ``timeout_s`` of its start (default: one
control period). Otherwise the period is lost: the measurement is the last good one with
``fresh=False`` (never reused as fresh) and the remaining requests of the period are not
sent. A request is re-sent up to ``max_retries`` times within that window. After
``link_loss_s`` of consecutive lost periods, :class:`~hardware.backend.LinkLostError`
is raised, after a best-effort attempt to leave the axis safe (force offset 0,
autopilot off).

Reply matching
--------------
With ``message_id=True`` (CLS2Sim's "Message Identifier" option), each request carries a
uint32 id (a retry re-uses its id) and only the reply with that id is accepted; replies
with the id of an earlier request are dropped as stale (and counted late if that request
had timed out), anything else is foreign. Without message ids, UDP replies carry no
identity: the client drains the socket before each request and matches replies to
requests in order (the oldest unanswered request first), expiring unanswered requests
after ``late_window_s``. That copes with loss and uniform delay; a reordered reply or
a duplicate that arrives after the next request was sent cannot be recognised. **Use
message ids when the network can reorder or duplicate datagrams.**

Counters (:attr:`Cls2SimBackend.stats`, reset by :meth:`~Cls2SimBackend.reset`):
``sent``, ``received``, ``lost`` (requests without reply in time), ``late`` (replies
that came after their request had timed out), ``dropped_stale`` (replies to earlier
requests, duplicates), ``dropped_foreign`` (other senders, unparseable, unexpected
shape or id), ``retries``, ``stale_periods``, ``exchanges``.

[UNKNOWN] items are never sent unless configured: damping is written only with
``damping_ids`` given (the project server's IDs are
:data:`~hardware.cls2sim.codec.DEFAULT_DAMPING_IDS`); the node id is not checked unless
``node_id`` is given. TCP is offered with a project framing convention
(:mod:`hardware.cls2sim.framing`; the protocol page gives none).
"""

from __future__ import annotations

import ipaddress
import logging
import math
import socket
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Literal

from ..backend import BackendError, Commands, LinkLostError, Measurement
from ..params import SpringProfile
from . import codec
from .calibration import Calibration, travel_rad_for_profile
from .codec import AXES, DATA, OVERRIDES, STATUS_OK, Cls2SimParseError
from .framing import FrameReader, frame

__all__ = ["Cls2SimBackend", "LinkStats", "DEFAULT_PORT", "DEFAULT_OVERRIDES"]

log = logging.getLogger(__name__)

#: UDP port used by nearly every public client ([INFERRED], §1.3).
DEFAULT_PORT = 15090
#: Overrides taken at reset, by name in :data:`~hardware.cls2sim.codec.OVERRIDES`:
#: scale and trim (the client owns them), autopilot enable (kept off), vibration
#: (the cn bridge sends it before writing force offsets).
DEFAULT_OVERRIDES: tuple[str, ...] = ("force_scale", "trim_position", "autopilot_enable", "vibration")


@dataclass
class LinkStats:
    """Datagram and period counters of a :class:`Cls2SimBackend` (see module doc)."""

    sent: int = 0
    received: int = 0
    lost: int = 0
    late: int = 0
    dropped_stale: int = 0
    dropped_foreign: int = 0
    retries: int = 0
    stale_periods: int = 0
    exchanges: int = 0
    late_starts: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass
class _Pending:
    """A request sent and not yet answered."""

    key: int  # message id, or a sequence number without message ids
    parse: Callable[[bytes], Any]
    sent_at: float
    given_up: bool = False


class _Timeout(Exception):
    pass


class Cls2SimBackend:
    """Backend over the CLS2Sim remote-control protocol v2, UDP.

    Parameters
    ----------
    host, port:
        Address of CLS2Sim (or the project server). Default port 15090 ([INFERRED]).
    timeout_s:
        Reply window of one control period, s: every reply of an exchange must arrive
        within this time of the exchange's start. Default ``control_period_s``.
    link_loss_s:
        Raise :class:`LinkLostError` after this long of consecutive lost periods, s.
    calibration:
        Wire ↔ hinge units; default :class:`Calibration` for ``travel_rad``.
    profile:
        Spring profile whose travel gives the default ``travel_rad``.
    travel_rad:
        Axis half travel at the hinge, rad (normalised position 1).
    control_period_s:
        Nominal control period, s (``Measurement.time_s`` advances by it per exchange).
    message_id:
        Prefix requests with a uint32 message id (must match CLS2Sim's option).
    pipeline:
        With ``message_id``: send all of a period's requests back to back and then collect
        their replies (one round trip per period instead of one per request; missing ones
        are resent within the window). Without message ids requests are sequential.
    pace:
        Start each exchange on an absolute schedule at the control rate (default). A real
        CLS2Sim runs in real time, so the host's periods must last ``control_period_s``
        (the drive model's rates and filters count in periods); an exchange more than a
        period late re-anchors the schedule and is counted in ``stats.late_starts``. Turn
        it off only against a lock-step server, whose time the client itself drives.
    busy_wait:
        Over UDP, wait for the replies by polling the non-blocking socket instead of
        sleeping in the kernel (default False). The wait is at most the reply window of
        each period; on a virtual machine waking a sleeping thread costs tens of
        microseconds per reply (measured here: ~95 us less per three-datagram exchange).
        Use it only when the host loop has a core to itself (``cls-env bench-loop`` pins
        the loop and the server and turns it on): a spinning client that shares its core
        with the server starves it (13 % missed deadlines unpinned, measured).
    transport:
        ``"udp"`` (default) or ``"tcp"``, framed as in :mod:`hardware.cls2sim.framing` (a
        project convention: confirm it on a real CLS2Sim before use there).
    max_retries:
        Re-sends of an unanswered request within the reply window.
    connect_timeout_s:
        Reply window of each request during :meth:`reset`, s.
    late_window_s:
        Without message ids, how long an unanswered request may still be answered late
        (its reply is then recognised and dropped), s. Default ``max(0.05, 20 timeout)``.
    damping_ids:
        ``(numerator_id, denominator_id)`` of the damping settings (Float). [UNKNOWN] on
        a real CLS2Sim, so None (default) does not send damping; use
        :data:`~hardware.cls2sim.codec.DEFAULT_DAMPING_IDS` with the project server.
    friction_id:
        ``"friction_engineering"`` (0x26, Float N m, default) or ``"friction"``
        (0x25, UInt16 internal units).
    force_id:
        ``"force_normalised"`` (0x21, default; seen working on real hardware) or
        ``"force"`` (0x20, Int32 internal units).
    node_id:
        Expected node id in data records; None accepts any ([UNKNOWN]).
    overrides:
        Override names taken at reset.
    select_profile:
        CLS2Sim profile name selected (0xCF) at reset, before the settings; None: none.
    safe_on_link_loss:
        On link loss (and :meth:`close`), try to send force offset 0 and autopilot off.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        timeout_s: float | None = None,
        link_loss_s: float = 0.2,
        calibration: Calibration | None = None,
        profile: str | SpringProfile = "fly-by-wire",
        travel_rad: float | None = None,
        control_period_s: float = 1e-3,
        message_id: bool = False,
        max_retries: int = 1,
        connect_timeout_s: float = 1.0,
        late_window_s: float | None = None,
        damping_ids: tuple[int, int] | None = None,
        pipeline: bool = True,
        transport: str = "udp",
        pace: bool = True,
        busy_wait: bool = False,
        friction_id: Literal["friction_engineering", "friction"] = "friction_engineering",
        force_id: Literal["force_normalised", "force"] = "force_normalised",
        node_id: int | None = None,
        overrides: tuple[str, ...] = DEFAULT_OVERRIDES,
        select_profile: str | None = None,
        safe_on_link_loss: bool = True,
    ) -> None:
        if not 0 < port <= 65535:
            raise ValueError(f"port must be in 1..65535, got {port}")
        for name, v in (
            ("control_period_s", control_period_s),
            ("link_loss_s", link_loss_s),
            ("connect_timeout_s", connect_timeout_s),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0 s, got {v!r}")
        if timeout_s is None:
            timeout_s = control_period_s
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s must be a finite number > 0 s, got {timeout_s!r}")
        if max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries}")
        if travel_rad is None:
            travel_rad = (
                calibration.travel_rad if calibration is not None else travel_rad_for_profile(profile)
            )
        if calibration is None:
            calibration = Calibration(travel_rad=travel_rad)
        elif not math.isclose(calibration.travel_rad, travel_rad, rel_tol=1e-12):
            raise ValueError(
                f"calibration.travel_rad={calibration.travel_rad} disagrees with "
                f"travel_rad={travel_rad}; give one or make them equal"
            )
        if friction_id not in ("friction_engineering", "friction"):
            raise ValueError(f"friction_id must be 'friction_engineering' or 'friction', got {friction_id!r}")
        if force_id not in ("force_normalised", "force"):
            raise ValueError(f"force_id must be 'force_normalised' or 'force', got {force_id!r}")
        for name in overrides:
            OVERRIDES.by_name(name)
        self.host = host
        self.port = port
        self.timeout_s = float(timeout_s)
        self.link_loss_s = float(link_loss_s)
        self.calibration = calibration
        self.travel_rad = float(travel_rad)
        self.control_period_s = float(control_period_s)
        self.message_id = bool(message_id)
        self.max_retries = int(max_retries)
        self.connect_timeout_s = float(connect_timeout_s)
        self.late_window_s = max(0.05, 20 * self.timeout_s) if late_window_s is None else float(late_window_s)
        self.damping_ids = damping_ids
        self.pipeline = bool(pipeline)
        self.pace = bool(pace)
        self.busy_wait = bool(busy_wait)
        self._next_start: float | None = None
        if transport not in ("udp", "tcp"):
            raise ValueError(f"transport must be 'udp' or 'tcp', got {transport!r}")
        self.transport = transport
        self._frames = FrameReader()
        self._inbox: deque[bytes] = deque()
        self.node_id = node_id
        self.overrides = tuple(overrides)
        self.select_profile = select_profile
        self.safe_on_link_loss = safe_on_link_loss
        self._table = codec.build_settings_table(damping_ids)
        self._friction_spec = self._table.by_name(friction_id)
        self._force_spec = DATA.by_name(force_id)
        self._mask = AXES.collective.id
        self.stats = LinkStats()
        self._sock: socket.socket | None = None
        self._server_addr: tuple[str, int] | None = None
        self._next_key = 1
        self._pending: deque[_Pending] = deque()
        self._answered: deque[int] = deque(maxlen=256)
        self._sent_values: dict[int, Any] = {}
        # per-period hot path (exchange): the reply parsers, and the settings of the last
        # validated commands (everything but the force offset, which changes every period)
        self._parse_force = self._data_parser(self._force_spec)
        self._parse_position = self._data_parser(DATA.position)
        self._wired_key: tuple | None = None
        self._wired: list[tuple[codec.ItemSpec, Any]] = []
        self._period = 0
        self._last: Measurement | None = None
        self._fail_since: float | None = None
        self._lost_link = False

    # ------------------------------------------------------------------ lifecycle
    def _open(self) -> None:
        if self._sock is not None:
            return
        try:
            infos = socket.getaddrinfo(self.host, self.port, socket.AF_INET, socket.SOCK_DGRAM)
        except socket.gaierror as e:
            raise BackendError(f"cannot resolve CLS2Sim host {self.host!r}: {e}") from e
        addr = infos[0][4]
        self._server_addr = (addr[0], addr[1])
        if self.transport == "tcp":
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.settimeout(self.connect_timeout_s)
            try:
                sock.connect(self._server_addr)
            except OSError as e:
                sock.close()
                raise LinkLostError(f"cannot connect to CLS2Sim at tcp://{addr[0]}:{addr[1]}: {e}") from e
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
            self._frames = FrameReader()
            self._inbox.clear()
            self._sock = sock
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Bind on loopback when the server is local, so nothing listens beyond it.
        if ipaddress.ip_address(addr[0]).is_loopback:
            sock.bind((addr[0], 0))
        sock.setblocking(False)
        self._sock = sock

    def close(self) -> None:
        """Leave the axis safe (best effort) and close the socket (idempotent)."""
        if self._sock is None:
            return
        if self.safe_on_link_loss and not self._lost_link:
            self._send_safe()
        self._sock.close()
        self._sock = None

    def __enter__(self) -> Cls2SimBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def local_address(self) -> tuple[str, int]:
        """The client's own UDP address (after :meth:`reset`)."""
        if self._sock is None:
            raise RuntimeError("not connected: call reset() first")
        return self._sock.getsockname()

    def reset(self, *, seed: int | None = None, hinge_angle_rad: float | None = None) -> Measurement:
        """Connect, take the overrides, write all settings, return a first measurement.

        The settings written are those of ``Commands(trim_rad=hinge_angle_rad)`` (the
        :class:`~hardware.backend.Commands` defaults), force offset 0 and autopilot off.

        Parameters
        ----------
        seed:
            Ignored: a remote CLS is not deterministic (accepted for the contract).
        hinge_angle_rad:
            Initial trim position, rad. A real lever cannot be placed; with move-back on,
            the feel pulls it there. The first measurement is taken right away, not
            after the lever has arrived.

        Raises
        ------
        LinkLostError
            If a request of the start-up sequence gets no reply within ``connect_timeout_s``
            (after retries).
        BackendError
            If CLS2Sim rejects a request (non-zero status).
        ValueError
            If ``hinge_angle_rad`` is outside the travel.
        """
        del seed
        trim = 0.0 if hinge_angle_rad is None else float(hinge_angle_rad)
        initial = Commands(trim_rad=trim)
        initial.validate(self.travel_rad)
        self._open()
        self._next_start = None
        self.stats = LinkStats()
        self._pending.clear()
        self._answered.clear()
        self._sent_values.clear()
        self._period = 0
        self._fail_since = None
        self._lost_link = False
        self._last = None
        budget = self.connect_timeout_s
        if self.select_profile is not None:
            self._checked_status(
                lambda k: codec.pack_profile_select(self.select_profile, msg_id=k),
                f"profile select {self.select_profile!r}",
                budget,
            )
        for name in self.overrides:
            oid = OVERRIDES.by_name(name).id
            self._checked_status(
                lambda k, oid=oid: codec.pack_override(self._mask, oid, msg_id=k),
                f"override {name}",
                budget,
            )
        # Write everything right after connecting (Brunner's advice, §1.5).
        self._wired_key = None  # the calibration may have changed since the last reset
        writes = [(self._table.autopilot_enable, 0)] + self._wire_settings(initial, 0.0)
        for spec, value in writes:
            self._checked_status(
                lambda k, s=spec, v=value: codec.pack_settings_write(
                    self._mask, s.id, v, msg_id=k, table=self._table
                ),
                f"setting {spec.name}={value!r}",
                budget,
            )
            self._sent_values[spec.id] = value
        force = self._checked_read(self._force_spec, budget)
        pos = self._checked_read(DATA.position, budget)
        self._last = self._measurement(pos, force, 0.0)
        return self._last

    # ------------------------------------------------------------------ exchange
    def exchange(self, commands: Commands, hand_torque_Nm: float = 0.0) -> Measurement:
        """One control period: changed settings + force offset, force read, position read.

        Returns
        -------
        Measurement
            ``fresh=False`` (last good values) if any reply missed the reply window.

        Raises
        ------
        ValueError
            Invalid commands or hand torque (nothing is sent).
        LinkLostError
            After ``link_loss_s`` of consecutive lost periods, or if the link was lost.
        BackendError
            Not connected, or CLS2Sim rejected a request.
        """
        if self._sock is None or self._last is None:
            raise BackendError("Cls2SimBackend not connected: call reset() first")
        if self._lost_link:
            raise LinkLostError(
                f"link to CLS2Sim at {self.host}:{self.port} was lost; call reset() to reconnect"
            )
        if not math.isfinite(hand_torque_Nm):
            raise ValueError(f"hand_torque_Nm must be finite, got {hand_torque_Nm!r}")
        writes = self._wire_settings_cached(commands, hand_torque_Nm)  # may raise ValueError
        if self.pace:
            self._wait_for_period()
        t0 = time.monotonic()
        deadline = t0 + self.timeout_s
        self._period += 1
        self.stats.exchanges += 1
        ok = True
        force = pos = 0.0
        try:
            if self.message_id and self.pipeline:
                force, pos = self._exchange_pipelined(writes, deadline)
                writes = []
            for spec, value in writes:
                if spec.id != self._table.force_offset.id and self._sent_values.get(spec.id) == value:
                    continue
                self._sent_values.pop(spec.id, None)  # unknown until acknowledged
                reply = self._transact(
                    lambda k, s=spec, v=value: codec.pack_settings_write(
                        self._mask, s.id, v, msg_id=k, table=self._table
                    ),
                    self._parse_status,
                    deadline,
                )
                self._check_status(reply.status, f"setting {spec.name}={value!r}")
                self._sent_values[spec.id] = value
            if not (self.message_id and self.pipeline):
                force = self._read(self._force_spec, deadline)
                pos = self._read(DATA.position, deadline)
        except _Timeout:
            ok = False
        t_nominal = self._period * self.control_period_s
        if ok:
            self._fail_since = None
            self._last = self._measurement(pos, force, t_nominal, hand_torque_Nm)
            return self._last
        self.stats.stale_periods += 1
        if self._fail_since is None:
            self._fail_since = t0
        failing = time.monotonic() - self._fail_since
        if failing >= self.link_loss_s:
            self._lost_link = True
            if self.safe_on_link_loss:
                self._send_safe()
            raise LinkLostError(
                f"no complete reply from CLS2Sim at {self.host}:{self.port} for {failing:.3f} s "
                f"(link-loss time {self.link_loss_s} s; reply window {self.timeout_s * 1e3:.3g} ms "
                f"per period; {self.stats.lost} request(s) lost). Sent force offset 0 and "
                "autopilot off as a best effort; check that CLS2Sim runs and remote control is "
                "enabled, then call reset()."
            )
        last = self._last
        return Measurement(
            time_s=t_nominal,
            hinge_angle_rad=last.hinge_angle_rad,
            hinge_torque_Nm=last.hinge_torque_Nm,
            injected_torque_Nm=hand_torque_Nm,
            fresh=False,
        )

    def _wait_for_period(self) -> None:
        """Sleep, then spin, until this period's start on the absolute schedule."""
        T = self.control_period_s
        now = time.perf_counter()
        if self._next_start is None:
            self._next_start = now
        wait = self._next_start - now
        if wait < -T:  # more than a period late (a stall): count it and re-anchor
            self.stats.late_starts += 1
            self._next_start = now
        elif wait > 0:
            if wait > 2e-4:
                time.sleep(wait - 1.5e-4)
            while time.perf_counter() < self._next_start:
                pass
        self._next_start += T

    def _exchange_pipelined(
        self, writes: list[tuple[codec.ItemSpec, Any]], deadline: float
    ) -> tuple[float, float]:
        """All of a period's requests back to back, then their replies (matched by id).

        One round trip per period instead of one per request. The server handles the
        datagrams in arrival order, so the settings still precede the force read and the
        position read (last). Requests still unanswered after each ``1/(max_retries+1)`` of
        the window are sent again with the same id; a reply still missing at the end of the
        window makes the period lost (``_Timeout``).
        """
        self._drain()
        reqs: list[tuple[bytes, _Pending]] = []
        sent_writes: list[tuple[codec.ItemSpec, Any, _Pending]] = []
        mask = self._mask
        offset_id = self._table.force_offset.id
        now = time.monotonic()

        def add(payload_of: Callable[[int], bytes], parse: Callable[[bytes], Any]) -> _Pending:
            key = self._next_key
            self._next_key = (key + 1) & 0xFFFFFFFF or 1
            entry = _Pending(key, parse, now)
            reqs.append((payload_of(key), entry))
            return entry

        for spec, value in writes:
            if spec.id != offset_id and self._sent_values.get(spec.id) == value:
                continue
            self._sent_values.pop(spec.id, None)  # unknown until acknowledged
            e = add(
                lambda k, i=spec.id, v=value: codec.pack_settings_write(
                    mask, i, v, msg_id=k, table=self._table
                ),
                self._parse_status,
            )
            sent_writes.append((spec, value, e))
        force_id = self._force_spec.id
        e_force = add(lambda k: codec.pack_data_read(mask, force_id, msg_id=k), self._parse_force)
        e_pos = add(lambda k: codec.pack_data_read(mask, DATA.position.id, msg_id=k), self._parse_position)
        waiting = {entry.key: entry for _, entry in reqs}
        payloads = {entry.key: payload for payload, entry in reqs}
        for payload, entry in reqs:
            self._pending.append(entry)
            self._sendto(payload)
        replies: dict[int, Any] = {}
        # retries resend what is still missing (same ids: the server does not re-step a
        # repeated position read), at equal slices of the window
        attempts = self.max_retries + 1
        t_start = time.monotonic()
        slot = max(deadline - t_start, 0.0) / attempts
        next_retry = t_start + slot
        retries_left = self.max_retries
        while waiting:
            now = time.monotonic()
            remaining = deadline - now
            if remaining <= 0:
                break
            if retries_left and now >= next_retry:
                retries_left -= 1
                next_retry += slot
                for key in list(waiting):
                    self.stats.retries += 1
                    self._sendto(payloads[key])
            wait = min(remaining, next_retry - now) if retries_left else remaining
            got = self._recv(max(wait, 1e-6))
            if got is None:
                continue
            data, addr = got
            if (addr[0], addr[1]) != self._server_addr or len(data) < 6:
                self.stats.dropped_foreign += 1
                continue
            mid = int.from_bytes(data[2:6], "little")
            entry = waiting.get(mid)
            if entry is None:
                self._classify_by_id(data, None)  # late, duplicate or foreign: counted there
                continue
            try:
                replies[mid] = entry.parse(data)
            except Cls2SimParseError:
                self.stats.dropped_foreign += 1
                continue
            del waiting[mid]
            self._pending.remove(entry)
            self._answered.append(mid)
        if waiting:
            for entry in waiting.values():
                entry.given_up = True
            self.stats.lost += len(waiting)
            raise _Timeout
        for spec, value, e in sent_writes:
            self._check_status(replies[e.key].status, f"setting {spec.name}={value!r}")
            self._sent_values[spec.id] = value
        rf, rp = replies[e_force.key], replies[e_pos.key]
        self._check_status(rf.status, f"read {self._force_spec.name}")
        self._check_status(rp.status, f"read {DATA.position.name}")
        return rf.records[0][1], rp.records[0][1]

    # ------------------------------------------------------------------ helpers
    def _wire_settings_cached(self, c: Commands, hand_torque_Nm: float) -> list[tuple[codec.ItemSpec, Any]]:
        """:meth:`_wire_settings` after ``c.validate``, both computed again only when a
        command other than the force offset changed (a host changes them rarely; the force
        offset, which changes every period, is checked and converted every period).

        The key holds each value with its type, so that only commands that validate alike
        share it, and the calibration, travel and IDs the conversion uses (a NaN field never
        passes validation, so it is never stored in the key)."""
        key = (
            c.friction_setting, c.damping_numerator, c.damping_denominator, c.scale_percent, c.trim_rad,
            c.move_back, type(c.friction_setting), type(c.damping_numerator), type(c.damping_denominator),
            type(c.scale_percent), type(c.trim_rad), type(c.move_back),
            # and what the conversion and the check depend on, should one be reassigned
            id(self.calibration), self.travel_rad, self.damping_ids, self._friction_spec.name,
        )  # fmt: skip
        if key != self._wired_key:
            c.validate(self.travel_rad)
            wired = self._wire_settings(c, 0.0)[:-1]
            self._wired_key, self._wired = key, wired
        else:
            off = c.force_offset_Nm
            if not isinstance(off, (int, float)) or not math.isfinite(off):
                raise ValueError(f"Commands.force_offset_Nm must be a finite number, got {off!r}")
        offset = self.calibration.torque_to_units(c.force_offset_Nm + hand_torque_Nm)
        return [*self._wired, (self._table.force_offset, offset)]

    def _wire_settings(self, c: Commands, hand_torque_Nm: float) -> list[tuple[codec.ItemSpec, Any]]:
        """Commands -> [(setting spec, wire value)], force offset last."""
        cal = self.calibration
        t = self._table
        out: list[tuple[codec.ItemSpec, Any]] = [
            (t.move_back_enable, int(bool(c.move_back))),
            (t.trim_position, _f32(cal.angle_to_norm(c.trim_rad))),
            (t.force_scale, cal.scale_percent_to_units(c.scale_percent)),
        ]
        if self._friction_spec.name == "friction":
            out.append((t.friction, cal.friction_setting_to_units(c.friction_setting)))
        else:
            out.append((t.friction_engineering, _f32(cal.friction_setting_to_Nm(c.friction_setting))))
        if self.damping_ids is not None:
            out.append((t.damping_numerator, _f32(c.damping_numerator)))
            out.append((t.damping_denominator, _f32(c.damping_denominator)))
        out.append((t.force_offset, cal.torque_to_units(c.force_offset_Nm + hand_torque_Nm)))
        return out

    def _measurement(
        self, pos_wire: float, force_wire: float, t: float, injected: float = 0.0
    ) -> Measurement:
        cal = self.calibration
        torque = (
            cal.force_norm_to_torque(force_wire)
            if self._force_spec.name == "force_normalised"
            else cal.units_to_torque(int(force_wire))
        )
        return Measurement(
            time_s=t,
            hinge_angle_rad=cal.norm_to_angle(pos_wire),
            hinge_torque_Nm=torque,
            injected_torque_Nm=injected,
        )

    def _parse_status(self, buf: bytes) -> codec.StatusReply:
        return codec.parse_status_reply(buf, message_id=self.message_id)

    def _data_parser(self, spec: codec.ItemSpec) -> Callable[[bytes], float]:
        def parse(buf: bytes) -> Any:
            r = codec.parse_data_reply(buf, spec.id, message_id=self.message_id)
            if r.status != STATUS_OK:
                return r
            if len(r.records) != 1:
                raise Cls2SimParseError(
                    f"data {spec.name} reply has {len(r.records)} records; expected 1 (collective)"
                )
            node, value = r.records[0]
            if self.node_id is not None and node != self.node_id:
                raise Cls2SimParseError(f"node id {node} in reply; expected {self.node_id}")
            if not math.isfinite(value):
                raise Cls2SimParseError(f"data {spec.name} value {value!r} is not finite")
            return r

        return parse

    def _read(self, spec: codec.ItemSpec, deadline: float) -> float:
        reply = self._transact(
            lambda k: codec.pack_data_read(self._mask, spec.id, msg_id=k),
            self._data_parser(spec),
            deadline,
        )
        self._check_status(reply.status, f"read {spec.name}")
        return reply.records[0][1]

    def _check_status(self, status: int, what: str) -> None:
        if status != STATUS_OK:
            raise BackendError(
                f"CLS2Sim rejected {what} with status 0x{status:02X}; expected 0x00. Check the "
                "axis configuration, the remote-control mode (v2) and, for damping, the "
                "configured setting IDs"
            )

    def _checked_status(self, build: Callable[[int | None], bytes], what: str, budget: float) -> None:
        try:
            reply = self._transact(build, self._parse_status, time.monotonic() + budget)
        except _Timeout:
            raise LinkLostError(self._no_reply(what, budget)) from None
        self._check_status(reply.status, what)

    def _checked_read(self, spec: codec.ItemSpec, budget: float) -> float:
        try:
            return self._read(spec, time.monotonic() + budget)
        except _Timeout:
            raise LinkLostError(self._no_reply(f"read {spec.name}", budget)) from None

    def _no_reply(self, what: str, budget: float) -> str:
        return (
            f"no reply from CLS2Sim at {self.host}:{self.port} to {what} within {budget} s "
            f"({self.max_retries} retries). Is it running with remote control (protocol v2) "
            f"enabled on UDP port {self.port}"
            + (" and the Message Identifier option on?" if self.message_id else "?")
        )

    def _send_safe(self) -> None:
        """Best effort: force offset 0 and autopilot off, one datagram each, short wait."""
        t = self._table
        try:
            for spec in (t.force_offset, t.autopilot_enable):
                try:
                    self._transact(
                        lambda k, s=spec: codec.pack_settings_write(
                            self._mask, s.id, 0, msg_id=k, table=self._table
                        ),
                        self._parse_status,
                        time.monotonic() + min(self.timeout_s, 0.02),
                    )
                except _Timeout:
                    pass
        except OSError as e:
            log.warning("could not send the safe state to CLS2Sim: %s", e)

    # ------------------------------------------------------------------ datagrams
    def _transact(
        self, build: Callable[[int | None], bytes], parse: Callable[[bytes], Any], deadline: float
    ) -> Any:
        """Send one request (with retries) and return its parsed reply, or raise _Timeout."""
        sock = self._sock
        assert sock is not None and self._server_addr is not None
        self._drain()
        key = self._next_key
        self._next_key = (self._next_key + 1) & 0xFFFFFFFF or 1
        payload = build(key if self.message_id else None)
        entry = _Pending(key, parse, time.monotonic())
        self._pending.append(entry)
        attempts = self.max_retries + 1
        now = time.monotonic()
        slot = max(deadline - now, 0.0) / attempts
        for attempt in range(attempts):
            if attempt:
                self.stats.retries += 1
            self._sendto(payload)
            attempt_end = min(deadline, time.monotonic() + slot)
            reply = self._wait_for(entry, attempt_end)
            if reply is not None:
                return reply
            if time.monotonic() >= deadline:
                break
        entry.given_up = True
        self.stats.lost += 1
        raise _Timeout

    def _sendto(self, payload: bytes) -> None:
        assert self._sock is not None and self._server_addr is not None
        try:
            if self.transport == "tcp":
                self._sock.sendall(frame(payload))
            else:
                self._sock.sendto(payload, self._server_addr)
            self.stats.sent += 1
        except OSError as e:  # e.g. ECONNREFUSED reported late, or no route: a lost attempt
            log.debug("sendto %s failed: %s", self._server_addr, e)

    def _recv(self, timeout: float) -> tuple[bytes, Any] | None:
        sock = self._sock
        assert sock is not None
        if self.transport == "tcp":
            return self._recv_tcp(sock, timeout)
        try:
            if timeout <= 0 or self.busy_wait:
                sock.setblocking(False)
                if timeout <= 0:
                    data, addr = sock.recvfrom(65535)
                else:
                    data, addr = self._poll_recv(sock, timeout)
            else:
                sock.settimeout(timeout)
                data, addr = sock.recvfrom(65535)
        except (BlockingIOError, TimeoutError):
            return None
        except OSError as e:  # ICMP errors surface here on some systems
            log.debug("recvfrom failed: %s", e)
            return None
        self.stats.received += 1
        return data, addr

    @staticmethod
    def _poll_recv(sock: socket.socket, timeout: float) -> tuple[bytes, Any]:
        """``recvfrom`` on the non-blocking ``sock``, polled until a datagram arrives or
        ``timeout`` s pass (then ``TimeoutError``)."""
        clock = time.perf_counter
        end = clock() + timeout
        while True:
            try:
                return sock.recvfrom(65535)
            except BlockingIOError:
                if clock() >= end:
                    raise TimeoutError from None

    def _recv_tcp(self, sock: socket.socket, timeout: float) -> tuple[bytes, Any] | None:
        """One framed message from the stream (buffered), or None after ``timeout``."""
        end = time.monotonic() + max(timeout, 0.0)
        while not self._inbox:
            remaining = end - time.monotonic()
            try:
                if remaining <= 0:
                    sock.setblocking(False)
                else:
                    sock.settimeout(remaining)
                chunk = sock.recv(65536)
            except (BlockingIOError, TimeoutError):
                return None
            except OSError as e:
                log.debug("recv failed: %s", e)
                return None
            if not chunk:  # the server closed the connection: nothing more will come
                return None
            self._inbox.extend(self._frames.feed(chunk))
        self.stats.received += 1
        return self._inbox.popleft(), self._server_addr

    def _drain(self) -> None:
        """Handle everything already queued: it can only be stale, late or foreign."""
        while (got := self._recv(0.0)) is not None:
            self._classify(*got, current=None)
        self._expire()

    def _wait_for(self, entry: _Pending, until: float) -> Any:
        while True:
            remaining = until - time.monotonic()
            got = self._recv(max(remaining, 1e-6) if remaining > 0 else 0.0)
            if got is None:
                if remaining <= 0:
                    return None
                continue
            reply = self._classify(*got, current=entry)
            if reply is not None:
                return reply
            if time.monotonic() >= until:
                return None

    def _expire(self) -> None:
        now = time.monotonic()
        while (
            self._pending
            and self._pending[0].given_up
            and (now - self._pending[0].sent_at > self.late_window_s)
        ):
            self._pending.popleft()

    def _classify(self, data: bytes, addr: Any, current: _Pending | None) -> Any:
        """Return the parsed reply if ``data`` answers ``current``; else count and drop it."""
        if (addr[0], addr[1]) != self._server_addr:
            self.stats.dropped_foreign += 1
            return None
        if self.message_id:
            return self._classify_by_id(data, current)
        # No ids: the oldest unanswered request is the one this datagram answers.
        if not self._pending:
            self.stats.dropped_stale += 1  # e.g. a duplicate of an answered reply
            return None
        oldest = self._pending[0]
        if oldest is not current:
            self._pending.popleft()
            self.stats.dropped_stale += 1
            if oldest.given_up:
                self.stats.late += 1
            return None
        try:
            reply = current.parse(data)
        except Cls2SimParseError:
            # A well-framed reply of another shape from the server is a stray (e.g. a
            # duplicate of an earlier reply); anything else is foreign.
            self._count_unmatched(data)
            return None
        self._pending.popleft()
        return reply

    def _count_unmatched(self, data: bytes) -> None:
        try:
            codec.parse_reply_header(data, message_id=self.message_id)
        except Cls2SimParseError:
            self.stats.dropped_foreign += 1
            return
        self.stats.dropped_stale += 1

    def _classify_by_id(self, data: bytes, current: _Pending | None) -> Any:
        if len(data) < 6:
            self.stats.dropped_foreign += 1
            return None
        mid = int.from_bytes(data[2:6], "little")
        for i, p in enumerate(self._pending):
            if p.key != mid:
                continue
            if p is current:
                try:
                    reply = p.parse(data)
                except Cls2SimParseError:
                    self.stats.dropped_foreign += 1
                    return None
                del self._pending[i]
                self._answered.append(mid)
                return reply
            # An earlier request that timed out: its reply came late.
            del self._pending[i]
            self._answered.append(mid)
            self.stats.late += 1
            self.stats.dropped_stale += 1
            return None
        if mid in self._answered:
            self.stats.dropped_stale += 1  # duplicate of a reply already used
        else:
            self.stats.dropped_foreign += 1
        return None


def _f32(x: float) -> float:
    """Round to float32, so change detection compares what goes on the wire."""
    return struct.unpack("<f", struct.pack("<f", x))[0]
