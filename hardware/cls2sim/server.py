"""A UDP server that answers the CLS2Sim remote-control protocol with an emulated collective.

:class:`Cls2SimServer` answers protocol v2 (0xCD, 0xCE, 0xCF, 0xD0, 0xD1) and external
control (0xAF, 0xAE) for one axis, the collective (axis bit 0x08), following §7 of
``shared/design/CLS2SIM_PROTOCOL.md``. Behind it is an in-process backend, by default
:class:`hardware.emulator.EmulatorBackend`.

Timing modes
------------
* **real time** (default): a thread advances the backend one control period at a time
  against an absolute schedule ``t0 + k Ts`` (no drift; a step that starts late does
  not shift later ones; after more than ``max_lag_periods`` behind, the schedule is
  re-anchored and the skipped periods are counted as ``overruns``).
* **lock-step** (``lockstep=True``): the backend advances exactly one control period each
  time the normalised position (data 0x11) of the collective is read, and that read
  returns the position at the end of the new period. Every other read returns the state
  left by the last step, so a client that reads force then position (as
  :class:`~hardware.cls2sim.client.Cls2SimBackend` does) gets the force at the start of
  the period and the position at its end. With message ids on, a repeated 0x11 read with
  the same id (a client retry) re-sends the cached answer without stepping again.
  In external-control mode each 0xAF/0xAE request is one step. Only the owner's reads
  step (see Ownership): a bystander reading position does not advance the model.

Mapping to the backend (wire value -> :class:`hardware.backend.Commands`, calibration in
:class:`~hardware.cls2sim.calibration.Calibration`)
---------------------------------------------------------------------------------------
0x90 trim (normalised) -> ``trim_rad``; 0x20 scale -> ``scale_percent``; 0x26 friction
(N m) and 0x25 friction (internal units) -> ``friction_setting``; damping pair (IDs
configurable, [UNKNOWN]) -> ``damping_numerator/denominator``; 0xD0 force offset (Int32
internal units) -> ``force_offset_Nm``; 0x40 move-back -> ``move_back``. Autopilot: while
0x70 is 1, the trim is the autopilot position 0x80 and move-back is on (so the axis is
pulled there by the feel; AP force and speed are stored, not modelled). Reading 0x11
returns the normalised hinge angle, 0x21 the normalised hinge torque, 0x20 the hinge
torque in Int32 internal units, 0x10/0x12 raw positions, 0x31 the test buttons.
Other known settings are stored, acknowledged and have no effect on the model.

Project conventions for [UNKNOWN] items (logged once at start)
---------------------------------------------------------------
node id 4; error statuses below; message-id replies count the id in the length; external-control replies carry no message id; mask
bits of absent axes are ignored (``absent_axis_policy="ignore"``), a mask with no
collective bit or with bits above 0x8000 (possible Node-ID-mode flag) is status 0x04;
state control 0 = query, 1 = initialise, 2 = stop, 3 = fault reset, states 0 off /
1 initialising / 2 ready / 3 fault / 4 watchdog tripped, temperature 35 °C; the damping
pair is applied as written, its ratio clamped to the realisable 0.01…1; profile select by name takes
a name of :data:`hardware.params.PROFILES`, rebuilds the backend with that profile at the
current angle and resets remote settings (the doc: selecting a profile replaces them).

Robustness: a malformed datagram never changes state. If it has a command word the reply
is an error status; a datagram too short for a command word, and a malformed external
control packet (that format has no status), are dropped and counted.

Error statuses (project conventions, :data:`codec.STATUSES`)
------------------------------------------------------------
``0x00`` ok; ``0x02`` unknown command / sub-ID / bad length; ``0x04`` bad axis mask, value
outside its range (below), or not allowed in this state; ``0x05`` a write from a sender
that does not own the axis. Error replies carry no payload and change nothing. 0xCD
command 0 is a state query (a read: any sender, no change).

Ownership
---------
A sender is the UDP source address (ip, port) or one TCP connection. The first sender
of a *successful write* (0xCE settings, 0xCD state command other than 0, 0xCF profile,
0xD1 override, 0xAF/0xAE external control) owns the axis; there is no explicit claim in
the protocol. Writes from any other sender get status 0x05 (external control: no reply)
and are logged once per sender; reads from others are answered but neither feed the
watchdog nor advance lock-step; while there is no owner (before the first write, after
a trip) reads are answered and advance nothing, so a lock-step client writes before it
reads (:class:`~hardware.cls2sim.client.Cls2SimBackend` does: its period starts with the
force-offset write). Ownership is released when the owner's watchdog trips, or at
once when the owner's TCP connection closes (the axis is then made safe as below); the
next sender to write becomes the owner, so a restarted host takes over after at most
``watchdog_s``. With ``watchdog_s=0`` ownership is kept until a TCP close.

Watchdog
--------
Fed only by the owner's well-formed requests, reads and writes alike; silent until a
first owner exists. It guards what needs a live host: the streamed force offset (0xCE
0xD0) and external-control forces (and the test hook's hand torque). When the owner has
sent nothing for ``watchdog_s`` (default 0.5 s; checked every control period in real
time and every 5 ms in the socket loop, so it trips within about 0.51 s) they go to 0,
move-back goes on (a released lever returns to its trim, or to the autopilot target),
the 0xCD state becomes :data:`AXIS_STATE_WATCHDOG` (4) until the next owner write, and
one warning is logged. Persistent settings (trim, autopilot enable/position, profile,
friction, damping, scale, overrides) keep their values: a host that writes its settings
every 5 s and leaves an autopilot running keeps it. A stopped (0xCD 2, state 0) or
faulted (state 3) axis applies no force offset at all; the written value is kept and
applies again after initialise (0xCD 1).

Range checks (every write; out of range: status 0x04, nothing changes)
----------------------------------------------------------------------
force offset 0xD0: within the rated peak hinge torque, gear ratio x k_t x peak current
(:attr:`Cls2SimServer.peak_torque_Nm`, 200.4 N m for the default unit), also for
external-control forces; scale 0x20: 0..1000 (published up to 999-1000; the model
realises 0..100 %: more is clamped to 100 % with a log line); friction 0x25: 0 (off) or
20..65535 internal units (published 20..65535), friction 0x26: 0..65.535 N m (the same
span; no published figure), the model realises up to 100 setting units (5 N m): more
is clamped with a log line; damping numerator/denominator ([UNKNOWN] IDs, no published
figure): each 0.001..1000, their ratio clamped to the realisable 0.01..1 with a log
line; trim 0x90 and autopilot
position 0x80: -1..1; flags (move-back, autopilot enable, profile mode, vibration): 0/1;
other stored-only settings: their wire type's range.

Message ids and a framing mismatch
----------------------------------
Message ids are on by default (``--no-message-id`` for the vendor's default framing).
A client without ids talking to a server with ids has its command word read as the id
and gets ``05 00 <its command word, 4 bytes LE> 02`` (7 bytes: length 5, "status" =
the low byte of its own command, 0xD0 for a read). A client with ids talking to a
server without gets ``01 00 02`` (3 bytes; every reply with an id is >= 7 bytes).
Neither changes state or takes ownership. Client ids should avoid the command codes
(0xAE, 0xAF, 0xCD..0xD1), which a server without ids would read as a command.

TCP
---
Non-blocking, ``selectors``-based: every pending connect is accepted in each pass
(backlog ``tcp_backlog``, 128), replies are queued per client and a client with more
than ``tcp_out_cap`` (64 KiB) unsent is disconnected and logged, the others are not
held up. Hosts may be IPv4 or IPv6 (``--host ::1``).
"""

from __future__ import annotations

import argparse
import errno
import heapq
import itertools
import logging
import math
import multiprocessing as mp
import selectors
import socket
import struct
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from ..backend import (
    DAMPING_SETTING_MAX,
    DAMPING_SETTING_MIN,
    FRICTION_SETTING_MAX,
    Backend,
    Commands,
    Measurement,
)
from ..params import PROFILES, SpringProfile, get_profile
from . import codec
from .calibration import Calibration
from .codec import (
    AXES,
    COMMANDS,
    DATA,
    DEFAULT_DAMPING_IDS,
    OVERRIDES,
    ButtonsRecord,
    Cls2SimParseError,
    DataRead,
    ExternalControl,
    OverrideControl,
    ProfileSelect,
    SettingsWrite,
    StateControl,
    StateRecord,
)
from .framing import FrameReader, frame

__all__ = [
    "ServerConfig",
    "ReplyFaults",
    "Cls2SimServer",
    "ServerProcess",
    "run_server_process",
    "emulator_factory",
    "EmulatorFactory",
    "main",
    "AXIS_STATE_OFF",
    "AXIS_STATE_INITIALISING",
    "AXIS_STATE_READY",
    "AXIS_STATE_FAULT",
    "AXIS_STATE_WATCHDOG",
    "rated_torque_Nm",
]

log = logging.getLogger(__name__)

