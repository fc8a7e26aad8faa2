"""Drive model (trim system) behaviours through the emulated CLS — paper, "CLS drive model".

Each test flies the host loop (drive model -> emulator -> gearing) and checks one behaviour
of the paper on the *measured* lever, with tolerances in encoder counts or percent.
"""

import math

import numpy as np
import pytest

from cls_env.drive_model import DriveModel, DriveParams
from cls_env.gearing import Gearing
from cls_env.host import ClsHost, HostSettings, estimate_gravity_table
from hardware.backend import Commands
from hardware.emulator import EmulatorBackend
from hardware.overrides import apply_overrides
from hardware.params import PROFILES, EmulatorConfig, default_gravity_table

COUNT = 10e-6
R = 0.5
GEAR = Gearing.from_geometry(R)


def make_host(
    profile="fly-by-wire", damping=0.1, friction=1.0, start_trim=0.0, seed=0, anti_gravity=True, gravity=None
):
    cfg = EmulatorConfig().with_profile(profile)
    emu = EmulatorBackend(cfg, np.random.default_rng(seed))
    prof = cfg.profile
    if gravity is None:
        gravity = default_gravity_table(prof.travel_mm)  # tests may use the truth; the env estimates
    drive = DriveParams(
        starting_trim_m=start_trim, half_travel_m=prof.half_travel_m, anti_gravity=anti_gravity
    )
    host = ClsHost(emu, GEAR, HostSettings(prof, damping, friction, drive=drive), *gravity)
    return host


def fly(host, n, ftr=False, ptr=False, up=False, down=False, hand=0.0):
    out = {
        "x": np.empty(n),
        "trim": np.empty(n),
        "t": np.empty(n),
        "coll": np.empty(n),
        "scale": np.empty(n),
        "bp": np.empty(n),
        "offset": np.empty(n),
        "ood": np.empty(n),
    }
    for k in range(n):
        h = hand(k) if callable(hand) else hand
        s = host.step(ftr, ptr, up, down, h)
        out["x"][k] = s["position_frp_m"]
        out["trim"][k] = s["trim_position_frp_m"]
        out["t"][k] = s["time_s"]
        out["coll"][k] = s["collective_position_m"]
        out["scale"][k] = s["scale_percent"]
        out["bp"][k] = s["move_back"]
        out["offset"][k] = s["force_offset_N"]
        out["ood"][k] = s["out_of_detent"]
    return out


def initialised_host(**kw):
    host = make_host(**kw)
    host.reset(seed=1, hinge_angle_rad=0.0)
    fly(host, 3000)
    return host


def test_no_button_spring_active_and_lever_held_at_anchor():
    host = initialised_host()
    r = fly(host, 2000)
    assert np.all(r["scale"] == 100.0) and np.all(r["bp"] == 1.0)
    assert np.abs(r["x"] - r["trim"]).max() <= 0.5e-3  # inside the detent


def test_ftr_release_sets_new_anchor_at_release_position():
    host = initialised_host()
    # FTR held, hand pushes the lever up 20 mm, let go of the button
    r = fly(host, 3000, ftr=True, hand=lambda k: 6.0 if k < 1500 else 0.0)
    assert np.all(r["scale"] == 0.0)
    # trim follows while held: each command takes the position measured before it
    np.testing.assert_allclose(r["trim"][1:], r["x"][:-1], atol=1e-12)
    x_release = r["x"][-1]
    assert x_release > 0.01
    r2 = fly(host, 3000)
    assert r2["trim"][0] == pytest.approx(x_release, abs=2 * COUNT)  # the release position
    assert np.all(r2["scale"] == 100.0)
    # the lever stays at the new anchor within the detent
    assert abs(r2["x"][-1] - x_release) <= 0.5e-3


def test_ptr_latches_and_unlatches():
    host = initialised_host()
    r = fly(host, 5, ptr=True)
    r = fly(host, 500, ptr=False)  # released button: the latch holds
    assert np.all(r["scale"] == 0.0)
    fly(host, 5, ptr=True)  # second push toggles it off
    r = fly(host, 100)
    assert np.all(r["scale"] == 100.0)


def test_trim_button_moves_lever_at_5_mm_per_s():
    host = initialised_host(start_trim=-0.02)
    r = fly(host, 6000, up=True)
    # the command moves 5 mm/s; the measured lever follows once steady (after 1 s)
    cmd_rate = np.polyfit(r["t"][1000:], r["trim"][1000:], 1)[0]
    lever_rate = np.polyfit(r["t"][2000:], r["x"][2000:], 1)[0]
    assert cmd_rate == pytest.approx(5e-3, rel=1e-6)
    assert lever_rate == pytest.approx(5e-3, rel=0.05)
    r = fly(host, 2000, down=True)
    assert np.polyfit(r["t"][1000:], r["x"][1000:], 1)[0] == pytest.approx(-5e-3, rel=0.05)


