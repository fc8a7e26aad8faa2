"""TCP transport (project framing convention) for client and server."""

import math

import pytest

from hardware.backend import Commands
from hardware.cls2sim import DEFAULT_DAMPING_IDS
from hardware.cls2sim.client import Cls2SimBackend
from hardware.cls2sim.framing import FrameReader, frame
from hardware.cls2sim.server import Cls2SimServer, ServerConfig


def test_frame_round_trip_across_arbitrary_chunks():
    msgs = [b"", b"\x01", bytes(range(200)), b"\xce" * 3000]
    stream = b"".join(frame(m) for m in msgs)
    for chunk in (1, 3, 7, 64, len(stream)):
        r = FrameReader()
        got = []
        for i in range(0, len(stream), chunk):
            got += r.feed(stream[i : i + chunk])
        assert got == msgs
    with pytest.raises(ValueError, match="uint16"):
        frame(b"x" * 70000)


def _lockstep_trace(transport: str, message_id: bool) -> list[float]:
    cfg = ServerConfig(port=0, lockstep=True, transport=transport, message_id=message_id, watchdog_s=0.0)
    with Cls2SimServer(cfg) as srv:
        c = Cls2SimBackend(
            "127.0.0.1", srv.port, transport=transport, message_id=message_id,
            damping_ids=DEFAULT_DAMPING_IDS, timeout_s=0.5, pace=False,
        )  # fmt: skip
        c.reset()
        xs = []
        for k in range(300):
            m = c.exchange(Commands(force_offset_Nm=2.0 * math.sin(k / 40)))
            assert m.fresh
            xs.append(m.hinge_angle_rad)
        c.close()
        assert srv.counters["ok"] >= 600
    return xs


@pytest.mark.parametrize("message_id", [False, True])
def test_tcp_client_drives_lockstep_server_like_udp(message_id):
    # The reference is UDP with message ids (the default framing): over UDP without ids
    # the client marks replies it cannot prove as not fresh (client module doc), so that
    # leg is no reference; TCP is ordered and lossless, with or without ids.
    ref = _lockstep_trace("udp", True)
    xs = _lockstep_trace("tcp", message_id)
    # same bytes, same lock-step server: the same trajectory (noise seeds aside, within
    # 2 encoder counts of 2e-5 rad)
    assert max(abs(a - b) for a, b in zip(ref, xs, strict=True)) < 4e-5


def test_tcp_connect_refused_is_a_clear_error():
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    c = Cls2SimBackend("127.0.0.1", port, transport="tcp")
    with pytest.raises(Exception, match="cannot connect to CLS2Sim at tcp://127.0.0.1"):
        c.reset()
    with pytest.raises(ValueError, match="transport"):
        Cls2SimBackend("127.0.0.1", 15090, transport="serial")