#: Axis states reported by 0xCD (project convention, [UNKNOWN]).
AXIS_STATE_OFF = 0
AXIS_STATE_INITIALISING = 1
AXIS_STATE_READY = 2
AXIS_STATE_FAULT = 3
#: The watchdog tripped (project convention): force offset and external forces were set
#: to 0 and move-back on. Reported by 0xCD until the next owner writes a setting.
AXIS_STATE_WATCHDOG = 4
#: State commands of 0xCD (project convention, [UNKNOWN]).
STATE_CMD_INITIALISE = 1
STATE_CMD_STOP = 2
STATE_CMD_FAULT_RESET = 3
#: 0xCD command 0 reports the state and changes nothing (project convention); any
#: sender may send it, it is a read.
STATE_CMD_QUERY = 0

#: Published ranges: one table in the codec, shared with the client (module doc, "Range checks").
SCALE_UNITS_MAX = codec.SCALE_UNITS_MAX
FRICTION_UNITS_MIN = codec.FRICTION_UNITS_MIN
FRICTION_UNITS_MAX = codec.FRICTION_UNITS_MAX
DAMPING_VALUE_MIN = codec.DAMPING_VALUE_MIN
DAMPING_VALUE_MAX = codec.DAMPING_VALUE_MAX

#: Default TCP output-buffer cap per client, bytes: a client that lets more replies pile
#: up (it does not read) is disconnected.
TCP_OUT_CAP = 64 * 1024

_LOCAL = ("local", 0)  # the sender of handle() calls without one (tests, in-process use)

BackendFactory = Callable[[SpringProfile, "int | None"], Backend]


def rated_torque_Nm(backend: Any) -> float:
    """Peak hinge torque of the unit behind ``backend``, N m: gear ratio x k_t x peak current.

    A backend with a ``peak_torque_Nm`` attribute gives it; one with an emulator
    configuration (``backend.config.lever`` / ``.pmsm``) is computed from it; any other
    (test stand-ins) gets the default :class:`hardware.params.EmulatorConfig` figure.
    """
    v = getattr(backend, "peak_torque_Nm", None)
    if isinstance(v, (int, float)) and math.isfinite(v) and v > 0:
        return float(v)
    cfg = getattr(backend, "config", None)
    if cfg is None or not hasattr(cfg, "lever") or not hasattr(cfg, "pmsm"):
        from ..params import EmulatorConfig

        cfg = EmulatorConfig()
    return float(cfg.lever.gear_ratio * cfg.pmsm.torque_constant_Nm_per_A * cfg.pmsm.i_peak_A)


def emulator_factory(
    profile: SpringProfile, seed: int | None = None, overrides: Mapping[str, Any] | None = None
) -> Backend:
    """Build :class:`hardware.emulator.EmulatorBackend` for ``profile`` (picklable), with
    ``overrides`` (:func:`hardware.overrides.apply_overrides`) applied to the configuration
    after the profile is selected, so that ``profile.*`` overrides change the selected one."""
    import numpy as np

    from ..emulator import EmulatorBackend
    from ..overrides import apply_overrides
    from ..params import EmulatorConfig

    cfg = apply_overrides(EmulatorConfig(profile=profile), overrides)
    return EmulatorBackend(cfg, rng=np.random.default_rng(seed))


@dataclass(frozen=True)
class EmulatorFactory:
    """:func:`emulator_factory` with fixed ``overrides`` (faults, mistunings of the unit under
    test): a backend factory that survives pickling, for :func:`run_server_process`.

    Every backend it builds, the one at start and those of a later profile select, gets the
    overrides on top of its profile.
    """

    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __call__(self, profile: SpringProfile, seed: int | None = None) -> Backend:
        return emulator_factory(profile, seed, self.overrides)


@dataclass(frozen=True)
class ServerConfig:
    """Configuration of :class:`Cls2SimServer`; every [UNKNOWN] protocol choice is here.

    Attributes
    ----------
    host, port:
        Bind address. Port 0 binds an ephemeral port (see :attr:`Cls2SimServer.port`).
    transport:
        ``"udp"`` (default) or ``"tcp"`` with the framing of :mod:`hardware.cls2sim.framing`
        (a project convention; reply faults are not simulated on TCP).
    profile:
        Spring profile at start (name from ``hardware.params.PROFILES``); settings
        written by a client override it.
    lockstep:
        Advance one control period per position read (see the module doc).
    mode:
        ``"v2"`` (remote control protocol v2) or ``"external"`` (0xAF/0xAE only).
    external_allows_data_read:
        In external mode still answer 0xD0 (bdx observed this on a real CLS2Sim).
    external_collective_active:
        External mode: False = passive collective (the force sets the friction, the
        doc's example), True = active (the force is a force offset).
    external_reply_has_id:
        With message ids, whether 0xAF/0xAE replies start with the id (pyffb: no).
    message_id:
        The "Message Identifier" option: every request starts with a uint32 id. On by
        default (a reply can then be matched to its request); False is the vendor's
        default framing. See the module doc for what a mismatched client receives.
    node_id:
        CAN node id reported in data and state records ([UNKNOWN], 4).
    error_unknown, error_bad_value:
        Error status for unknown command/ID or bad length, and for a bad axis or a value
        out of its range.
    error_not_owner:
        Error status for a write from a sender that does not own the axis (0x05).
    absent_axis_policy:
        ``"ignore"``: act on the collective, ignore other known axis bits; ``"error"``:
        any bit but the collective's is status ``error_bad_value``.
    damping_ids:
        Setting IDs (Float) of damping numerator and denominator ([UNKNOWN]).
    watchdog_s:
        Make the axis safe after this long without a well-formed request from the owner,
        s (0 = off; ownership is then never released by time).
    temperature_C:
        Drive temperature reported by 0xCD.
    button_device_id, button_count:
        The one input device of data 0x31.
    strict_overrides:
        Reject trim/AP-position/scale writes unless their override is on (off: real
        behaviour unknown).
    reply_address:
        Send replies here instead of to the sender (CLS2Sim's "third machine" option).
    max_datagram:
        Longer datagrams are rejected without parsing, bytes.
    max_lag_periods:
        Real-time mode: re-anchor the schedule when this many periods behind.
    record_requests:
        Keep the last N request datagrams (0 = off) in :attr:`Cls2SimServer.requests`.
    seed:
        Random seed passed to the backend factory.
    tcp_backlog:
        TCP listen backlog (every pending connect is accepted in each pass).
    tcp_out_cap:
        TCP: bytes of unsent replies a client may accumulate before it is disconnected.
    calibration:
        Wire-unit calibration; None = :class:`Calibration` defaults for the backend's travel.
    """

    host: str = "127.0.0.1"
    port: int = 15090
    transport: Literal["udp", "tcp"] = "udp"
    profile: str = "fly-by-wire"
    lockstep: bool = False
    mode: Literal["v2", "external"] = "v2"
    external_allows_data_read: bool = True
    external_collective_active: bool = False
    external_reply_has_id: bool = False
    message_id: bool = True
    node_id: int = 4
    error_unknown: int = 0x02
    error_bad_value: int = 0x04
    error_not_owner: int = codec.STATUS_NOT_OWNER
    absent_axis_policy: Literal["ignore", "error"] = "ignore"
    damping_ids: tuple[int, int] = DEFAULT_DAMPING_IDS
    watchdog_s: float = 0.5
    temperature_C: int = 35
    button_device_id: int = 5
    button_count: int = 12
    strict_overrides: bool = False
    reply_address: tuple[str, int] | None = None
    max_datagram: int = 1024
    max_lag_periods: int = 50
    record_requests: int = 0
    seed: int | None = None
    calibration: Calibration | None = None
    tcp_backlog: int = 128
    tcp_out_cap: int = TCP_OUT_CAP

    def __post_init__(self) -> None:
        if self.mode not in ("v2", "external"):
            raise ValueError(f"mode must be 'v2' or 'external', got {self.mode!r}")
        if self.absent_axis_policy not in ("ignore", "error"):
            raise ValueError(
                f"absent_axis_policy must be 'ignore' or 'error', got {self.absent_axis_policy!r}"
            )
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {self.port}")
        if self.watchdog_s < 0 or not math.isfinite(self.watchdog_s):
            raise ValueError(f"watchdog_s must be >= 0 s, got {self.watchdog_s}")
        if self.tcp_backlog < 1 or self.tcp_out_cap < 1024:
            raise ValueError(
                f"tcp_backlog must be >= 1 and tcp_out_cap >= 1024 bytes, got {self.tcp_backlog}, "
                f"{self.tcp_out_cap}"
            )
        for name in ("error_unknown", "error_bad_value", "error_not_owner"):
            v = getattr(self, name)
            if not 1 <= v <= 0xFF:
                raise ValueError(f"{name} must be a non-zero uint8, got {v}")
        if not 0 <= self.node_id <= 0xFFFF:
            raise ValueError(f"node_id must be a uint16, got {self.node_id}")
        get_profile(self.profile)

    def conventions(self) -> list[str]:
        """The [UNKNOWN] choices in force, one line each (logged at start)."""
        num, den = self.damping_ids
        return [
            f"node id {self.node_id}",
            f"error status 0x{self.error_unknown:02X} = unknown command/ID or bad length, "
            f"0x{self.error_bad_value:02X} = bad axis/value out of range, "
            f"0x{self.error_not_owner:02X} = write from a sender that does not own the axis; "
            "error replies have no payload",
            "message ids " + ("on" if self.message_id else "off (vendor default framing)"),
            f"damping numerator/denominator setting IDs 0x{num:02X}/0x{den:02X} (Float)",
            f"absent-axis mask bits: {self.absent_axis_policy}; bits above 0x8000 rejected",
            "message-id replies: length counts the id; external replies "
            + ("carry" if self.external_reply_has_id else "omit")
            + " the id",
            "state control 0 query / 1 init / 2 stop / 3 fault reset; states 0 off, 1 init, "
            f"2 ready, 3 fault, 4 watchdog tripped; temperature {self.temperature_C} C",
            "lock-step: one control period per 0x11 position read"
            if self.lockstep
            else "real time: absolute schedule at the control period",
            "owner: the first sender of a successful write (UDP ip:port, TCP connection), "
            "released when its watchdog trips or its TCP connection closes",
            f"watchdog {self.watchdog_s} s on the owner's requests: force offset 0, external "
            "forces 0, hand torque 0, move-back on, state 4; persistent settings kept",
            "external mode collective: "
            + ("active" if self.external_collective_active else "passive (force sets friction)"),
        ]