def test_opposing_hand_force_freezes_trim_out_of_detent():
    host = initialised_host()
    r = fly(host, 1000, up=True)  # the anchor has started to move
    # 10 N down: preload 8 N holds the lever < 2 mm behind until the spring ... the trim
    # runs ahead, the lever cannot follow, OoD after > 2 mm, the trim stops
    r = fly(host, 6000, up=True, hand=-10.0)
    frozen = r["trim"][-3000:]
    assert np.ptp(frozen) == 0.0
    assert r["ood"][-1] == 1.0
    assert frozen[0] - r["x"][-1] > 2e-3


@pytest.mark.parametrize("x0_mm", [-50.0, 0.0, 50.0])
@pytest.mark.parametrize("damping", [0.033, 0.1, 0.2, 0.3])
def test_initialisation_ramps_without_jump_and_settles(x0_mm, damping, record_property):
    host = make_host(damping=damping, start_trim=0.01)
    x0 = np.clip(x0_mm * 1e-3, -0.0499, 0.0499)
    sig = host.reset(seed=2, hinge_angle_rad=float(GEAR.hinge_from_position(x0)))
    r = fly(host, 20000)
    # BP = 0 for the first two samples; the trim command starts at the measured position
    assert r["bp"][0] == 0.0 and r["bp"][1] == 0.0 and r["bp"][2] == 1.0
    assert r["trim"][0] == pytest.approx(sig["position_frp_m"], abs=1e-12)
    assert r["trim"][1] == pytest.approx(r["x"][0], abs=1e-12)
    steps = np.diff(r["trim"][2:])
    moving = steps[np.abs(steps) > 0]
    assert np.allclose(np.abs(moving[:-1]), 0.1e-3, rtol=1e-9)  # 100 mm/s at 1 kHz
    err = r["x"] - 0.01
    overshoot = float(np.max(np.sign(0.01 - x0) * -err)) if x0 != 0.01 else 0.0
    settle = np.nonzero(np.abs(err) > 1e-3)[0]
    t_settle = r["t"][settle[-1]] if settle.size else 0.0
    record_property("overshoot_mm", round(overshoot * 1e3, 2))
    record_property("settling_1mm_s", round(t_settle, 2))
    assert np.abs(r["x"]).max() < 0.05  # never at an end stop
    if damping in (0.033, 0.1):
        assert abs(err[-1]) <= 1e-3 and t_settle < 19.0


def test_aircraft_receives_initial_trim_for_two_seconds():
    host = make_host(start_trim=0.01)
    host.reset(seed=3, hinge_angle_rad=float(GEAR.hinge_from_position(-0.03)))
    r = fly(host, 3000)
    assert np.all(r["coll"][r["t"] <= 2.0 - 1e-9] == 0.01)
    late = r["t"] > 2.0 + 1e-9
    np.testing.assert_array_equal(r["coll"][late], r["x"][np.nonzero(late)[0] - 1])


def test_estimated_gravity_table_matches_truth_within_0p2N():
    for name in PROFILES:
        cfg = EmulatorConfig().with_profile(name)
        emu = EmulatorBackend(cfg, np.random.default_rng(5))
        x, G, _ = estimate_gravity_table(emu, GEAR, cfg.profile.half_travel_m, seed=5)
        gx, gf = default_gravity_table(cfg.profile.travel_mm)
        xx = np.linspace(-cfg.profile.half_travel_m, cfg.profile.half_travel_m, 301)
        err = np.abs(np.interp(xx, x, G) - np.interp(xx, gx, gf)).max()
        assert err <= 0.2, f"{name}: {err:.3f} N"


