"""Safety of the CLS2Sim emulator server's link: one owner, the owner's watchdog, ranges, TCP.

The server is "a hardware link that is safe to put a person on": only one host controls
the lever, a host that goes silent loses its streamed forces within the watchdog time,
nothing outside the published ranges is applied, and one misbehaving TCP client does not
hold up the others. All traffic is on 127.0.0.1 (or ::1), ephemeral ports, bounded loops.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import time

import pytest

from hardware.cls2sim import codec
from hardware.cls2sim.codec import SETTINGS, STATUS_BAD_VALUE, STATUS_NOT_OWNER, STATUS_OK
from hardware.cls2sim.framing import FrameReader, frame
from hardware.cls2sim.server import (
    AXIS_STATE_FAULT,
    AXIS_STATE_OFF,
    AXIS_STATE_READY,
    AXIS_STATE_WATCHDOG,
    Cls2SimServer,
    ServerConfig,
    main,
)
from hardware.cls2sim.testing import LinearLeverBackend, linear_lever_factory

LOOPBACK = "127.0.0.1"
COLLECTIVE = 8


def stiff_lever(profile, seed=None) -> LinearLeverBackend:
    """A lever that settles in about a second (J 1 kg m^2, 80 N m/rad, damping ratio ~1)."""
    return LinearLeverBackend(profile, inertia_kgm2=1.0)


def server(factory=linear_lever_factory, **kw) -> Cls2SimServer:
    kw.setdefault("port", 0)
    kw.setdefault("lockstep", True)
    srv = Cls2SimServer(ServerConfig(**kw), backend_factory=factory)
    _ = srv.backend
    return srv


class Client:
    """A minimal independent UDP client with message ids (the server default)."""

    def __init__(self, srv: Cls2SimServer, host: str = LOOPBACK, message_id: bool = True) -> None:
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.s = socket.socket(fam, socket.SOCK_DGRAM)
        self.s.bind((host, 0))
        self.s.settimeout(1.0)
        self.addr = (host, srv.port)
        self.mid = message_id
        self.k = 100  # ids well away from the command codes 0xAE..0xD1

    def _id(self) -> int | None:
        if not self.mid:
            return None
        self.k += 1
        return self.k

    def raw(self, datagram: bytes) -> bytes:
        self.s.sendto(datagram, self.addr)
        return self.s.recv(256)

    def write(self, name: str, value) -> int:
        req = codec.pack_settings_write(COLLECTIVE, SETTINGS.by_name(name).id, value, msg_id=self._id())
        return codec.parse_status_reply(self.raw(req), message_id=self.mid).status

    def read(self, data_id: int = 0x11) -> codec.DataReply:
        return codec.parse_data_reply(
            self.raw(codec.pack_data_read(COLLECTIVE, data_id, msg_id=self._id())),
            data_id,
            message_id=self.mid,
        )

    def position(self) -> float:
        r = self.read(0x11)
        assert r.status == STATUS_OK
        return r.records[0][1]

    def state(self, command: int = 0) -> codec.StateReply:
        rep = self.raw(codec.pack_state_control(COLLECTIVE, command, msg_id=self._id()))
        return codec.parse_state_reply(rep, message_id=self.mid)

    def status_of(self, datagram: bytes) -> int:
        return codec.parse_reply_header(self.raw(datagram), message_id=self.mid)[1]

    def close(self) -> None:
        self.s.close()


def units(torque_Nm: float) -> int:
    return round(torque_Nm / 1e-3)  # the default calibration: 1 mN m per internal unit


# ------------------------------------------------------------------------ ownership


def test_a_second_client_cannot_take_the_lever_and_changes_nothing(caplog):
    with server(watchdog_s=0) as srv:
        owner, other = Client(srv), Client(srv)
        try:
            assert owner.write("trim_position", 0.2) == STATUS_OK
            assert owner.write("force_scale", 80) == STATUS_OK
            owner.position()
            before = srv.snapshot()
            with caplog.at_level(logging.WARNING, logger="hardware.cls2sim.server"):
                for name, value in [("trim_position", -0.9), ("move_back_enable", 0), ("force_scale", 0)]:
                    assert other.write(name, value) == STATUS_NOT_OWNER
                    assert other.write(name, value) == STATUS_NOT_OWNER
                assert other.status_of(codec.pack_profile_select("classic", msg_id=1)) == STATUS_NOT_OWNER
                assert other.status_of(codec.pack_override(COLLECTIVE, 2, msg_id=2)) == STATUS_NOT_OWNER
                assert other.status_of(codec.pack_state_control(COLLECTIVE, 2, msg_id=3)) == STATUS_NOT_OWNER
                # a bystander's reads are answered but do not step the lock-step model
                for _ in range(20):
                    other.position()
                assert other.state().records[0].state == AXIS_STATE_READY  # query: a read
            assert srv.snapshot() == before
            refusals = [r for r in caplog.records if "refused" in r.getMessage()]
            assert len(refusals) == 1  # logged once per sender
            assert srv.counters["refused_not_owner"] == 9
            owner.position()  # the owner's read steps
            assert srv.snapshot()["steps"] == before["steps"] + 1
            assert srv.commands.trim_rad == pytest.approx(srv.calibration.norm_to_angle(0.2), rel=1e-6)
            assert srv.commands.scale_percent == 80.0 and srv.commands.move_back
        finally:
            owner.close()
            other.close()


def test_without_an_owner_position_reads_step_nothing():
    srv = server(watchdog_s=0, message_id=True)
    steps0 = srv.backend.steps
    for k in range(5):
        srv.handle(codec.pack_data_read(8, 0x11, msg_id=101 + k), ("127.0.0.1", 40001))
    assert srv.backend.steps == steps0 and srv.owner is None
    fo = SETTINGS.force_offset.id
    srv.handle(codec.pack_settings_write(8, fo, 0, msg_id=200), ("127.0.0.1", 40002))
    srv.handle(codec.pack_data_read(8, 0x11, msg_id=201), ("127.0.0.1", 40002))
    srv.handle(codec.pack_data_read(8, 0x11, msg_id=106), ("127.0.0.1", 40001))
    assert srv.backend.steps == steps0 + 1  # only the owner's read


def test_a_bystander_reading_keeps_no_abandoned_offset_alive_and_the_lever_returns_to_trim(caplog):
    with server(stiff_lever, lockstep=False, watchdog_s=0.5) as srv:
        owner, reader = Client(srv), Client(srv)
        try:
            assert owner.write("trim_position", 0.3) == STATUS_OK
            assert owner.write("move_back_enable", 0) == STATUS_OK  # spring released
            assert owner.write("friction", 0) == STATUS_OK  # no friction band around the trim
            with caplog.at_level(logging.WARNING, logger="hardware.cls2sim.server"):
                assert owner.write("force_offset", units(8.0)) == STATUS_OK
                t_last = time.monotonic()  # the owner goes silent here
                assert srv.commands.force_offset_Nm == pytest.approx(8.0)
                t_trip = None
                while time.monotonic() - t_last < 1.5:
                    reader.position()  # a bystander polls the position every 50 ms
                    if t_trip is None and srv.counters["watchdog_trips"]:
                        t_trip = time.monotonic()
                    time.sleep(0.05)
            assert t_trip is not None and t_trip - t_last < 0.6, t_trip and t_trip - t_last
            assert srv.counters["watchdog_trips"] == 1
            trips = [r for r in caplog.records if r.getMessage().startswith("watchdog")]
            assert len(trips) == 1
            c = srv.commands
            assert c.force_offset_Nm == 0.0 and c.move_back
            assert reader.state().records[0].state == AXIS_STATE_WATCHDOG
            assert srv.owner is None
            t_end = time.monotonic() + 2.5
            while abs(reader.position() - 0.3) > 0.02 and time.monotonic() < t_end:
                time.sleep(0.05)
            assert reader.position() == pytest.approx(0.3, abs=0.02)  # back at its trim
            # a new host takes over by writing; its write clears the watchdog state
            assert reader.write("force_offset", 0) == STATUS_OK
            assert reader.state().records[0].state == AXIS_STATE_READY
            assert owner.write("force_offset", units(8.0)) == STATUS_NOT_OWNER
        finally:
            owner.close()
            reader.close()


def test_the_watchdog_says_nothing_before_a_first_client(caplog):
    with caplog.at_level(logging.WARNING, logger="hardware.cls2sim.server"):
        with server(lockstep=False, watchdog_s=0.05) as srv:
            time.sleep(0.3)
            reader = Client(srv)
            try:
                reader.position()  # reads alone take no ownership and arm nothing
                time.sleep(0.2)
            finally:
                reader.close()
            assert srv.counters["watchdog_trips"] == 0 and srv.owner is None
    assert not [r for r in caplog.records if "watchdog" in r.getMessage()]


def _ap_writer(period_s: float, watchdog_s: float, n_writes: int) -> None:
    with server(stiff_lever, lockstep=False, watchdog_s=watchdog_s) as srv:
        host = Client(srv)
        try:
            assert host.write("friction", 0) == STATUS_OK  # no friction band around the target
            assert host.write("autopilot_position", -0.5) == STATUS_OK
            assert host.write("autopilot_enable", 1) == STATUS_OK
            for _ in range(n_writes):
                time.sleep(period_s)
                assert host.write("autopilot_position", -0.5) == STATUS_OK  # takes ownership again
            time.sleep(period_s)
            assert srv.counters["watchdog_trips"] == n_writes + 1  # tripped after every write
            snap = srv.snapshot()
            assert snap["ap"] == (True, -0.5)  # the autopilot it enabled is still on
            assert host.position() == pytest.approx(-0.5, abs=0.02)  # and its target reached
        finally:
            host.close()


def test_a_slow_writer_keeps_its_autopilot_scaled():
    """The 5 s writer against the 0.5 s watchdog, time-scaled by 1/4 (0.125 s watchdog)."""
    _ap_writer(period_s=1.25, watchdog_s=0.125, n_writes=1)


@pytest.mark.slow
def test_a_vendor_style_client_writing_every_5_s_keeps_its_autopilot():
    _ap_writer(period_s=5.0, watchdog_s=0.5, n_writes=1)


@pytest.mark.parametrize("how", ["stop", "fault"])
def test_a_stopped_or_faulted_axis_applies_no_offset(how):
    srv = server(watchdog_s=0, message_id=False)
    write = lambda name, v: srv.handle(codec.pack_settings_write(8, SETTINGS.by_name(name).id, v))  # noqa: E731
    assert write("move_back_enable", 0) == codec.pack_status_reply()
    if how == "stop":
        rep = codec.parse_state_reply(srv.handle(codec.pack_state_control(8, 2)))
        assert rep.records[0].state == AXIS_STATE_OFF
    else:
        srv.inject_fault()
    assert write("force_offset", units(20.0)) == codec.pack_status_reply()  # stored ...
    assert srv.commands.force_offset_Nm == 0.0  # ... not applied
    x0 = srv.measurement.hinge_angle_rad
    srv.step(500)
    assert srv.measurement.hinge_angle_rad == x0
    if how == "fault":
        assert srv.snapshot()["axis_state"] == AXIS_STATE_FAULT
        srv.handle(codec.pack_state_control(8, 3))  # fault reset -> off: still none
        assert srv.commands.force_offset_Nm == 0.0
    assert codec.parse_state_reply(srv.handle(codec.pack_state_control(8, 1))).records[0].state == 2
    assert srv.commands.force_offset_Nm == pytest.approx(20.0)  # ready again: applied


# ------------------------------------------------------------------------ ranges


def _out_of_range(peak_units: int):
    return [
        ("force_offset", peak_units + 1),
        ("force_offset", -peak_units - 1),
        ("force_offset", 2**31 - 1),  # 2.1e6 N m
        ("force_offset", -(2**31)),
        ("force_scale", 1001),
        ("force_scale", 65535),
        ("friction", 1),
        ("friction", 19),
        ("friction_engineering", -0.001),
        ("friction_engineering", 65.6),
        ("friction_engineering", math.inf),
        ("damping_numerator", 1e9),
        ("damping_numerator", 0.0),
        ("damping_denominator", 1e4),
        ("damping_denominator", 1e-4),
        ("damping_numerator", math.nan),
        ("trim_position", 1.0001),
        ("trim_position", -1.5),
        ("autopilot_position", 2.0),
        ("autopilot_enable", 2),
        ("move_back_enable", 255),
        ("profile_mode", 3),
    ]


def test_no_write_outside_its_range_changes_any_state():
    srv = server(watchdog_s=0, message_id=False)
    peak = srv.peak_torque_Nm
    assert peak == pytest.approx(20.0 * 1.5 * 5 * 0.08 * 16.7)  # gear x k_t x i_peak = 200.4 N m
    peak_units = units(peak) - 1  # the largest whole unit inside the rating
    for name, value in _out_of_range(units(peak)):
        before = srv.snapshot()
        rep = srv.handle(codec.pack_settings_write(8, SETTINGS.by_name(name).id, value))
        assert rep == codec.pack_status_reply(STATUS_BAD_VALUE), (name, value)
        assert srv.snapshot() == before, (name, value)
    # the fast path (force offset, the per-period write) refuses the same way
    srv2 = server(watchdog_s=0, message_id=True)
    fo = SETTINGS.force_offset.id
    assert srv2.handle(codec.pack_settings_write(8, fo, 0, msg_id=1))[-1] == STATUS_OK  # owner
    before = srv2.snapshot()
    for k, v in enumerate((peak_units + 2, -(2**31), 2**31 - 1)):
        assert srv2.handle(codec.pack_settings_write(8, fo, v, msg_id=10 + k))[-1] == STATUS_BAD_VALUE
        assert srv2.snapshot() == before


def test_values_inside_the_published_ranges_are_accepted_and_clamped_where_needed(caplog):
    srv = server(watchdog_s=0, message_id=False)
    ok = codec.pack_status_reply()
    peak_units = int(srv.peak_torque_Nm / 1e-3)

    def write(name, v):
        return srv.handle(codec.pack_settings_write(8, SETTINGS.by_name(name).id, v))

    with caplog.at_level(logging.INFO, logger="hardware.cls2sim.server"):
        for name, value in [
            ("friction", 20),
            ("friction", 0),
            ("friction", 65535),
            ("friction_engineering", 65.535),
            ("force_scale", 999),
            ("force_scale", 1000),
            ("force_scale", 0),
            ("damping_numerator", 1000.0),
            ("damping_denominator", 0.001),
            ("damping_numerator", 0.001),
            ("damping_denominator", 1000.0),
            ("trim_position", -1.0),
            ("autopilot_position", 1.0),
            ("force_offset", peak_units),
            ("force_offset", -peak_units),
        ]:
            assert write(name, value) == ok, (name, value)
    assert "clamped" in caplog.text
    assert write("force_scale", 1000) == ok
    assert srv.commands.scale_percent == 100.0  # the model's maximum
    assert write("friction", 65535) == ok
    assert srv.commands.friction_setting == 100.0
    assert write("friction", 400) == ok
    assert srv.commands.friction_setting == pytest.approx(8.0)  # realisable: exact
    assert srv.commands.damping_setting == pytest.approx(0.01)  # 0.001 / 1000 -> the minimum


# ------------------------------------------------------------------------ message ids


def test_a_framing_mismatch_is_visible_in_the_first_reply():
    """What a client that disagrees with the server about message ids receives."""
    with server(watchdog_s=0) as with_ids, server(watchdog_s=0, message_id=False) as without:
        plain = Client(with_ids, message_id=False)
        tagged = Client(without, message_id=True)
        try:
            # no ids -> ids server: 7 bytes, length 5, then the client's own command word
            # where the id would be, then status 0x02; the client reads status 0xD0
            req = codec.pack_data_read(COLLECTIVE, 0x11)
            assert plain.raw(req) == b"\x05\x00" + struct.pack("<I", 0xD0) + b"\x02"
            req = codec.pack_settings_write(COLLECTIVE, SETTINGS.force_offset.id, 0)
            assert plain.raw(req) == b"\x05\x00" + struct.pack("<I", 0xCE) + b"\x02"
            # ids -> no-ids server: 3 bytes 01 00 02, shorter than any reply with an id
            req = codec.pack_data_read(COLLECTIVE, 0x11, msg_id=101)
            assert tagged.raw(req) == b"\x01\x00\x02"
            req = codec.pack_state_control(COLLECTIVE, 0, msg_id=102)
            assert tagged.raw(req) == b"\x01\x00\x02"
            assert with_ids.snapshot()["owner"] is None and without.snapshot()["owner"] is None
        finally:
            plain.close()
            tagged.close()


def test_serve_defaults_to_message_ids_and_accepts_both_spellings(monkeypatch):
    seen = []
    monkeypatch.setattr(Cls2SimServer, "start", lambda self: seen.append(self.config.message_id) or self)
    monkeypatch.setattr(Cls2SimServer, "serve_forever", lambda self: None)
    assert ServerConfig().message_id is True
    for argv, want in [([], True), (["--message-id"], True), (["--no-message-id"], False)]:
        assert main(["serve", "--port", "0", *argv]) == 0
        assert seen[-1] is want


# ------------------------------------------------------------------------ TCP


def _tcp(srv: Cls2SimServer, host: str = LOOPBACK, rcvbuf: int | None = None) -> socket.socket:
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    s = socket.socket(fam, socket.SOCK_STREAM)
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.settimeout(2.0)
    s.connect((host, srv.port))
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def _tcp_exchange(s: socket.socket, req: bytes, reader: FrameReader) -> bytes:
    s.sendall(frame(req))
    while True:
        msgs = reader.feed(s.recv(4096))
        if msgs:
            return msgs[0]


def test_a_tcp_client_that_never_reads_does_not_starve_another(caplog):
    with server(transport="tcp", watchdog_s=0, tcp_out_cap=16384) as srv:
        hog = _tcp(srv, rcvbuf=4096)
        good = _tcp(srv)
        try:
            burst = frame(codec.pack_data_read(COLLECTIVE, 0x21, msg_id=200)) * 4000
            reader = FrameReader()
            worst = 0.0
            with caplog.at_level(logging.WARNING, logger="hardware.cls2sim.server"):
                for k in range(40):
                    if srv.counters["tcp_dropped"] == 0:
                        try:
                            hog.sendall(burst)  # 4000 requests, no reads
                        except OSError:
                            pass
                    t0 = time.perf_counter()
                    rep = _tcp_exchange(good, codec.pack_data_read(COLLECTIVE, 0x11, msg_id=300 + k), reader)
                    worst = max(worst, time.perf_counter() - t0)
                    assert codec.parse_data_reply(rep, 0x11, message_id=True).status == STATUS_OK
            assert srv.counters["tcp_dropped"] == 1  # the hog, and only it
            assert "unread" in caplog.text
            assert worst < 0.25, worst  # the good client never waited on the hog
        finally:
            hog.close()
            good.close()


def test_200_sequential_tcp_connects_are_served_quickly():
    with server(transport="tcp", watchdog_s=0) as srv:
        t0 = time.perf_counter()
        for k in range(200):
            s = _tcp(srv)
            try:
                rep = _tcp_exchange(s, codec.pack_data_read(COLLECTIVE, 0x11, msg_id=1000 + k), FrameReader())
                assert codec.parse_data_reply(rep, 0x11, message_id=True).status == STATUS_OK
            finally:
                s.close()
        dt = time.perf_counter() - t0
        assert srv.counters["tcp_accepted"] == 200
    print(f"200 sequential TCP connect + request + close: {dt:.3f} s")
    assert dt < 3.0, dt


def test_the_tcp_owner_closing_its_connection_makes_the_axis_safe_at_once():
    with server(transport="tcp", watchdog_s=0) as srv:
        s = _tcp(srv)
        reader = FrameReader()
        req = codec.pack_settings_write(COLLECTIVE, SETTINGS.force_offset.id, units(5.0), msg_id=101)
        assert _tcp_exchange(s, req, reader)[-1] == STATUS_OK
        assert srv.owner is not None and srv.commands.force_offset_Nm == pytest.approx(5.0)
        s.close()
        t_end = time.monotonic() + 2.0
        while srv.owner is not None and time.monotonic() < t_end:
            time.sleep(0.01)
        assert srv.owner is None and srv.commands.force_offset_Nm == 0.0 and srv.commands.move_back


# ------------------------------------------------------------------------ IPv6


def _has_ipv6_loopback() -> bool:
    if not socket.has_ipv6:
        return False
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _has_ipv6_loopback(), reason="no IPv6 loopback on this machine")
@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_ipv6_loopback_serves(transport):
    with server(host="::1", transport=transport, watchdog_s=0) as srv:
        if transport == "udp":
            c = Client(srv, host="::1")
            try:
                assert c.write("trim_position", 0.1) == STATUS_OK
                c.position()
            finally:
                c.close()
        else:
            s = _tcp(srv, host="::1")
            try:
                rep = _tcp_exchange(s, codec.pack_data_read(COLLECTIVE, 0x11, msg_id=101), FrameReader())
                assert codec.parse_data_reply(rep, 0x11, message_id=True).status == STATUS_OK
            finally:
                s.close()


# ------------------------------------------------------------------------ external control


def test_external_control_forces_are_range_checked_and_guarded_by_the_watchdog():
    srv = server(mode="external", external_collective_active=True, watchdog_s=0.5, message_id=False)
    peak_units = units(srv.peak_torque_Nm)
    before = srv.snapshot()
    assert srv.handle(codec.pack_external([0, 0, 0, peak_units + 10])) is None  # no status byte
    assert srv.snapshot() == before and srv.counters["dropped_out_of_range"] == 1
    rep = srv.handle(codec.pack_external([0, 0, 0, units(5.0)]))
    assert codec.parse_external_reply(rep).command == 0xAF
    assert srv.commands.force_offset_Nm == pytest.approx(5.0)
    with srv._lock:  # the owner has been silent for 1 s
        srv._check_watchdog(time.monotonic() + 1.0)
    c = srv.commands
    assert c.force_offset_Nm == 0.0 and c.move_back and srv.owner is None
    assert srv.snapshot()["axis_state"] == AXIS_STATE_WATCHDOG