@dataclass
class ReplyFaults:
    """Test hooks that corrupt the reply stream (not part of any real protocol).

    Attributes
    ----------
    mute:
        Process requests but send no reply.
    drop_next:
        Drop this many next replies (counts down).
    delay_s:
        Send every reply this late, s.
    duplicate:
        Send every reply twice.
    reorder:
        Hold each reply and send it after the next one (pairwise swap).
    """

    mute: bool = False
    drop_next: int = 0
    delay_s: float = 0.0
    duplicate: bool = False
    reorder: bool = False


class _Reject(Exception):
    """A well-framed request the model refuses; carries the status to send."""

    def __init__(self, status: int, why: str) -> None:
        super().__init__(why)
        self.status = status


_DEFAULT_COMMANDS = Commands()

# Precompiled layouts of the fast path (see Cls2SimServer._handle_fast): the request
# header with and without the message id, the Int32 value of a settings write, and the
# replies (length u16, [msg_id u32], status u8, [node u16, value]) exactly as
# codec.pack_status_reply / codec.pack_data_reply frame them.
_REQ_HEAD = struct.Struct("<III")
_REQ_HEAD_ID = struct.Struct("<IIII")
_I32 = struct.Struct("<i")
_STATUS_OK_NO_ID = codec.pack_status_reply()
_STATUS_ID = struct.Struct("<HIB")
_DATA_I32 = struct.Struct("<HBHi")
_DATA_I32_ID = struct.Struct("<HIBHi")
_DATA_F32 = struct.Struct("<HBHf")
_DATA_F32_ID = struct.Struct("<HIBHf")


