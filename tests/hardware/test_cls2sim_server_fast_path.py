"""The server's fast path for the per-period requests against its general path.

:meth:`Cls2SimServer.handle` answers the force-offset write and the force/position reads
through precompiled structs and falls back to the general parser for anything else. The
fast path must be invisible: every test here feeds the same datagrams to a server with
the fast path and to one with it switched off (the private ``_fast_path`` flag) and
requires the same reply bytes, the same state and the same counters after every one.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.cls2sim import codec
from hardware.cls2sim.calibration import Calibration, travel_rad_for_profile
from hardware.cls2sim.codec import DATA
from hardware.cls2sim.server import Cls2SimServer, ServerConfig
from hardware.cls2sim.testing import linear_lever_factory

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def pair(**kw) -> tuple[Cls2SimServer, Cls2SimServer]:
    """A server with the fast path and an identical one without it."""
    kw.setdefault("port", 0)
    kw.setdefault("lockstep", True)
    kw.setdefault("watchdog_s", 0.0)
    kw.setdefault("message_id", False)  # the server default is on; both framings are tested
    out = []
    for fast in (True, False):
        srv = Cls2SimServer(ServerConfig(**kw), backend_factory=linear_lever_factory)
        _ = srv.backend
        srv._fast_path = fast
        out.append(srv)
    return out[0], out[1]


def state(srv: Cls2SimServer) -> dict:
    return {
        **srv.snapshot(),
        "settings": dict(srv._settings),
        "measurement": srv._measurement,
        "lockstep": (srv._last_lockstep_id, srv._last_lockstep_reply),
        "safe": srv._safe,
        "counters": dict(srv.counters),
        "backend_steps": srv.backend.steps,
    }


def same(fast: Cls2SimServer, general: Cls2SimServer, datagrams) -> int:
    """Feed both servers; assert identical replies and state after each datagram."""
    n_ok = 0
    for d in datagrams:
        ok_before = fast.counters["ok"]
        a, b = fast.handle(d), general.handle(d)
        assert a == b, d.hex()
        assert state(fast) == state(general), d.hex()
        n_ok += fast.counters["ok"] > ok_before
    return n_ok


def hot(table, k: int | None, offset: int = 100) -> list[bytes]:
    """One period of a client: force-offset write, force reads, position read."""
    return [
        codec.pack_settings_write(8, table.force_offset.id, offset, msg_id=k, table=table),
        codec.pack_data_read(8, DATA.force.id, msg_id=k),
        codec.pack_data_read(8, DATA.force_normalised.id, msg_id=k),
        codec.pack_data_read(8, DATA.position.id, msg_id=k),
    ]


def malformed(table, k: int | None) -> list[bytes]:
    """Variants of the hot requests the fast path must hand to the general path."""
    fo = table.force_offset.id
    w = codec.pack_settings_write(8, fo, 5, msg_id=k, table=table)
    r = codec.pack_data_read(8, DATA.position.id, msg_id=k)
    f = codec.pack_data_read(8, DATA.force.id, msg_id=k)
    head = 4 if k is not None else 0
    ce = struct.pack("<I", 0xCE)
    # wrong lengths: truncated, padded, a read-sized write, a write-sized read
    out = [w[:-1], w + b"\0", w[:-4], r[:-1], r + b"\0", r + bytes(4), f + bytes(4)]
    out += [w[: head + 3], r[: head + 4]]  # too short for a header
    for mask in (0, 2, 0x0F, 0x18, 0x10008, 0xFFFFFFFF):  # bad or unusual masks
        out.append(codec.pack_settings_write(mask, fo, 5, msg_id=k, table=table))
        out.append(codec.pack_data_read(mask, DATA.position.id, msg_id=k))
        out.append(codec.pack_data_read(mask, DATA.force.id, msg_id=k))
    prefix = w[:head]
    out += [
        codec.pack_data_read(8, 0x55, msg_id=k),  # unknown data ID, read length
        codec.pack_data_read(8, DATA.buttons.id, msg_id=k),
        codec.pack_data_read(8, DATA.position_raw.id, msg_id=k),
        prefix + ce + struct.pack("<II", 8, 0xEE) + struct.pack("<i", 5),  # unknown setting
        prefix + struct.pack("<III", 0xD2, 8, fo) + struct.pack("<i", 5),  # unknown command
        # Float settings of the same length as the force-offset write: non-finite and
        # out of range values are refused by the general path.
        codec.pack_settings_write(8, table.trim_position.id, math.inf, msg_id=k, table=table),
        codec.pack_settings_write(8, table.trim_position.id, math.nan, msg_id=k, table=table),
        codec.pack_settings_write(8, table.trim_position.id, 3.0, msg_id=k, table=table),
        codec.pack_settings_write(8, table.force_scale.id, 500, msg_id=k, table=table),
        codec.pack_settings_write(8, fo, INT32_MAX, msg_id=k, table=table),
        codec.pack_settings_write(8, fo, INT32_MIN, msg_id=k, table=table),
    ]
    return out


@pytest.mark.parametrize(
    "config",
    [
        {"message_id": True},
        {"message_id": False},
        {"message_id": True, "lockstep": False},
        {"message_id": True, "absent_axis_policy": "error", "node_id": 0xBEEF},
        {"message_id": True, "mode": "external"},
        {"message_id": False, "max_datagram": 14},
        {"message_id": True, "strict_overrides": True},
    ],
    ids=["id", "no-id", "realtime", "policy-error", "external", "small-max", "strict"],
)
def test_fast_path_matches_general_path_for_hot_and_malformed_requests(config):
    fast, general = pair(**config)
    t = fast._table
    mid = config.get("message_id")
    seq = []
    for k in range(1, 6):
        seq += hot(t, k if mid else None, offset=100 * k - 250)
        seq += malformed(t, 1000 + k if mid else None)
        seq += hot(t, k if mid else None)  # same id again: the lock-step retry answer
    n_ok = same(fast, general, seq)
    assert n_ok > 0 and fast.counters["ok"] == general.counters["ok"]
    # hand the fast path a moving lever too: a hand torque and some steps
    for s in (fast, general):
        s.set_hand_torque(3.0)
        s.step(20)
    same(fast, general, hot(t, 77 if mid else None, offset=-4000) * 3)


def test_fast_path_is_taken_for_the_hot_requests():
    """After the first write (which validates the commands the general way) the hot
    requests never reach the general path."""
    fast, _ = pair(message_id=True)
    t = fast._table
    for d in hot(t, 0):
        fast.handle(d)
    fast._handle_general = None  # any fallback now raises TypeError
    for k in range(1, 4):
        for d in hot(t, k) + hot(t, k):
            assert fast.handle(d) is not None
    assert fast.counters["ok"] == 4 + 24
    assert fast.counters["lockstep_repeats"] == 3


def test_state_changed_elsewhere_is_seen_by_the_fast_write():
    """Commands replaced by other writes, the watchdog, the autopilot or a profile
    switch: the fast force-offset write keeps every other field and stays valid."""
    fast, general = pair(message_id=True)
    t = fast._table
    w = lambda name, v, k: codec.pack_settings_write(8, getattr(t, name).id, v, msg_id=k, table=t)  # noqa: E731
    seq = [
        w("force_offset", 300, 1),
        w("trim_position", 0.25, 2),
        w("force_offset", -300, 3),
        w("friction", 400, 4),
        w("damping_numerator", 2.0, 5),
        w("damping_denominator", 20.0, 6),
        w("force_offset", 50, 7),
        w("autopilot_enable", 1, 8),
        w("autopilot_position", -0.5, 9),
        *hot(t, 10),
        w("autopilot_position", 0.5, 11),
        *hot(t, 12),
        codec.pack_profile_select("classic", msg_id=13),
        *hot(t, 14),
        w("move_back_enable", 0, 15),
        *hot(t, 16),
    ]
    same(fast, general, seq)
    for s in (fast, general):
        s._make_safe("test")  # the watchdog's action
    same(fast, general, hot(t, 17) + hot(t, 18))
    assert fast.commands == general.commands
    assert fast.commands.force_offset_Nm == pytest.approx(0.1)


def test_a_force_offset_that_overflows_the_calibration_is_refused_the_same_way():
    cal = Calibration(travel_rad=travel_rad_for_profile("fly-by-wire"), torque_Nm_per_unit=1e300)
    fast, general = pair(message_id=True, calibration=cal)
    t = fast._table
    seq = hot(t, 1, offset=0) + hot(t, 2, offset=INT32_MAX) + hot(t, 3, offset=1)
    same(fast, general, seq)
    # INT32_MAX units are not a finite torque; 1 unit (1e300 N m) is beyond the rated one
    assert fast.counters["error_04"] == 2
    assert not math.isfinite(INT32_MAX * 1e300)


_POOL_MID = hot(codec.SETTINGS, 1) + malformed(codec.SETTINGS, 2)


@settings(max_examples=60, deadline=None)
@given(
    picks=st.lists(st.integers(0, len(_POOL_MID) - 1), min_size=1, max_size=40),
    ids=st.lists(st.integers(0, 3), min_size=40, max_size=40),
    offsets=st.lists(st.integers(INT32_MIN, INT32_MAX), min_size=40, max_size=40),
)
def test_random_sequences_of_hot_and_malformed_requests_agree(picks, ids, offsets):
    """Random orders, repeated message ids (retries), random offsets."""
    fast, general = pair(message_id=True)
    t = fast._table
    seq = []
    for i, p in enumerate(picks):
        d = bytearray(_POOL_MID[p])
        if len(d) >= 4:
            d[0:4] = struct.pack("<I", ids[i])
        if len(d) == 20 and d[12:16] == struct.pack("<I", t.force_offset.id):
            d[16:20] = struct.pack("<i", offsets[i] // 1000)  # keep the lever in range
        seq.append(bytes(d))
    same(fast, general, seq)


def test_autopilot_commands_are_one_object_while_nothing_changes():
    """The backend caches loaded commands by identity: with the autopilot on, every
    period must not hand it a fresh (equal) object, and any change must show."""
    fast, general = pair(message_id=True)
    t = fast._table
    w = lambda name, v, k: codec.pack_settings_write(8, getattr(t, name).id, v, msg_id=k, table=t)  # noqa: E731
    same(fast, general, [w("autopilot_enable", 1, 1), w("autopilot_position", -0.5, 2)])
    fast.step(1)
    first = fast.backend.last_commands
    fast.step(5)
    assert fast.backend.last_commands is first
    assert first.trim_rad == pytest.approx(-0.5 * fast.backend.travel_rad) and first.move_back
    general.step(6)
    for d in (w("autopilot_position", 0.25, 3), w("force_offset", 40, 4)):
        same(fast, general, [d])
        fast.step(1)
        general.step(1)
        assert fast.backend.last_commands is not first
        assert fast.backend.last_commands == general.backend.last_commands == general.commands
        assert state(fast) == state(general)
        first = fast.backend.last_commands


@pytest.mark.parametrize("lockstep", [True, False])
def test_data_reads_right_after_a_profile_select_are_answered(lockstep):
    """Regression: the profile switch dropped the measurement, so a read before the next
    step raised AssertionError out of handle() (ending the serve loop)."""
    fast, general = pair(message_id=True, lockstep=lockstep)
    t = fast._table
    reads = [codec.pack_data_read(8, i, msg_id=5) for i in (0x10, 0x11, 0x12, 0x20, 0x21)]
    same(fast, general, [codec.pack_profile_select("classic", msg_id=4), *reads, *hot(t, 6)])
    rep = codec.parse_data_reply(fast.handle(codec.pack_data_read(8, 0x21, msg_id=7)), 0x21, message_id=True)
    assert rep.status == 0 and len(rep.records) == 1


def test_an_unchanged_force_offset_keeps_the_commands_object():
    """The client writes the offset every period; an unchanged value must not hand the
    backend a new (equal) Commands object, which would defeat its identity cache."""
    fast, general = pair(message_id=True)
    t = fast._table
    same(fast, general, hot(t, 1, offset=250))
    c = fast._commands
    same(fast, general, hot(t, 2, offset=250) + hot(t, 3, offset=250))
    assert fast._commands is c and fast.backend.last_commands is c
    same(fast, general, hot(t, 4, offset=0) + hot(t, 5, offset=0))
    assert fast._commands is not c and fast._commands.force_offset_Nm == 0.0