def test_the_compiled_trim_ramp_gives_the_exchange_loops_gravity_table_to_the_bit():
    """The estimate runs its ramps in one compiled call on an emulator (exchange_trims) and
    through exchange period by period elsewhere (a CLS2Sim, or with a progress callback):
    the same table, the same raw samples and the backend left in the same state; with a
    reply latency (which only exchange applies) as well."""
    for overrides in ({}, {"faults.latency_ms": 5.0}):
        cfg = apply_overrides(EmulatorConfig(), overrides)
        fast, loop = EmulatorBackend(cfg), EmulatorBackend(cfg)
        calls = []
        ramp = fast.exchange_trims
        fast.exchange_trims = lambda *args: calls.append(1) or ramp(*args)
        a = estimate_gravity_table(fast, GEAR, cfg.profile.half_travel_m, seed=5)
        assert calls == [1]  # the compiled ramp ran
        b = estimate_gravity_table(loop, GEAR, cfg.profile.half_travel_m, seed=5, progress=lambda d, n: None)
        for p, q in zip(a[:2], b[:2], strict=True):
            np.testing.assert_array_equal(p, q)
        for key in a[2]:
            np.testing.assert_array_equal(a[2][key], b[2][key])
        assert fast.state() == loop.state()
        m = Commands(trim_rad=0.01)
        assert fast.exchange(m, 0.0) == loop.exchange(m, 0.0)  # the same noise stream onwards


def test_exchange_trims_refuses_trims_beyond_the_travel_and_changes_nothing():
    emu = EmulatorBackend(EmulatorConfig())
    emu.reset(seed=1)
    before = emu.state()
    for bad in (np.array([0.0, np.nan]), np.array([0.0, 10.0]), np.zeros((2, 2))):
        with pytest.raises(ValueError, match="trim_rad must be a 1-D array of finite hinge angles"):
            emu.exchange_trims(Commands(), bad)
    assert emu.state() == before


def _drift(anti_gravity):
    host = initialised_host(friction=0.3, start_trim=0.045, anti_gravity=anti_gravity)
    # true gravity at 45 mm: -3 ((45 - 15)/35)^2 = -2.2 N
    fly(host, 6000)  # let the initialisation settle (2 % settling ~5.5 s at setting 0.1)
    # the anti-gravity low-pass has run (settled) all along; FTR is pressed now
    x_press = host.signals["position_frp_m"]
    r = fly(host, 10000, ftr=True)
    return np.abs(r["x"] - x_press).max()


def test_anti_gravity_holds_released_lever():
    assert _drift(True) < 1e-3
    assert _drift(False) > 5e-3


def test_drive_model_rejects_non_finite_position():
    dm = DriveModel(DriveParams(), *default_gravity_table())
    with pytest.raises(ValueError, match="position_m"):
        dm.step(False, False, False, False, math.nan)
    with pytest.raises(ValueError, match="starting_trim_m"):
        DriveParams(starting_trim_m=0.2, half_travel_m=0.05)


@pytest.mark.parametrize(
    "field, value",
    [
        ("control_period_s", math.nan),
        ("init_rate_mm_per_s", -100.0),
        ("anti_gravity_rise_time_s", 0.0),
        ("trim_rate_mm_per_s", math.nan),
        ("out_of_detent_mm", -1.0),
        ("bp_zero_samples", -3),
    ],
)
def test_drive_params_reject_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        DriveParams(**{field: value})


def test_ptr_pushed_during_initialisation_is_ignored():
    host = make_host(start_trim=0.02)
    host.reset(seed=1, hinge_angle_rad=float(GEAR.hinge_from_position(-0.02)))
    r = fly(host, 5, ptr=True)  # pushed while the CLS initialises
    r = fly(host, 2000)
    s = host.signals
    assert s["ptr_active"] == 0.0 and s["spring_released"] == 0.0 and np.all(r["scale"] == 100.0)


def test_reset_at_an_off_centre_lever_without_rate_sensor_gives_a_sane_reference():
    """A backend without a rate sensor (the CLS2Sim client): the first velocity is a
    difference from the position at reset, not from 0 (which made thousands of newtons)."""
    from hardware.backend import Measurement

    class NoRate(EmulatorBackend):
        def _measurement(self):
            m = super()._measurement()
            return Measurement(m.time_s, m.hinge_angle_rad, m.hinge_torque_Nm)

    cfg = EmulatorConfig()
    prof = cfg.profile
    drive = DriveParams(starting_trim_m=0.03, half_travel_m=prof.half_travel_m)
    host = ClsHost(
        NoRate(cfg, np.random.default_rng(0)),
        GEAR,
        HostSettings(prof, drive=drive),
        *default_gravity_table(prof.travel_mm),
    )
    sig = host.reset(seed=1, hinge_angle_rad=float(GEAR.hinge_from_position(0.03)))
    assert abs(sig["reference_force_N"]) < 5.0 and sig["velocity_frp_mps"] == 0.0
    worst = 0.0
    for _ in range(400):
        s = host.step(False, False, False, False, 0.0)
        worst = max(
            worst, abs(s["force_frp_filtered_N"] - s["reference_force_N"]) - s["reference_force_band_N"]
        )
        assert abs(s["velocity_frp_mps"]) < 0.05
    assert worst < 2.0
