"""Latency of one full CLS2Sim exchange over loopback UDP against a separate-process server.

One exchange = force-offset write + force read (0x21) + position read (0x11), the
period's minimum; the server runs the real emulator in lock-step in its own process,
so the figure includes one emulator control period. The client is unpaced (a paced client
waits for its period slot, and the figure would be the period itself: 1 ms). With ``--benchmark-enable`` the
p50 must fit the 1 ms control period; p50/p99 are recorded in ``extra_info``.
Without it (the default addopts) the body still runs and checks the exchange works.
"""

from __future__ import annotations

import numpy as np
import pytest

from hardware.backend import Commands
from hardware.cls2sim import DEFAULT_DAMPING_IDS, Cls2SimBackend, ServerConfig, run_server_process

ROUNDS = 2000


@pytest.fixture(scope="module")
def server_port():
    proc = run_server_process(ServerConfig(port=0, lockstep=True, watchdog_s=0))
    yield proc.port
    proc.stop()


def test_udp_full_exchange_latency(benchmark, server_port):
    client = Cls2SimBackend(
        "127.0.0.1", server_port, damping_ids=DEFAULT_DAMPING_IDS, timeout_s=0.05, pace=False
    )
    client.reset()
    cmd = Commands(trim_rad=0.01, force_offset_Nm=0.5)
    try:
        m = benchmark.pedantic(
            client.exchange, args=(cmd, 0.1), iterations=1, rounds=ROUNDS, warmup_rounds=100
        )
        assert m.fresh and m.injected_torque_Nm == 0.1
        if benchmark.enabled:
            data = np.asarray(benchmark.stats.stats.data)
            p50, p99 = np.percentile(data, [50, 99])
            benchmark.extra_info.update(p50_ms=p50 * 1e3, p99_ms=p99 * 1e3)
            assert client.stats.lost == 0
            # the loop deadline: a median exchange must leave room in the 1 ms period
            assert p50 < client.control_period_s, f"p50 {p50 * 1e3:.3f} ms"
    finally:
        client.close()