class Cls2SimServer:
    """UDP server of the CLS2Sim protocol backed by an in-process emulated collective.

    Parameters
    ----------
    config:
        Server configuration (address, mode, every protocol convention).
    backend_factory:
        ``factory(profile, seed) -> Backend``; default :func:`emulator_factory`.

    Examples
    --------
    >>> with Cls2SimServer(ServerConfig(port=0, lockstep=True)) as srv:   # doctest: +SKIP
    ...     port = srv.port
    """

    def __init__(
        self,
        config: ServerConfig | None = None,
        *,
        backend_factory: BackendFactory | None = None,
    ) -> None:
        self.config = config if config is not None else ServerConfig()
        self._factory: BackendFactory = backend_factory or emulator_factory
        self._table = codec.build_settings_table(self.config.damping_ids)
        self._collective = AXES.collective.id
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._sock: socket.socket | None = None
        self.counters: Counter[str] = Counter()
        self.faults = ReplyFaults()
        self.requests: deque[bytes] = deque(maxlen=max(self.config.record_requests, 1))
        self._pending: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._held: tuple[bytes, tuple[str, int]] | None = None
        self._seq = itertools.count()
        self._backend: Backend | None = None
        self._profile = get_profile(self.config.profile)
        # Ownership (module doc): the owner's requests alone feed the watchdog.
        self._owner: Any = None
        self._refused: set[Any] = set()  # senders whose refused write was logged
        self._last_request = time.monotonic()
        self._conn_seq = itertools.count(1)
        self._init_model_state()
        self._fast_path = True  # private switch: False sends everything the general way
        self._init_fast_path()

    # ------------------------------------------------------------------ model state
    def _init_model_state(self) -> None:
        self._settings: dict[int, Any] = {}
        self._overrides: set[int] = set()
        self._commands = _DEFAULT_COMMANDS
        # The last ``_commands`` that passed Commands.validate against the current
        # backend's travel (None: unknown); the fast force-offset write relies on it.
        self._commands_validated: Commands | None = None
        self._effective: tuple[Commands, float, Calibration, Commands] | None = None
        self._damping_pending = (
            _DEFAULT_COMMANDS.damping_numerator,
            _DEFAULT_COMMANDS.damping_denominator,
        )
        self._ap_enable = False
        self._ap_position = 0.0
        self._axis_state = AXIS_STATE_READY
        self._offset_blocked = False  # axis stopped or in fault: no force offset applied
        self._hand_torque_Nm = 0.0
        self._buttons = bytes((self.config.button_count + 7) // 8)
        self._measurement: Measurement | None = None
        self._last_lockstep_id: int | None = None
        self._last_lockstep_reply: bytes | None = None
        self._safe = False

    def _build_backend(self, profile: SpringProfile, hinge_angle_rad: float | None) -> None:
        backend = self._factory(profile, self.config.seed)
        # One throw-away period first: a JIT-compiled backend compiles on its first
        # exchange (seconds), which must not happen while a client waits for a reply.
        backend.reset(seed=self.config.seed, hinge_angle_rad=hinge_angle_rad)
        backend.exchange(_DEFAULT_COMMANDS, 0.0)
        m = backend.reset(seed=self.config.seed, hinge_angle_rad=hinge_angle_rad)
        cal = self.config.calibration
        if cal is None or cal.travel_rad != backend.travel_rad:
            base = cal if cal is not None else Calibration(travel_rad=backend.travel_rad)
            cal = replace(base, travel_rad=backend.travel_rad)
        self._backend, self._measurement, self._calibration = backend, m, cal
        self._profile = profile
        self._commands_validated = None  # the travel may have changed
        self._peak_torque_Nm = rated_torque_Nm(backend)

    @property
    def backend(self) -> Backend:
        """The backend behind the server (built by :meth:`start` or on first use)."""
        if self._backend is None:
            with self._lock:
                if self._backend is None:
                    self._build_backend(self._profile, None)
        assert self._backend is not None
        return self._backend

    @property
    def calibration(self) -> Calibration:
        """Wire-unit calibration in force (travel of the current backend)."""
        _ = self.backend
        return self._calibration

    @property
    def control_period_s(self) -> float:
        return self.backend.control_period_s

    @property
    def peak_torque_Nm(self) -> float:
        """Rated peak hinge torque of the emulated unit, N m (the force-offset range)."""
        _ = self.backend
        return self._peak_torque_Nm

    @property
    def owner(self) -> Any:
        """The sender that owns the axis (UDP ``(ip, port, ...)``, TCP ``("tcp", n)``), or None."""
        with self._lock:
            return self._owner

    def _set_axis_state(self, state: int) -> None:
        self._axis_state = state
        self._offset_blocked = state in (AXIS_STATE_OFF, AXIS_STATE_FAULT)

    # ------------------------------------------------------------------ lifecycle
    @property
    def port(self) -> int:
        """The bound UDP port (meaningful after :meth:`start`)."""
        if self._sock is None:
            raise RuntimeError("server not started: call start() first")
        return self._sock.getsockname()[1]

    @property
    def address(self) -> tuple[str, int]:
        return (self.config.host, self.port)

    def start(self) -> Cls2SimServer:
        """Bind, build the backend, log the conventions and start the threads."""
        if self._sock is not None:
            raise RuntimeError("server already started")
        _ = self.backend
        tcp = self.config.transport == "tcp"
        host, port = self.config.host, self.config.port
        kind = socket.SOCK_STREAM if tcp else socket.SOCK_DGRAM
        where = (
            f"{self.config.transport.upper()} {host}:{port}"
            if ":" not in host
            else (f"{self.config.transport.upper()} [{host}]:{port}")
        )
        try:
            family, _, _, _, sockaddr = socket.getaddrinfo(host, port, 0, kind, 0, socket.AI_PASSIVE)[0]
        except OSError as e:
            raise OSError(f"cannot bind {where}: {e}; --host must be an address of this machine") from e
        sock = socket.socket(family, kind)
        if tcp:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(sockaddr)
        except OSError as e:
            sock.close()
            if e.errno == errno.EADDRINUSE:
                hint = "the port is in use; use port 0 for an ephemeral port"
            elif family == socket.AF_INET6:
                hint = (
                    "--host must be an address of this machine (::1 is the IPv6 loopback, if IPv6 is enabled)"
                )
            else:
                hint = "--host must be an address of this machine"
            raise OSError(f"cannot bind {where}: {e}; {hint}") from e
        if tcp:
            sock.listen(self.config.tcp_backlog)
            sock.setblocking(False)
        else:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock = sock
        self._stop.clear()
        self._last_request = time.monotonic()
        log.info(
            "CLS2Sim emulator server on %s://%s:%d, mode %s, message ids %s, profile %s, period %.3g ms",
            self.config.transport,
            f"[{self.config.host}]" if ":" in self.config.host else self.config.host,
            self.port,
            self.config.mode,
            "on" if self.config.message_id else "off",
            self._profile.name,
            self.control_period_s * 1e3,
        )
        log.info(
            "project conventions for [UNKNOWN] protocol items: %s",
            "; ".join(self.config.conventions()),
        )
        if isinstance(self._factory, EmulatorFactory) or self._factory is emulator_factory:
            from ..overrides import describe_overrides

            log.info(
                "emulated CLS overrides (unit under test): %s",
                describe_overrides(getattr(self._factory, "overrides", None)),
            )
        loop = self._serve_tcp_loop if tcp else self._serve_loop
        t = threading.Thread(target=loop, name=f"cls2sim-{self.config.transport}", daemon=True)
        self._threads = [t]
        if not self.config.lockstep:
            self._threads.append(threading.Thread(target=self._realtime_loop, name="cls2sim-rt", daemon=True))
        for th in self._threads:
            th.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the threads and close the socket (idempotent)."""
        self._stop.set()
        for th in self._threads:
            th.join(timeout_s)
        self._threads = []
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._backend is not None:
            self._backend.close()

    def __enter__(self) -> Cls2SimServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def serve_forever(self) -> None:
        """Start (if needed) and block until :meth:`stop` or KeyboardInterrupt."""
        if self._sock is None:
            self.start()
        try:
            while not self._stop.wait(0.2):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    # ------------------------------------------------------------------ hooks
    def set_hand_torque(self, torque_Nm: float) -> None:
        """Test hook: a hand torque on the emulated lever, N m (zeroed by the watchdog)."""
        if not math.isfinite(torque_Nm):
            raise ValueError(f"hand torque must be finite, got {torque_Nm}")
        with self._lock:
            self._hand_torque_Nm = float(torque_Nm)

    def set_buttons(self, pressed: Sequence[int]) -> None:
        """Test hook: the pressed inputs of the 0x31 device (indices 0..button_count-1)."""
        n = self.config.button_count
        bits = bytearray((n + 7) // 8)
        for i in pressed:
            if not 0 <= i < n:
                raise ValueError(f"button index {i} outside 0..{n - 1}")
            bits[i // 8] |= 1 << (i % 8)
        with self._lock:
            self._buttons = bytes(bits)

    def inject_fault(self) -> None:
        """Test hook: put the axis in the fault state (0xCD fault reset clears it)."""
        with self._lock:
            self._set_axis_state(AXIS_STATE_FAULT)

    def step(self, n: int = 1) -> Measurement:
        """Advance the backend ``n`` control periods with the current commands."""
        with self._lock:
            for _ in range(n):
                self._step_locked()
            assert self._measurement is not None
            return self._measurement

    @property
    def commands(self) -> Commands:
        """Commands the backend receives now (autopilot applied)."""
        with self._lock:
            return self._effective_commands()

    @property
    def measurement(self) -> Measurement:
        _ = self.backend
        with self._lock:
            assert self._measurement is not None
            return self._measurement

    def snapshot(self) -> dict[str, Any]:
        """Everything a request can change, for "state unchanged" checks."""
        with self._lock:
            return {
                "settings": dict(self._settings),
                "overrides": frozenset(self._overrides),
                "commands": self._commands,
                "damping_pending": self._damping_pending,
                "ap": (self._ap_enable, self._ap_position),
                "axis_state": self._axis_state,
                "profile": self._profile.name,
                "steps": self.counters["steps"],
                "owner": self._owner,
            }

    # ------------------------------------------------------------------ stepping
    def _effective_commands(self) -> Commands:
        """The commands with the autopilot applied.

        With the autopilot on this returns the same object for as long as the commands,
        the autopilot position and the calibration are unchanged: backends cache the
        loaded commands by identity (the emulator re-validates and rebuilds its command
        vector for every new object), so a fresh equal object every period costs for
        nothing.
        """
        c = self._commands
        if not self._ap_enable and not self._offset_blocked:
            return c
        cal = self.calibration
        e = self._effective
        key = (self._ap_enable, self._ap_position, self._offset_blocked)
        if e is not None and e[0] is c and e[1] == key and e[2] is cal:
            return e[3]
        eff = c
        if self._ap_enable:
            eff = replace(eff, trim_rad=cal.norm_to_angle(self._ap_position), move_back=True)
        if self._offset_blocked and eff.force_offset_Nm != 0.0:
            eff = replace(eff, force_offset_Nm=0.0)  # a stopped or faulted axis applies none
        self._effective = (c, key, cal, eff)
        return eff

    def _step_locked(self) -> None:
        backend = self._backend
        if backend is None:
            backend = self.backend
        try:
            self._measurement = backend.exchange(self._effective_commands(), self._hand_torque_Nm)
        except Exception:  # the model must not take the server down; report a fault
            log.exception("backend exchange failed; axis set to fault state")
            self._set_axis_state(AXIS_STATE_FAULT)
            self.counters["backend_errors"] += 1
            return
        self.counters["steps"] += 1

    def _realtime_loop(self) -> None:
        ts = self.control_period_s
        max_lag = self.config.max_lag_periods * ts
        # Bound once: the loop runs at the control rate and attribute lookups add up.
        stopped, lock, step, check_watchdog = (
            self._stop.is_set,
            self._lock,
            self._step_locked,
            self._check_watchdog,
        )
        perf, mono, sleep = time.perf_counter, time.monotonic, time.sleep
        t0 = perf()
        k = 0
        while not stopped():
            k += 1
            target = t0 + k * ts
            delay = target - perf()
            if delay > 0:
                sleep(delay)
            with lock:
                check_watchdog(mono())
                step()
            lag = perf() - (t0 + k * ts)
            if lag > max_lag:
                skipped = int(lag / ts)
                self.counters["overruns"] += skipped
                k += skipped

    def _check_watchdog(self, now: float) -> None:
        wd = self.config.watchdog_s
        if wd <= 0 or self._owner is None or now - self._last_request < wd:
            return
        self._make_safe(
            f"watchdog: no request from the owner {_sender_text(self._owner)} "
            f"for {now - self._last_request:.3g} s"
        )

    def _make_safe(self, why: str) -> None:
        """Zero what needs a live host, turn move-back on, release the owner (one log line)."""
        t = self._table
        self._settings[t.force_offset.id] = 0
        self._settings[t.move_back_enable.id] = 1
        c = self._commands
        new_c = replace(c, force_offset_Nm=0.0, move_back=True)
        if self.config.mode == "external" and not self.config.external_collective_active:
            # the external forces set the friction (passive collective): back to default
            new_c = replace(new_c, friction_setting=_DEFAULT_COMMANDS.friction_setting)
        if c is self._commands_validated:
            self._commands_validated = new_c  # offset 0, move-back on: still valid
        self._commands = new_c
        self._hand_torque_Nm = 0.0
        if self._axis_state == AXIS_STATE_READY:
            self._set_axis_state(AXIS_STATE_WATCHDOG)
        owner, self._owner = self._owner, None
        self._safe = True
        self.counters["watchdog_trips"] += 1
        log.warning(
            "%s; axis made safe (force offset 0, external forces 0, move-back on, state %d); "
            "trim, autopilot, profile, friction, damping and scale kept; owner %s released",
            why, self._axis_state, _sender_text(owner),
        )  # fmt: skip

    # ------------------------------------------------------------------ socket loop
    def _serve_loop(self) -> None:
        sock = self._sock
        assert sock is not None
        sel = selectors.DefaultSelector()
        sel.register(sock, selectors.EVENT_READ)
        mono = time.monotonic
        next_check = 0.0
        try:
            while not self._stop.is_set():
                timeout = 0.02
                if self._pending:
                    timeout = max(0.0, min(timeout, self._pending[0][0] - mono()))
                try:
                    ready = sel.select(timeout)
                except (OSError, ValueError):
                    break
                if ready:
                    try:
                        data, addr = sock.recvfrom(65535)
                    except OSError:
                        continue
                    reply = self.handle(data, addr)
                    if reply is not None:
                        self._send(reply, self.config.reply_address or addr)
                now = mono()
                if now >= next_check:  # a stream of bystander reads must not hide a trip
                    next_check = now + 0.005
                    with self._lock:
                        self._check_watchdog(now)
                self._flush_pending()
        finally:
            sel.close()

    def _serve_tcp_loop(self) -> None:
        """TCP: accept every pending client, reassemble frames, answer with :meth:`handle`.

        Non-blocking throughout: replies go to a per-client output buffer flushed when the
        socket is writable; a client whose unsent replies exceed ``tcp_out_cap`` bytes
        (it does not read) is disconnected and logged, the others are not held up.
        """
        lsock = self._sock
        assert lsock is not None
        sel = selectors.DefaultSelector()
        sel.register(lsock, selectors.EVENT_READ, None)
        conns: dict[socket.socket, _TcpConn] = {}
        cap = self.config.tcp_out_cap
        mono = time.monotonic
        next_check = 0.0

        def drop(conn: _TcpConn, why: str | None) -> None:
            try:
                sel.unregister(conn.sock)
            except (KeyError, ValueError):
                pass
            conns.pop(conn.sock, None)
            conn.sock.close()
            if why:
                self.counters["tcp_dropped"] += 1
                log.warning("TCP client %s disconnected: %s", _sender_text(conn.peer), why)
            with self._lock:
                if self._owner == conn.sender:  # the host is gone: do not wait for the watchdog
                    self._make_safe(f"owner TCP connection {_sender_text(conn.peer)} closed")

        def flush(conn: _TcpConn) -> bool:
            if conn.out:
                try:
                    n = conn.sock.send(conn.out)
                except (BlockingIOError, InterruptedError):
                    n = 0
                except OSError as e:
                    self.counters["send_errors"] += 1
                    drop(conn, f"send failed: {e}")
                    return False
                del conn.out[:n]
            want = selectors.EVENT_READ | (selectors.EVENT_WRITE if conn.out else 0)
            if want != conn.events:
                conn.events = want
                sel.modify(conn.sock, want, conn)
            return True

        try:
            while not self._stop.is_set():
                try:
                    events = sel.select(0.02)
                except (OSError, ValueError):
                    break
                for key, mask in events:
                    conn = key.data
                    if conn is None:  # the listening socket: accept all pending connects
                        while len(conns) < 4096:
                            try:
                                c, peer = lsock.accept()
                            except (BlockingIOError, InterruptedError):
                                break
                            except OSError as e:
                                log.debug("accept failed: %s", e)
                                break
                            c.setblocking(False)
                            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                            c.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 64 * 1024)
                            conn = _TcpConn(c, peer, ("tcp", next(self._conn_seq)))
                            conns[c] = conn
                            sel.register(c, selectors.EVENT_READ, conn)
                            self.counters["tcp_accepted"] += 1
                        continue
                    if conn.sock not in conns:
                        continue  # dropped earlier in this pass
                    if mask & selectors.EVENT_WRITE and not flush(conn):
                        continue
                    if not mask & selectors.EVENT_READ:
                        continue
                    try:
                        chunk = conn.sock.recv(16384)  # bounded: one busy client, one slice
                    except (BlockingIOError, InterruptedError):
                        continue
                    except OSError:
                        chunk = b""
                    if not chunk:  # the client closed
                        drop(conn, None)
                        continue
                    for msg in conn.reader.feed(chunk):
                        reply = self.handle(msg, conn.sender)
                        if reply is not None and not self.faults.mute:
                            conn.out += frame(reply)
                            self.counters["replies_sent"] += 1
                    if len(conn.out) > cap:
                        drop(conn, f"more than {cap} bytes of replies unread")
                        continue
                    flush(conn)
                now = mono()
                if now >= next_check:
                    next_check = now + 0.005
                    with self._lock:
                        self._check_watchdog(now)
        finally:
            for c in conns:
                c.close()
            sel.close()

    def _send(self, data: bytes, addr: tuple[str, int]) -> None:
        f = self.faults
        if f.mute:
            self.counters["replies_muted"] += 1
            return
        if f.drop_next > 0:
            f.drop_next -= 1
            self.counters["replies_dropped"] += 1
            return
        out = [(data, addr)]
        if f.reorder:
            if self._held is None:
                self._held = (data, addr)
                return
            out = [(data, addr), self._held]
            self._held = None
        if f.duplicate:
            out = [x for x in out for _ in (0, 1)]
        for d, a in out:
            if f.delay_s > 0:
                heapq.heappush(self._pending, (time.monotonic() + f.delay_s, next(self._seq), d, a))
            else:
                self._sendto(d, a)

    def _flush_pending(self) -> None:
        now = time.monotonic()
        while self._pending and self._pending[0][0] <= now:
            _, _, d, a = heapq.heappop(self._pending)
            self._sendto(d, a)

    def _sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            assert self._sock is not None
            self._sock.sendto(data, addr)
            self.counters["replies_sent"] += 1
        except OSError as e:  # e.g. the client went away; nothing to do but count
            self.counters["send_errors"] += 1
            log.debug("sendto %s failed: %s", addr, e)

    # ------------------------------------------------------------------ protocol
    def handle(self, datagram: bytes, sender: Any = _LOCAL) -> bytes | None:
        """Answer one request datagram from ``sender``; None means no reply (dropped, counted).

        This is the whole protocol logic, callable without sockets (tests do). ``sender``
        identifies the client for the ownership rule (UDP: the source address; TCP: the
        connection); calls without one all come from the same local sender. The requests
        the owner sends every control period take :meth:`_handle_fast`; anything it does
        not accept goes the general way (:meth:`_handle_general`).
        """
        self.counters["received"] += 1
        if self.config.record_requests:
            self.requests.append(bytes(datagram))
        if self._fast_path and len(datagram) in self._fast_lengths:
            reply = self._handle_fast(datagram, sender)
            if reply is not None:
                return reply
        return self._handle_general(datagram, sender)

    # -- fast path ------------------------------------------------------------------
    # A client sends three requests every control period: the force-offset write, the
    # force read (0x20 or 0x21) and the position read (0x11). Through the general path
    # (parse into a dataclass, isinstance dispatch, IdTable lookups, dataclasses.replace,
    # the full Commands.validate, generic reply packing) each took 17-40 us on a slow
    # interpreter.
    # The fast path recognises exactly these well-formed shapes by (command, sub-ID),
    # exact length and the collective-only mask, and answers them with precompiled
    # structs. It is equivalent to the general path: same reply bytes, state changes and
    # counters. Whatever it does not accept (another length, mask, ID or mode, a value the
    # shortcut cannot vouch for, no backend yet) it leaves untouched and returns None,
    # and handle() then runs the general path, which makes every error reply.

    def _init_fast_path(self) -> None:
        """Precompute the hot request shapes for this configuration (config is frozen)."""
        cfg = self.config
        head = 4 if cfg.message_id else 0
        self._read_len = head + 12  # 0xD0: [id] cmd mask sub
        self._write_i32_len = head + 16  # 0xCE with an Int32 value
        self._node_id = cfg.node_id
        self._force_offset_id = self._table.force_offset.id
        assert self._table.force_offset.fmt == "i", "fast force-offset write assumes an Int32 value"
        handlers: dict[tuple[int, int], Callable[[Cls2SimServer, bytes, int | None], bytes | None]] = {}
        if cfg.mode == "v2":  # external mode refuses settings; data reads are rare there
            handlers = {
                (COMMANDS.settings.id, self._force_offset_id): Cls2SimServer._fast_force_offset,
                (COMMANDS.data_read.id, DATA.position.id): Cls2SimServer._fast_read_position,
                (COMMANDS.data_read.id, DATA.force.id): Cls2SimServer._fast_read_force,
                (COMMANDS.data_read.id, DATA.force_normalised.id): Cls2SimServer._fast_read_force_normalised,
            }
        self._fast_handlers = handlers
        # A datagram over max_datagram is an error: leave it to the general path.
        lengths = (self._read_len, self._write_i32_len) if handlers else ()
        self._fast_lengths = frozenset(n for n in lengths if n <= cfg.max_datagram)

    def _handle_fast(self, datagram: bytes, sender: Any) -> bytes | None:
        """The owner's hot request answered, or None (nothing done): use the general path."""
        if self.config.message_id:
            msg_id, cmd, mask, sub = _REQ_HEAD_ID.unpack_from(datagram)
        else:
            cmd, mask, sub = _REQ_HEAD.unpack_from(datagram)
            msg_id = None
        fn = self._fast_handlers.get((cmd, sub))
        if fn is None or mask != self._collective:
            return None
        with self._lock:
            if self._backend is None or self._measurement is None or sender != self._owner:
                return None  # the general path decides (and applies the ownership rule)
            reply = fn(self, datagram, msg_id)
            if reply is not None:
                self._last_request = time.monotonic()
                self._safe = False
                self.counters["ok"] += 1
            return reply

    def _fast_force_offset(self, datagram: bytes, msg_id: int | None) -> bytes | None:
        """0xCE force offset: what :meth:`_apply_setting` does, without its generic checks.

        Only the offset changes, so the new commands are valid whenever the current ones
        passed Commands.validate (tracked by identity in ``_commands_validated``) and the
        offset is finite; otherwise the general path decides. An unchanged offset (a
        client sends it every period) keeps the current, equal Commands object, so that
        the backend's command cache, keyed on identity, still hits (6 us per emulator
        step).
        """
        if len(datagram) != self._write_i32_len:
            return None
        c = self._commands
        if c is not self._commands_validated:
            return None
        value = _I32.unpack_from(datagram, self._write_i32_len - 4)[0]
        torque = self._calibration.units_to_torque(value)
        if not -self._peak_torque_Nm <= torque <= self._peak_torque_Nm:
            return None  # out of range (or not finite): the general path refuses it
        if not _identical(torque, c.force_offset_Nm):
            c = Commands(
                friction_setting=c.friction_setting,
                damping_numerator=c.damping_numerator,
                damping_denominator=c.damping_denominator,
                scale_percent=c.scale_percent,
                force_offset_Nm=torque,
                trim_rad=c.trim_rad,
                move_back=c.move_back,
            )
        self._settings[self._force_offset_id] = value
        self._commands = self._commands_validated = c
        if msg_id is None:
            return _STATUS_OK_NO_ID
        return _STATUS_ID.pack(5, msg_id, codec.STATUS_OK)

    def _fast_read_position(self, datagram: bytes, msg_id: int | None) -> bytes | None:
        """0xD0 position (Float): the lock-step and retry logic of :meth:`_data_read`."""
        if len(datagram) != self._read_len:
            return None
        lockstep = self.config.lockstep
        if lockstep:
            if self.config.message_id and msg_id == self._last_lockstep_id and self._last_lockstep_reply:
                self.counters["lockstep_repeats"] += 1
                return self._last_lockstep_reply
            self._step_locked()
        p = self._calibration.angle_to_norm(self._measurement.hinge_angle_rad)
        reply = self._pack_f32_reply(msg_id, p)
        if lockstep:
            self._last_lockstep_id, self._last_lockstep_reply = msg_id, reply
        return reply

    def _fast_read_force(self, datagram: bytes, msg_id: int | None) -> bytes | None:
        """0xD0 force (Int32 internal units), as :meth:`_data_read`."""
        if len(datagram) != self._read_len:
            return None
        m = self._measurement
        value = _sat32(m.hinge_torque_Nm / self._calibration.torque_Nm_per_unit)
        if msg_id is None:
            return _DATA_I32.pack(7, codec.STATUS_OK, self._node_id, value)
        return _DATA_I32_ID.pack(11, msg_id, codec.STATUS_OK, self._node_id, value)

    def _fast_read_force_normalised(self, datagram: bytes, msg_id: int | None) -> bytes | None:
        """0xD0 normalised force (Float), as :meth:`_data_read`."""
        if len(datagram) != self._read_len:
            return None
        m = self._measurement
        return self._pack_f32_reply(msg_id, self._calibration.torque_to_force_norm(m.hinge_torque_Nm))

    def _pack_f32_reply(self, msg_id: int | None, value: float) -> bytes:
        """A one-record Float data reply, byte for byte as codec.pack_data_reply."""
        if msg_id is None:
            return _DATA_F32.pack(7, codec.STATUS_OK, self._node_id, value)
        return _DATA_F32_ID.pack(11, msg_id, codec.STATUS_OK, self._node_id, value)

    # -- general path ---------------------------------------------------------------
    def _handle_general(self, datagram: bytes, sender: Any = _LOCAL) -> bytes | None:
        """Parse, validate and answer any datagram (the reference for the fast path)."""
        cfg = self.config
        head = 4 if cfg.message_id else 0
        if len(datagram) < head + 4:
            self.counters["dropped_malformed"] += 1
            return None
        msg_id = codec.message_id_of(datagram, cfg.message_id)
        if len(datagram) > cfg.max_datagram:
            return self._error(cfg.error_unknown, msg_id, f"datagram of {len(datagram)} bytes too long")
        try:
            req = codec.parse_request(datagram, message_id=cfg.message_id, table=self._table)
        except Cls2SimParseError as e:
            cmd = int.from_bytes(datagram[head : head + 4], "little")
            if cmd in (COMMANDS.external_single.id, COMMANDS.external_dual.id):
                # External control has no status byte: a malformed one gets no reply.
                self.counters["dropped_malformed"] += 1
                log.debug("dropped malformed external control packet: %s", e)
                return None
            return self._error(cfg.error_unknown, msg_id, str(e))
        with self._lock:
            owner = self._owner
            is_write = not isinstance(req, DataRead) and not (
                isinstance(req, StateControl) and req.command == STATE_CMD_QUERY
            )
            if is_write and owner is not None and sender != owner:
                return self._refuse(req, sender, msg_id)
            # No owner: reads are answered but step nothing and arm nothing; the first
            # successful write makes its sender the owner (a write steps nothing either).
            feed = owner is not None and sender == owner
            try:
                reply = self._dispatch(req, feed)
            except _Reject as r:
                if isinstance(req, ExternalControl) and cfg.mode == "external":
                    self.counters["dropped_out_of_range"] += 1  # no status byte to send
                    log.debug("dropped external control packet: %s", r)
                    return None
                return self._error(r.status, msg_id, str(r))
            if owner is None and is_write:
                self._owner = owner = sender
                self._refused.clear()
                log.info("axis owned by %s (first write)", _sender_text(sender))
            if sender == owner:
                self._last_request = time.monotonic()
                self._safe = False
                if is_write and self._axis_state == AXIS_STATE_WATCHDOG:
                    self._set_axis_state(AXIS_STATE_READY)
            self.counters["ok"] += 1
            return reply

    def _refuse(self, req: codec.Request, sender: Any, msg_id: int | None) -> bytes | None:
        """A write from a sender that does not own the axis: nothing changes; logged once."""
        self.counters["refused_not_owner"] += 1
        if sender not in self._refused:
            if len(self._refused) >= 1024:
                self._refused.clear()
            self._refused.add(sender)
            log.warning(
                "write %s from %s refused: the axis is owned by %s (status 0x%02X; logged once "
                "per sender)", type(req).__name__, _sender_text(sender), _sender_text(self._owner),
                self.config.error_not_owner,
            )  # fmt: skip
        if isinstance(req, ExternalControl):
            if self.config.mode != "external":  # refused as it is for the owner
                return self._error(self.config.error_unknown, msg_id, "external control is off")
            self.counters["dropped_not_owner"] += 1
            return None  # external control has no status byte
        return self._error(self.config.error_not_owner, msg_id, "not the owner")

    def _error(self, status: int, msg_id: int | None, why: str) -> bytes:
        self.counters[f"error_{status:02X}"] += 1
        log.debug("error status 0x%02X: %s", status, why)
        return codec.pack_status_reply(status, msg_id=msg_id)

    def _check_mask(self, mask: int, *, allow_zero: bool = False) -> None:
        cfg = self.config
        if mask == 0 and allow_zero:
            return
        if mask >> 16:
            raise _Reject(
                cfg.error_bad_value,
                f"axis mask 0x{mask:08X} has bits above 0x8000 (unknown; Node ID mode not supported)",
            )
        if not mask & self._collective:
            raise _Reject(
                cfg.error_bad_value,
                f"axis mask 0x{mask:04X} selects no present axis; this emulator has only the "
                f"collective (0x{self._collective:04X})",
            )
        if cfg.absent_axis_policy == "error" and mask != self._collective:
            raise _Reject(
                cfg.error_bad_value,
                f"axis mask 0x{mask:04X} selects absent axes (policy 'error'); "
                f"only 0x{self._collective:04X} is present",
            )

    def _dispatch(self, req: codec.Request, feed: bool = True) -> bytes:
        cfg = self.config
        mid = req.msg_id
        if isinstance(req, ExternalControl):
            if cfg.mode != "external":
                raise _Reject(cfg.error_unknown, "external control is off (server in v2 mode)")
            return self._external(req)
        if cfg.mode == "external" and not (isinstance(req, DataRead) and cfg.external_allows_data_read):
            raise _Reject(cfg.error_unknown, f"{type(req).__name__} not available in external-control mode")
        if isinstance(req, SettingsWrite):
            self._check_mask(req.mask)
            self._apply_setting(req.setting_id, req.value)
            return codec.pack_status_reply(msg_id=mid)
        if isinstance(req, DataRead):
            return self._data_read(req, feed)
        if isinstance(req, OverrideControl):
            if req.mask == 0:
                self._overrides.clear()  # "send 0x00 as axis to disable all overrides"
                return codec.pack_status_reply(msg_id=mid)
            self._check_mask(req.mask)
            if req.override_id not in OVERRIDES:
                raise _Reject(cfg.error_unknown, f"unknown override ID 0x{req.override_id:X}")
            self._overrides.add(req.override_id)
            return codec.pack_status_reply(msg_id=mid)
        if isinstance(req, StateControl):
            self._check_mask(req.mask)
            self._state_command(req.command)
            rec = StateRecord(cfg.node_id, self._axis_state, cfg.temperature_C)
            return codec.pack_state_reply([rec], msg_id=mid)
        if isinstance(req, ProfileSelect):
            if req.name.lower() not in PROFILES:
                raise _Reject(cfg.error_bad_value, f"unknown profile {req.name!r}; known {sorted(PROFILES)}")
            self._select_profile(PROFILES[req.name.lower()])
            return codec.pack_status_reply(msg_id=mid)
        raise _Reject(cfg.error_unknown, f"unsupported request {req!r}")  # pragma: no cover

    def _state_command(self, command: int) -> None:
        if command == STATE_CMD_QUERY:
            return
        if command == STATE_CMD_INITIALISE:
            if self._axis_state == AXIS_STATE_FAULT:
                raise _Reject(self.config.error_bad_value, "axis in fault: send fault reset first")
            self._set_axis_state(AXIS_STATE_READY)  # initialisation is instantaneous here
        elif command == STATE_CMD_STOP:
            self._set_axis_state(AXIS_STATE_OFF)
        elif command == STATE_CMD_FAULT_RESET:
            if self._axis_state == AXIS_STATE_FAULT:
                self._set_axis_state(AXIS_STATE_OFF)
        else:
            raise _Reject(
                self.config.error_bad_value,
                f"state command {command} unknown; expected 0 query, 1 init, 2 stop, 3 fault reset",
            )

    def _select_profile(self, profile: SpringProfile) -> None:
        angle = self.measurement.hinge_angle_rad
        old = self._backend
        try:
            self._build_backend(profile, None)
        except ValueError as e:  # e.g. overrides that do not fit this profile; nothing changed
            raise _Reject(self.config.error_bad_value, f"profile {profile.name!r} rejected: {e}") from None
        angle = max(-self.backend.travel_rad, min(self.backend.travel_rad, angle))
        self._measurement = self.backend.reset(seed=self.config.seed, hinge_angle_rad=angle)
        if old is not None:
            old.close()
        hand, m = self._hand_torque_Nm, self._measurement
        self._init_model_state()
        # Keep the new backend's reset measurement: without it a data read before the
        # next step failed an assertion (and would have ended the serve loop).
        self._hand_torque_Nm, self._measurement = hand, m

    # -- settings -----------------------------------------------------------------
    def _apply_setting(self, sid: int, value: Any) -> None:
        """Validate, then commit ``value`` for setting ``sid``; raise _Reject unchanged."""
        cfg = self.config
        bad = cfg.error_bad_value
        t = self._table
        cal = self.calibration
        spec = t.by_id(sid)
        c = self._commands
        new_c = c
        damping = self._damping_pending
        ap_enable, ap_position = self._ap_enable, self._ap_position

        def finite(v: float) -> float:
            if not math.isfinite(v):
                raise _Reject(bad, f"{spec.name} must be finite, got {v!r}")
            return v

        def flag(v: int) -> bool:
            if v not in (0, 1):
                raise _Reject(bad, f"{spec.name} must be 0 or 1, got {v}")
            return bool(v)

        if cfg.strict_overrides:
            need = {
                t.trim_position.id: OVERRIDES.trim_position.id,
                t.autopilot_position.id: OVERRIDES.autopilot_position.id,
                t.force_scale.id: OVERRIDES.force_scale.id,
            }.get(sid)
            if need is not None and need not in self._overrides:
                raise _Reject(bad, f"{spec.name} needs override 0x{need:02X} first (strict mode)")

        def clamp(v: float, hi: float, what: str) -> float:
            if v > hi:
                log.info("%s=%r is inside the published range but above what the emulated unit "
                         "realises; clamped to %s", spec.name, value, what)  # fmt: skip
                return hi
            return v

        if sid == t.trim_position.id:
            v = finite(value)
            if abs(v) > 1.0:
                raise _Reject(bad, f"trim position must be in [-1, 1], got {v}")
            new_c = replace(c, trim_rad=cal.norm_to_angle(v))
        elif sid == t.force_scale.id:
            if not 0 <= value <= SCALE_UNITS_MAX:
                raise _Reject(bad, f"force scale must be in 0..{SCALE_UNITS_MAX}, got {value}")
            pct = clamp(cal.scale_units_to_percent(value), 100.0, "100 %")
            new_c = replace(c, scale_percent=pct)
        elif sid == t.friction.id:
            if value != 0 and not FRICTION_UNITS_MIN <= value <= FRICTION_UNITS_MAX:
                raise _Reject(
                    bad, f"friction must be 0 or in {FRICTION_UNITS_MIN}..{FRICTION_UNITS_MAX}, got {value}"
                )
            setting = clamp(cal.friction_units_to_setting(value), FRICTION_SETTING_MAX, "the model's maximum")
            new_c = replace(c, friction_setting=setting)
        elif sid == t.friction_engineering.id:
            v = finite(value)
            hi = cal.units_to_torque(FRICTION_UNITS_MAX)
            if not 0.0 <= v <= hi * (1 + 1e-6):  # float32 on the wire: 65.535 is 65.535004
                raise _Reject(bad, f"friction must be in [0, {hi:.6g}] N m, got {v}")
            setting = clamp(cal.friction_Nm_to_setting(v), FRICTION_SETTING_MAX, "the model's maximum")
            new_c = replace(c, friction_setting=setting)
        elif sid == t.force_offset.id:
            torque = cal.units_to_torque(value)
            pk = self._peak_torque_Nm
            if not -pk <= torque <= pk:
                raise _Reject(bad, f"force offset {torque:.6g} N m outside the rated +-{pk:.6g} N m")
            new_c = replace(c, force_offset_Nm=torque)
        elif sid == t.move_back_enable.id:
            new_c = replace(c, move_back=flag(value))
        elif sid == t.autopilot_enable.id:
            ap_enable = flag(value)
        elif sid == t.autopilot_position.id:
            ap_position = finite(value)
            if abs(ap_position) > 1.0:
                raise _Reject(bad, f"autopilot position must be in [-1, 1], got {ap_position}")
        elif sid in (t.damping_numerator.id, t.damping_denominator.id):
            v = finite(value)
            if not DAMPING_VALUE_MIN <= v <= DAMPING_VALUE_MAX:
                raise _Reject(
                    bad, f"{spec.name} must be in [{DAMPING_VALUE_MIN}, {DAMPING_VALUE_MAX}], got {v}"
                )
            damping = (v, damping[1]) if sid == t.damping_numerator.id else (damping[0], v)
            num, den = damping
            ratio = num / den
            if not DAMPING_SETTING_MIN <= ratio <= DAMPING_SETTING_MAX:
                # both halves in range, their ratio not realisable: the nearest one is applied
                r = min(DAMPING_SETTING_MAX, max(DAMPING_SETTING_MIN, ratio))
                log.info("damping %r/%r = %.6g is outside the realisable [%g, %g]; %g applied",
                         num, den, ratio, DAMPING_SETTING_MIN, DAMPING_SETTING_MAX, r)  # fmt: skip
                num = r * den
            new_c = replace(c, damping_numerator=num, damping_denominator=den)
        elif sid in (t.profile_mode.id, t.vibration_active.id):
            flag(value)
        elif isinstance(value, float):
            finite(value)
        if new_c is not c:
            try:
                new_c.validate(self.backend.travel_rad)
            except ValueError as e:
                raise _Reject(bad, f"{spec.name}={value!r} rejected: {e}") from None
        # commit (nothing above has changed state)
        self._settings[sid] = value
        if new_c is not c:
            self._commands_validated = new_c  # validated just above
        self._commands = new_c
        self._damping_pending = damping
        self._ap_enable, self._ap_position = ap_enable, ap_position

    # -- data ---------------------------------------------------------------------
    def _data_read(self, req: DataRead, feed: bool = True) -> bytes:
        cfg = self.config
        if req.data_id not in DATA:
            raise _Reject(cfg.error_unknown, f"unknown data ID 0x{req.data_id:X}")
        spec = DATA.by_id(req.data_id)
        if spec.name == "buttons":
            if req.mask == 0 or req.mask >> 16:
                raise _Reject(cfg.error_bad_value, f"axis mask 0x{req.mask:X} invalid for buttons")
            rec = ButtonsRecord(cfg.button_device_id, cfg.button_count, self._buttons)
            return codec.pack_data_reply(req.data_id, [rec], msg_id=req.msg_id)
        self._check_mask(req.mask)
        lockstep = spec.name == "position" and cfg.lockstep and feed  # bystanders do not step
        if lockstep:
            if cfg.message_id and req.msg_id == self._last_lockstep_id and self._last_lockstep_reply:
                self.counters["lockstep_repeats"] += 1
                return self._last_lockstep_reply
            self._step_locked()
        m = self._measurement
        assert m is not None
        cal = self.calibration
        p = cal.angle_to_norm(m.hinge_angle_rad)
        value: int | float = {
            "position": lambda: p,
            "position_int16": lambda: cal.norm_to_raw16(p),
            "position_raw": lambda: cal.norm_to_raw32(p),
            "force_normalised": lambda: cal.torque_to_force_norm(m.hinge_torque_Nm),
            "force": lambda: _sat32(m.hinge_torque_Nm / cal.torque_Nm_per_unit),
            "buttons_legacy": lambda: (
                int.from_bytes(self._buttons[:4].ljust(4, b"\0"), "little") & 0x7FFFFFFF
            ),
        }[spec.name]()
        reply = codec.pack_data_reply(req.data_id, [(cfg.node_id, value)], msg_id=req.msg_id)
        if lockstep:
            self._last_lockstep_id, self._last_lockstep_reply = req.msg_id, reply
        return reply

    # -- external control -----------------------------------------------------------
    def _external(self, req: ExternalControl) -> bytes:
        cfg = self.config
        cal = self.calibration
        # Collective is index 3 single seat; interleaved dual-seat order [INFERRED]
        # puts pilot and co-pilot at 6 and 7; both seats' forces add.
        force_units = req.forces[3] if not req.dual else req.forces[6] + req.forces[7]
        torque = cal.units_to_torque(force_units)
        if abs(torque) > self._peak_torque_Nm:
            raise _Reject(
                cfg.error_bad_value,
                f"external force {torque:.6g} N m outside the rated +-{self._peak_torque_Nm:.6g} N m",
            )
        if cfg.external_collective_active:
            self._commands = replace(self._commands, force_offset_Nm=torque)
        else:
            setting = min(100.0, cal.friction_Nm_to_setting(abs(torque)))
            self._commands = replace(self._commands, friction_setting=setting)
        if cfg.lockstep:
            self._step_locked()
        m = self._measurement
        assert m is not None
        pos = cal.norm_to_external(cal.angle_to_norm(m.hinge_angle_rad))
        n = 8 if req.dual else 4
        positions = [0.5] * n
        if req.dual:
            positions[6] = positions[7] = pos
        else:
            positions[3] = pos
        spec = COMMANDS.external_dual if req.dual else COMMANDS.external_single
        body = codec.pack_external_reply(positions, command=spec.id)
        if cfg.message_id and cfg.external_reply_has_id and req.msg_id is not None:
            body = req.msg_id.to_bytes(4, "little") + body
        return body


@dataclass(eq=False)
class _TcpConn:
    """One TCP client: its socket, peer address, sender key and buffers."""

    sock: socket.socket
    peer: Any
    sender: tuple[str, int]
    reader: FrameReader = field(default_factory=FrameReader)
    out: bytearray = field(default_factory=bytearray)
    events: int = selectors.EVENT_READ


def _sender_text(sender: Any) -> str:
    if isinstance(sender, tuple) and len(sender) >= 2 and isinstance(sender[0], str):
        host, port = sender[0], sender[1]
        return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    return repr(sender)


def _sat32(x: float) -> int:
    return int(max(-(2**31), min(2**31 - 1, round(x))))


def _identical(a: float, b: float) -> bool:
    """Same number, same type, same sign of zero: replacing one by the other is invisible."""
    return a == b and type(a) is type(b) and math.copysign(1.0, a) == math.copysign(1.0, b)


# --------------------------------------------------------------------------------------
# Separate process
# --------------------------------------------------------------------------------------


def _process_main(config: ServerConfig, factory: BackendFactory | None, q: Any, stop: Any) -> None:
    logging.basicConfig(level=logging.WARNING)
    try:
        srv = Cls2SimServer(config, backend_factory=factory).start()
    except Exception as e:  # report to the parent instead of dying silently
        q.put(("error", f"{type(e).__name__}: {e}"))
        return
    q.put(("port", srv.port))
    try:
        stop.wait()
    finally:
        srv.stop()


@dataclass
class ServerProcess:
    """Handle of a server running in a child process; ``port, stop = run_server_process()``."""

    port: int
    process: Any
    _stop_event: Any = field(repr=False)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the child to stop; terminate it if it does not within ``timeout_s``."""
        self._stop_event.set()
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout_s)

    def __iter__(self) -> Iterator[Any]:
        return iter((self.port, self.stop))

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def run_server_process(
    config: ServerConfig | None = None,
    *,
    backend_factory: BackendFactory | None = None,
    start_timeout_s: float = 60.0,
) -> ServerProcess:
    """Start :class:`Cls2SimServer` in a child process (spawn) and return its handle.

    Parameters
    ----------
    config:
        Server configuration; default ``ServerConfig(port=0)`` (ephemeral port).
    backend_factory:
        Picklable module-level factory; default the emulator.
    start_timeout_s:
        How long to wait for the child to bind, s (spawn re-imports numpy etc.).

    Raises
    ------
    RuntimeError
        If the child fails to start or bind in time.
    """
    config = config if config is not None else ServerConfig(port=0)
    ctx = mp.get_context("spawn")  # fork would copy the parent's threads and locks
    q = ctx.Queue()
    stop = ctx.Event()
    proc = ctx.Process(
        target=_process_main,
        args=(config, backend_factory, q, stop),
        name="cls2sim-server",
        daemon=True,
    )
    proc.start()
    import queue

    t_end = time.monotonic() + start_timeout_s
    while True:
        try:
            kind, value = q.get(timeout=0.1)
            break
        except queue.Empty:
            if not proc.is_alive():
                raise RuntimeError(
                    f"CLS2Sim server process exited with code {proc.exitcode} before binding "
                    "(a script that calls run_server_process needs an "
                    "'if __name__ == \"__main__\":' guard: the child is spawned)"
                ) from None
            if time.monotonic() > t_end:
                proc.terminate()
                raise RuntimeError(
                    f"CLS2Sim server process did not start within {start_timeout_s} s"
                ) from None
    if kind != "port":
        proc.join(1.0)
        raise RuntimeError(f"CLS2Sim server process failed to start: {value}")
    return ServerProcess(int(value), proc, stop)


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------


_SERVE_EPILOG = """\
safety rules:
  ownership  the first sender of a successful write (UDP: ip and port, TCP: the connection)
             owns the axis. Writes from anyone else get status 0x05 and change nothing
             (logged once per sender); their reads are answered but neither feed the
             watchdog nor step lock-step. Ownership ends when the owner's watchdog trips
             or its TCP connection closes; the next writer then owns the axis.
  watchdog   fed by the owner's requests only (reads and writes). After --watchdog s
             without one: force offset and external forces 0, move-back on, 0xCD state 4
             (until the next owner write), one log line. Trim, autopilot, profile,
             friction, damping and scale keep their values. Stopped (0xCD 2) or faulted
             axes apply no force offset at all.
  ranges     force offset within the rated peak torque (gear ratio x k_t x peak current,
             200 N m for the default unit); scale 0..1000 (above 100 %% clamped); friction
             0x25 0 or 20..65535 units, 0x26 0..65.535 N m (above the model's 100 setting
             units clamped); damping numerator and denominator 0.001..1000 each (ratio
             clamped to 0.01..1); trim and autopilot position -1..1; flags 0/1. Out of
             range: status 0x04, nothing changed.
  statuses   0x00 ok, 0x02 unknown command/ID or bad length, 0x04 bad axis or value out
             of range, 0x05 not the owner. 0xCD command 0 queries the state (a read).
  message ids on by default (--no-message-id for the vendor framing). A client without
             ids gets 7-byte replies '05 00 <its own command word> 02'; a client with ids
             talking to --no-message-id gets 3-byte replies '01 00 02'.
"""


def main(argv: Sequence[str] | None = None) -> int:
    """``serve [--host 127.0.0.1] [--port 15090] [--profile fly-by-wire] [--lockstep]
    [--cls-set PATH=VALUE ...]``.

    The project CLI's ``cls-env serve`` delegates here; a leading ``serve`` is optional.
    A bad ``--cls-set`` ends the command with one line on stderr and status 2, before any
    socket is opened.
    """
    import sys

    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in and args_in[0] == "serve":
        args_in = args_in[1:]
    p = argparse.ArgumentParser(
        prog="cls-env serve",
        description="Emulated collective CLS answering the CLS2Sim remote-control protocol over UDP "
        "(or TCP), on 127.0.0.1 by default (--host ::1 for IPv6 loopback).",
        epilog=_SERVE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--host", default=ServerConfig.host, help="bind address (default %(default)s)")
    p.add_argument(
        "--port",
        type=int,
        default=ServerConfig.port,
        help="UDP port, 0 = ephemeral (default %(default)s)",
    )
    p.add_argument(
        "--profile",
        default=ServerConfig.profile,
        choices=sorted(PROFILES),
        help="spring profile at start",
    )
    p.add_argument("--lockstep", action="store_true", help="advance one control period per position read")
    p.add_argument("--mode", default="v2", choices=["v2", "external"], help="protocol mode")
    p.add_argument(
        "--transport",
        default="udp",
        choices=["udp", "tcp"],
        help="udp (default) or tcp with a uint16 length frame per message (project convention)",
    )
    ids = p.add_mutually_exclusive_group()
    ids.add_argument(
        "--no-message-id",
        dest="message_id",
        action="store_false",
        help="the vendor's default framing: no uint32 message id (ids are on by default)",
    )
    ids.add_argument(
        "--message-id",
        dest="message_id",
        action="store_true",
        help="requests carry a uint32 message id (default)",
    )
    p.set_defaults(message_id=ServerConfig.message_id)
    p.add_argument(
        "--watchdog",
        type=float,
        default=ServerConfig.watchdog_s,
        help="watchdog time on the owner's requests, s (0 = off; default %(default)s)",
    )
    p.add_argument("--log-level", default="INFO", help="logging level (default %(default)s)")
    p.add_argument(
        "--cls-set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override a field of the emulated CLS (the unit under test), repeatable: part.field of "
        "hardware.params.EmulatorConfig, e.g. faults.latency_ms=20, faults.force_gain=1.15, "
        "inner_loop.gain_scale=0.5; applied on top of the selected profile",
    )
    a = p.parse_args(args_in)
    overrides = _parse_overrides(p, a.cls_set, a.profile)
    logging.basicConfig(level=a.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    cfg = ServerConfig(
        host=a.host,
        port=a.port,
        profile=a.profile,
        lockstep=a.lockstep,
        mode=a.mode,
        message_id=a.message_id,
        watchdog_s=a.watchdog,
        transport=a.transport,
    )
    srv = Cls2SimServer(cfg, backend_factory=EmulatorFactory(overrides))
    try:
        srv.start()
    except OSError as e:  # cannot bind: one line, not a traceback
        p.exit(2, f"{p.prog}: error: {e}\n")
    srv.serve_forever()
    return 0


def _parse_overrides(parser: argparse.ArgumentParser, texts: Sequence[str], profile: str) -> dict[str, Any]:
    """``--cls-set`` options as an overrides dict, checked at once against the start profile's
    configuration; a bad one exits with status 2 and one line. (A profile a client selects
    later that the overrides do not fit is refused then, with status ``error_bad_value``.)"""
    from ..overrides import parse_assignments
    from ..params import EmulatorConfig

    try:
        return parse_assignments(texts, EmulatorConfig(profile=get_profile(profile)))
    except ValueError as e:
        msg = " ".join(str(e).split())  # one line
        parser.exit(2, f"{parser.prog}: error: {msg}\n")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
