"""CLSCollectiveUDP-v0 against the CLS2Sim emulator server on loopback (issue 4).

Lock-step: the server advances one control period per position read, and the client reads
force before position, so on UDP the force of period k is the server's reading at the end
of period k - 1 (a documented convention of lock-step). The comparison with the in-process
env allows for it. Both emulators run noise-free so that only the protocol path differs;
the hand force reaches the server as injected force offset (on top of anti-gravity).

The one physical difference: in process the hand pushes on the lever, and the servo rejects
it as a disturbance, while injected through the offset it only enters the model follower
(whose input is the same either way). Each hand-force step therefore leaves a servo
transient of about 10 um per 2 N in process only. With a smooth pilot-like input (below)
the envs agree within 0.035 mm; with 2 N random steps every 10 ms they differ by up to
0.075 mm (measured), which is this effect, not the protocol. The same effect shows in raw
grip-force samples for 1-3 ms after each 10 ms hand-force step (up to 0.18 N measured,
p50 0.03 N): in process the step kicks the lever and the cell sees it minus the lever's
inertia, on UDP it is added to the reading. The grip force as the metrics use it (3 Hz
filter, cls_env.reference_force) agrees within 0.006 N; the 0.1 N bound applies to it.
"""

import math

import gymnasium as gym
import numpy as np
import pytest

import cls_env  # noqa: F401
from cls_env.env import _gravity_table_for
from hardware.cls2sim import DEFAULT_DAMPING_IDS
from hardware.cls2sim.server import Cls2SimServer, ServerConfig
from hardware.emulator import EmulatorBackend
from hardware.params import EmulatorConfig, SpringProfile

QUIET = EmulatorConfig(sensor_noise=False)


def quiet_factory(profile: SpringProfile, seed=None):
    return EmulatorBackend(EmulatorConfig(profile=profile, sensor_noise=False), np.random.default_rng(seed))


@pytest.fixture
def server():
    srv = Cls2SimServer(
        ServerConfig(port=0, lockstep=True, message_id=True, watchdog_s=0.0), backend_factory=quiet_factory
    )
    srv.start()
    yield srv
    srv.stop()


def _actions(n):
    out = []
    for k in range(n):
        f = 0.12 * math.sin(2 * math.pi * 0.3 * k / 100)  # 12 N at 0.3 Hz, FTR and a trim beep
        out.append(
            {
                "grip_force": np.array([f], np.float32),
                "ftr": int(500 < k < 600),
                "ptr": 0,
                "trim": 1 if 700 < k < 800 else 0,
            }
        )
    return out


def _fly(env, actions, seed):
    env.reset(seed=seed, options={"lever_position_m": 0.0})
    for a in actions:
        env.step(a)
    return env.unwrapped.recorded_arrays()


def test_udp_env_reproduces_in_process_env(server):
    table = _gravity_table_for(EmulatorConfig())
    opts = {
        "host": "127.0.0.1",
        "port": server.port,
        "message_id": True,
        "damping_ids": DEFAULT_DAMPING_IDS,
        "timeout_s": 1.0,
        "link_loss_s": 5.0,
        "pace": False,  # lock-step: the client drives the server's time
    }
    udp = gym.make(
        "CLSCollectiveUDP-v0", backend_options=opts, gravity_table=table, record=True, gust_intensity=0.0
    )
    ref = gym.make(
        "CLSCollective-v0", emulator_config=QUIET, gravity_table=table, record=True, gust_intensity=0.0
    )
    acts = _actions(1000)  # 10 s
    a = _fly(udp, acts, seed=7)
    b = _fly(ref, acts, seed=7)
    udp.close()
    assert np.all(a["measurement_fresh"] == 1.0)
    dx = np.abs(a["position_frp_m"] - b["position_frp_m"])
    assert dx.max() <= 0.05e-3, f"position differs by {dx.max() * 1e3:.4f} mm"
    # grip force: hinge force + injected hand force; on UDP one period older (lock-step)
    grip_udp = a["force_frp_N"][1:]
    grip_ref = b["force_frp_N"][:-1] + (b["grip_force_applied_N"][1:] - b["grip_force_applied_N"][:-1])
    df = np.abs(grip_udp - grip_ref)
    assert np.median(df) <= 0.05 and df.max() <= 0.25, f"raw grip force differs by {df.max():.3f} N"
    dff = np.abs(a["force_frp_filtered_N"] - b["force_frp_filtered_N"])
    assert dff.max() <= 0.1, f"filtered grip force differs by {dff.max():.3f} N"


@pytest.mark.slow
def test_udp_env_estimates_its_gravity_table_when_none_is_given(server):
    """Without a gravity_table the UDP env runs the Figure 8 trim ramps over the link at
    construction (lock-step, unpaced here); the table matches the emulator's truth."""
    from hardware.params import default_gravity_table

    opts = {
        "host": "127.0.0.1",
        "port": server.port,
        "message_id": True,
        "damping_ids": DEFAULT_DAMPING_IDS,
        "timeout_s": 1.0,
        "link_loss_s": 5.0,
        "pace": False,
    }
    env = gym.make("CLSCollectiveUDP-v0", backend_options=opts, gust_intensity=0.0)
    x, G = env.unwrapped.gravity_table
    gx, gf = default_gravity_table(100.0)
    xx = np.linspace(-0.05, 0.05, 101)
    assert np.abs(np.interp(xx, x, G) - np.interp(xx, gx, gf)).max() <= 0.2
    env.reset(seed=0)
    *_, info = env.step({"grip_force": np.array([0.05], np.float32), "ftr": 0, "ptr": 0, "trim": 0})
    assert info["measurement_fresh"] == 1.0
    env.close()


def test_udp_env_counts_every_stale_period_through_a_hostile_link():
    """Through a loopback proxy with 10 % duplication, 10 % reordering, 5 % drops and 1 ms
    jitter: every period of every step that had no fresh measurement is in the step's info
    (summed over its 10 periods, not the last one only), the injected pilot force passes
    the host's force envelope, and the link is never declared lost."""
    from hardware.cls2sim.testing import FaultProxy, ProxyFaults

    srv = Cls2SimServer(
        ServerConfig(port=0, lockstep=True, message_id=True, watchdog_s=0.0), backend_factory=quiet_factory
    ).start()
    proxy = FaultProxy(
        srv.port, ProxyFaults(drop=0.05, duplicate=0.10, reorder=0.10, jitter_s=0.001), seed=3, max_seconds=60
    ).start()
    try:
        opts = {
            "host": "127.0.0.1",
            "port": proxy.port,
            "message_id": True,
            "timeout_s": 0.003,
            "pace": False,
        }
        env = gym.make(
            "CLSCollectiveUDP-v0", backend_options=opts, gravity_table=_gravity_table_for(EmulatorConfig()),
            record=True, gust_intensity=0.0,
        )  # fmt: skip
        u = env.unwrapped
        for attempt in range(40):  # the start-up handshake goes through the faults too
            try:
                env.reset(seed=0, options={"lever_position_m": 0.0})
                break
            except Exception:
                if attempt == 39:
                    raise
        before = u.backend.stats.stale_periods
        stale = lost = 0
        actions = _actions(300)
        for a in actions:
            _, _, _, _, info = env.step(a)
            stale += info["stale_periods"]
            lost += info["lost_periods"]
            assert info["grip_force_applied_N"] <= 40.0  # the default envelope's force limit
        assert stale == u.backend.stats.stale_periods - before
        assert stale > 30  # the faults did make stale periods (about 10 % of 3000)
        assert lost <= stale
        rec = u.recorded_arrays()
        assert int(np.sum(rec["measurement_fresh"] < 0.5)) == stale
        env.close()
    finally:
        proxy.stop()
        srv.stop()


def test_a_host_pause_trips_the_watchdog_which_info_reports_and_the_env_flies_on():
    """An agent that trains between steps for longer than the server's watchdog: the trip
    is by design; the next step reports it in info, the client re-asserts its settings and
    the episode goes on with fresh measurements."""
    import time

    srv = Cls2SimServer(
        ServerConfig(port=0, lockstep=True, message_id=True, watchdog_s=0.5), backend_factory=quiet_factory
    ).start()
    try:
        opts = {"host": "127.0.0.1", "port": srv.port, "timeout_s": 0.5, "pace": False}
        env = gym.make(
            "CLSCollectiveUDP-v0", backend_options=opts, gravity_table=_gravity_table_for(EmulatorConfig()),
            gust_intensity=0.0,
        )  # fmt: skip
        env.reset(seed=0, options={"lever_position_m": 0.0})
        a = {"grip_force": np.array([0.05], np.float32), "ftr": 0, "ptr": 0, "trim": 0}
        for _ in range(20):
            _, _, _, _, info = env.step(a)
        assert info["link_alarms"] == 0
        time.sleep(0.7)  # the host is away longer than the 0.5 s watchdog
        alarms, messages = 0, []
        for _ in range(30):
            _, _, _, _, info = env.step(a)
            alarms += info["link_alarms"]
            if info["link_alarms"]:
                messages.append(info["link_alarm"])
        assert alarms > 0 and any(messages), messages
        assert info["stale_periods"] == 0 and info["measurement_fresh"] == 1.0  # flying on
        assert srv.owner is not None  # the client took the axis back
        env.close()
    finally:
        srv.stop()
