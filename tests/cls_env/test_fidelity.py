"""Verdicts on synthetic recordings: the spec's feel reproduced exactly passes, each kind of
wrong feel fails, samples that carry no information do not dilute the mean, vibration and
the identified reference (cls_env.fidelity)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cls_env.feel_spec import FeelSpec
from cls_env.fidelity import (
    evaluate_run,
    feel_lowpass,
    finite_or_none,
    force_comparison,
    force_error,
    identified_feel,
    vibration,
    workload,
)
from cls_env.tasks import make_task

DT = 1e-3
SPEC = FeelSpec.nominal("fly-by-wire")
SETTING = 0.1
FLAT = (np.array([-0.06, 0.06]), np.zeros(2))  # no weight anywhere
IDENTIFIED = Path(__file__).parent.parent / "fixtures" / "identified_fly-by-wire_seed0.json"


def _base(n: int) -> dict[str, np.ndarray]:
    z = np.zeros(n)
    return {
        "time_s": (np.arange(n) + 1) * DT,
        "position_frp_m": z.copy(),
        "velocity_measured_frp_mps": z.copy(),
        "trim_position_frp_m": z.copy(),
        "force_offset_N": z.copy(),
        "scale_percent": np.full(n, 100.0),
        "move_back": np.ones(n),
        "spring_released": z.copy(),
        "initialised": np.ones(n),
        "measurement_fresh": np.ones(n),
        "grip_force_applied_N": z.copy(),
        "force_frp_N": z.copy(),
        "accelerometer_frp_mps2": z.copy(),
        "velocity_frp_mps": z.copy(),
        "ftr_active": z.copy(),
        "trim_frozen": z.copy(),
        "aircraft_height_m": np.full(n, 3.048),
    }


def _sweep(
    n: int = 30_000, amp_m: float = 0.02, hz: float = 0.25, spec: FeelSpec = SPEC, weight_N=0.0, **over
):
    """The lever swept sinusoidally about the anchor with the grip force the ``spec`` requires
    (computed from the exact velocity and acceleration), weight ``weight_N`` felt."""
    rec = _base(n)
    t = rec["time_s"]
    w = 2 * math.pi * hz
    x = amp_m * np.sin(w * t)
    v = amp_m * w * np.cos(w * t)
    a = -amp_m * w * w * np.sin(w * t)
    f = (
        spec.spring_N(x)
        + spec.damping_Ns_per_m(SETTING) * v
        + spec.friction_N * np.sign(v)
        + spec.mass_kg * a
    )
    rec.update(
        position_frp_m=x, velocity_measured_frp_mps=v, grip_force_applied_N=f - weight_N, velocity_frp_mps=v
    )
    rec["accelerometer_frp_mps2"] = a
    rec.update(over)
    return rec


def _stroke(n_move: int, n_rest: int, x_rest_m: float, amp_m: float, hz: float = 0.5):
    """A smooth stroke ``x_rest + amp (1 - cos wt)`` for ``n_move`` samples (a whole number of
    periods, so it ends at rest where it began) with the spec's grip force, then at rest."""
    lead = 1000  # 1 s at rest first: the filters start in a true steady state
    rec = _base(lead + n_move + n_rest)
    t = rec["time_s"] - rec["time_s"][lead]
    w = 2 * math.pi * hz
    k = np.arange(t.size)
    m = (k >= lead) & (k < lead + n_move)
    x = np.where(m, x_rest_m + amp_m * (1 - np.cos(w * t)), x_rest_m)
    v = np.where(m, amp_m * w * np.sin(w * t), 0.0)
    a = np.where(m, amp_m * w * w * np.cos(w * t), 0.0)
    f = (
        SPEC.spring_N(x)
        + SPEC.damping_Ns_per_m(SETTING) * v
        + SPEC.friction_N * np.sign(v)
        + SPEC.mass_kg * a
    )
    rec.update(position_frp_m=x, velocity_measured_frp_mps=v, velocity_frp_mps=v, grip_force_applied_N=f)
    return rec


def _fe(rec, spec=SPEC, table=FLAT, **kw):
    return force_error(rec, spec, damping_setting=SETTING, gravity_table=table, **kw)


def test_lowpass_has_unit_dc_gain_and_its_derivative_is_exact():
    t = np.arange(5000) * DT
    y, dy = feel_lowpass(np.full(5000, 3.0), DT)
    np.testing.assert_allclose(y, 3.0, atol=1e-12)  # starts in steady state
    np.testing.assert_allclose(dy, 0.0, atol=1e-9)
    y, dy = feel_lowpass(2.0 * t, DT)
    # the derivative of a (held, staircase) ramp is its slope, to O(dt) of the hold
    assert dy[-1] == pytest.approx(2.0, rel=1e-4)
    with pytest.raises(ValueError, match="corner_hz"):
        feel_lowpass(t, DT, corner_hz=400.0)


def test_the_spec_feel_rendered_exactly_passes_with_a_tiny_error():
    fe = _fe(_sweep())
    assert fe.status == "pass"
    assert fe.mean_N < 0.02 and fe.max_N < 0.05, fe
    assert fe.reference == "spec" and fe.force_source == "grip"
    assert fe.breakout_time_s < 2.0  # the preload is reached in the first quarter period
    assert fe.engaged_s > 25.0


@pytest.mark.parametrize(
    ("fault", "unit"),
    [
        ("mass -30 %", SPEC.replace(mass_kg=70.0)),
        ("damping x2", SPEC.replace(damping_Ns_per_mm_at_setting_1=2 * SPEC.damping_Ns_per_mm_at_setting_1)),
        ("friction +1 N", SPEC.replace(friction_N=2.0)),
        ("preload -40 %", SPEC.replace(preload_N=4.8)),
        ("gradient +60 %", SPEC.replace(gradient_N_per_mm=0.272)),
    ],
)
def test_a_unit_with_another_feel_fails(fault, unit):
    # the unit renders `unit`'s feel; the verdict compares with the spec
    fe = _fe(_sweep(amp_m=0.04, hz=0.4, spec=unit))
    assert fe.status == "fail", (fault, fe)
    assert fe.mean_N > SPEC.force_error_mean_limit_N or fe.max_N > SPEC.force_error_max_limit_N


def test_gravity_is_part_of_the_feel():
    # the lever weighs 3 N down everywhere (W = -3 N): with the spring engaged the pilot must
    # hold it, so a grip force without the weight is 3 N off the spec's drive-model feel
    heavy = (FLAT[0], np.full(2, -3.0))
    light = _fe(_sweep(), table=heavy)  # grip force as if weightless
    assert light.status == "fail" and light.mean_N == pytest.approx(3.0, abs=0.05)
    held = _fe(_sweep(weight_N=-3.0), table=heavy)  # the weight held: F = feel - W
    assert held.status == "pass", held
    # a spec that wants no weight felt judges the held lever 3 N off instead
    none = _fe(_sweep(weight_N=-3.0), spec=SPEC.replace(weight="none"), table=heavy)
    assert none.status == "fail"


def test_released_spring_expects_the_anti_gravity_offset():
    # FTR held: no spring, the host commands an offset of -W; the pilot feels no weight
    heavy = (FLAT[0], np.full(2, -3.0))
    rec = _sweep(spec=SPEC.replace(preload_N=0.0, gradient_N_per_mm=0.0))
    n = rec["time_s"].size
    rec.update(spring_released=np.ones(n), scale_percent=np.zeros(n), force_offset_N=np.full(n, 3.0))
    assert _fe(rec, table=heavy).status == "pass"
    # the CLS did not apply the commanded offset: the pilot has to hold the lever's 3 N
    rec["grip_force_applied_N"] = rec["grip_force_applied_N"] + 3.0
    assert _fe(rec, table=heavy).status == "fail"


def test_an_error_inside_the_detent_counts_and_rest_samples_do_not_dilute_the_mean():
    # the case: 6 s of motion at a constant 1.9 N error, then 24 s resting in the
    # detent with a 6 N error. The old band metric (the whole preload as a band, in-band
    # samples in the mean's denominator) called this a pass, mean 0.38 N.
    n1, n2 = 6000, 24_000
    rec = _stroke(n1, n2, 0.2e-3, 0.01)
    f = rec["grip_force_applied_N"]
    f[1000 : 1000 + n1] += 1.9
    f[1000 + n1 :] += 6.0  # 3.2 N of detent spring (16 N/mm x 0.2 mm) + 6 N
    fe = _fe(rec)
    assert fe.status == "fail"
    assert fe.mean_N == pytest.approx(1.9, abs=0.1)  # the mean is over the motion only
    # 6 N less the static-friction band of 1 N, plus the 4 % overshoot of the 3 Hz Butterworth on
    # the 1.9 -> 6 N step
    assert fe.max_N == pytest.approx(5.0, abs=0.25)
    assert fe.mean_s < 6.5


def test_a_lever_at_rest_inside_the_friction_band_is_not_an_error():
    rec = _stroke(6000, 14_000, 10e-3, 0.01)
    rec["grip_force_applied_N"][7000:] += 0.8  # static friction holds 0.8 N
    fe = _fe(rec)
    assert fe.status == "pass", fe
    assert fe.max_N < 0.1


def test_no_breakout_is_insufficient_and_its_json_has_no_nan():
    fe = _fe(_base(20_000))
    assert fe.status == "insufficient" and math.isnan(fe.mean_N)
    s = json.dumps(fe.as_json(), allow_nan=False)  # raises on NaN
    assert json.loads(s)["force_error_mean_N"] is None
    assert finite_or_none({"a": [math.nan, 1.0, np.float64(np.inf)]}) == {"a": [None, 1.0, None]}


def test_too_little_time_beyond_the_detent_is_insufficient():
    rec = _sweep(20_000, amp_m=0.505e-3, hz=0.5)  # sweeps only just past the 0.5 mm detent
    fe = _fe(rec)
    assert fe.engaged_s < fe.required_engaged_s
    assert fe.status == "insufficient"


def test_stale_measurements_are_not_judged():
    rec = _sweep()
    rec["measurement_fresh"][10_000:11_000] = 0.0
    rec["grip_force_applied_N"][10_000:11_000] += 50.0  # whatever a stale period shows
    # the filter still carries the jump for ~0.3 s after, so judge the force error without it:
    fe = _fe(rec)
    assert fe.judged_s < _fe(_sweep()).judged_s - 0.9


def test_load_cell_source_takes_the_hinge_reading_less_the_estimated_weight():
    heavy = (FLAT[0], np.full(2, -3.0))
    rec = _sweep(weight_N=-3.0)
    # a human on hardware: no grip sensor; the hinge reads hand + gravity
    rec["force_frp_N"] = rec["grip_force_applied_N"] + (-3.0)
    rec["grip_force_applied_N"] = np.zeros_like(rec["force_frp_N"])
    fe = _fe(rec, table=heavy, force_source="load_cell")
    assert fe.status == "pass" and fe.force_source == "load_cell"
    with pytest.raises(ValueError, match="force_source"):
        _fe(rec, force_source="hand")


def test_vibration_check_fails_a_buzzing_loader_and_passes_sensor_noise():
    rng = np.random.default_rng(0)
    rec = _sweep()
    t = rec["time_s"]
    rec["accelerometer_frp_mps2"] = rec["accelerometer_frp_mps2"] + 0.05 + 0.02 * rng.standard_normal(t.size)
    quiet = vibration(rec, SPEC)
    # white noise of 0.02 m/s^2 rms at 1 kHz has 0.02 sqrt(45/500) = 0.006 in the 5-50 Hz band;
    # the friction's steps at each reversal (1 N / 100 kg, not an acceleration) add a little
    assert quiet.status == "pass" and 0.005 < quiet.rms_mps2 < 0.012
    rec["accelerometer_frp_mps2"] = rec["accelerometer_frp_mps2"] + 0.15 * np.sin(2 * math.pi * 15 * t)
    buzz = vibration(rec, SPEC)
    assert buzz.status == "fail"
    assert buzz.rms_mps2 == pytest.approx(0.15 / math.sqrt(2), rel=0.05)
    assert buzz.rms_N == pytest.approx(buzz.rms_mps2 * SPEC.mass_kg)
    # a 1 Hz motion (the feel's own band) is not vibration
    rec["accelerometer_frp_mps2"] = 0.3 * np.sin(2 * math.pi * 1.0 * t)
    assert vibration(rec, SPEC).status == "pass"
    rec["accelerometer_frp_mps2"] = np.full(t.size, math.nan)  # CLS2Sim has no accelerometer
    assert vibration(rec, SPEC).status == "unavailable"


def test_identified_reference_exact_interpolated_and_refused():
    ident = json.loads(IDENTIFIED.read_text())
    feel, table, note = identified_feel(ident, SPEC, 0.1, 10.0)
    row = next(r for r in ident["rows"] if r["damping_setting"] == 0.1)
    assert feel.damping_Ns_per_m(0.1) == pytest.approx(row["c_ls_Ns_per_mm"] * 1e3)
    assert feel.friction_N == pytest.approx(ident["friction"]["friction_ls_N"])
    assert "identified at setting 0.1" in note
    assert feel.preload_N == SPEC.preload_N and feel.force_error_max_limit_N == SPEC.force_error_max_limit_N
    assert table[0].size == len(ident["gravity"]["position_m"])
    feel2, _, note2 = identified_feel(ident, SPEC, 0.15, 20.0)  # between 0.1 and 0.2: the damping map
    assert "interpolated" in note2
    assert feel2.damping_Ns_per_m(0.15) == pytest.approx(0.01464e3 / 0.15, rel=0.02)
    assert feel2.friction_N == pytest.approx(2 * feel.friction_N)  # twice the friction setting
    with pytest.raises(ValueError, match=r"outside the identified settings"):
        identified_feel(ident, SPEC, 0.5, 10.0)
    # the truth columns of an emulator's identification are never read
    for r in ident["rows"]:
        for k in list(r):
            if "_true" in k:
                r[k] = 1e9
    assert identified_feel(ident, SPEC, 0.1, 10.0)[0] == feel
    with pytest.raises(ValueError, match="no 'rows'"):
        identified_feel({"gravity": {}}, SPEC, 0.1, 10.0)


def test_measurement_lag_is_found_from_the_load_cell_and_the_grip_force_aligned():
    from cls_env.fidelity import measurement_lag

    rec = _sweep()
    rng = np.random.default_rng(1)
    # a hand with some tremor, as the load cell reads it (the same force, same clock)
    rec["grip_force_applied_N"] = rec["grip_force_applied_N"] + 0.3 * rng.standard_normal(30_000)
    rec["force_frp_N"] = rec["grip_force_applied_N"].copy()
    assert measurement_lag(rec) == 0.0
    late = {k: v.copy() for k, v in rec.items()}
    for k in ("position_frp_m", "velocity_measured_frp_mps", "force_frp_N", "accelerometer_frp_mps2"):
        late[k] = np.r_[np.full(80, late[k][0]), late[k][:-80]]  # replies 80 ms late
    assert measurement_lag(late) == pytest.approx(0.080)
    assert _fe(late).status == "pass"  # aligned: the feel is right
    assert _fe(late, lag_s=0.0).status == "fail"  # sample by sample the skew reads as a feel error
    # a wrong mass is not absorbed by the alignment (the lag uses no feel model)
    heavy = _sweep(spec=SPEC.replace(mass_kg=70.0))
    heavy["force_frp_N"] = heavy["grip_force_applied_N"].copy()
    assert measurement_lag(heavy) == 0.0 and _fe(heavy).status == "fail"


def test_force_comparison_rejects_bad_inputs():
    rec = _sweep(5000)
    with pytest.raises(ValueError, match="FeelSpec"):
        force_comparison(rec, {"mass_kg": 100}, damping_setting=0.1, gravity_table=FLAT)
    with pytest.raises(ValueError, match="gravity_table"):
        force_comparison(rec, SPEC, damping_setting=0.1, gravity_table=([0.0], [1.0]))
    del rec["velocity_measured_frp_mps"]
    with pytest.raises(ValueError, match="velocity_measured_frp_mps"):
        force_comparison(rec, SPEC, damping_setting=0.1, gravity_table=FLAT)


def test_workload_counts_trim_beeps_and_ftr_presses():
    n = 10_000
    rec = _base(n)
    trim = rec["trim_position_frp_m"]
    trim[2000:3000] = np.linspace(0, 5e-3, 1000)  # one beep up
    trim[3000:] = 5e-3
    trim[6000:6500] = 5e-3 - np.linspace(0, 2.5e-3, 500)  # one beep down
    trim[6500:] = 2.5e-3
    ftr = rec["ftr_active"]
    ftr[4000:4500] = 1.0
    ftr[8000:8200] = 1.0
    rec["spring_released"] = ftr.copy()
    rec["grip_force_applied_N"] = np.where(np.arange(n) % 2000 < 1000, 5.0, -5.0)
    wl = workload(rec)
    assert wl.trim_beep_uses == 2
    assert wl.ftr_uses == 2
    assert wl.grip_force_rms_N == pytest.approx(5.0)
    # 9 sign changes of 10 N in 1 s at 100 Hz -> rate samples of 1000 N/s, 9 of 1000
    assert wl.grip_force_rate_rms_N_per_s == pytest.approx(1000.0 * math.sqrt(9 / 999), rel=1e-6)


def test_evaluate_run_gives_every_verdict_and_the_task_score():
    task = make_task("hover", hold_s=10.0)
    n = 16_000
    rec = _sweep(n)
    h = np.full(n, task.height_m)
    h[10_000:11_000] += 1.0  # 1 s at 1 m = 3.3 ft off: outside desired (2 ft), inside adequate (4 ft)
    rec["aircraft_height_m"] = h
    m = evaluate_run(
        rec, task, spec=SPEC, damping_setting=SETTING, gravity_table=FLAT,
        identified=json.loads(IDENTIFIED.read_text()), friction_setting=10.0,
    )  # fmt: skip
    assert m.performance == "adequate"
    assert m.workload.time_outside_desired_s == pytest.approx(1.0, abs=0.02)
    assert m.force_error.status == "pass" and m.vibration.status == "pass"
    assert m.rendering is not None and m.rendering.reference == "identified"
    j = m.as_json()
    json.dumps(j, allow_nan=False)
    assert j["reference"] == "spec" and j["rendering_fidelity"]["reference"] == "identified"
    assert {"vibration_rms_mps2", "vibration_rms_N", "vibration_status", "force_source"} <= set(j)
    row = m.as_row()
    assert row["performance"] == "adequate" and row["complete"] and row["vibration_status"] == "pass"
    with pytest.raises(ValueError, match="friction_setting"):
        evaluate_run(rec, spec=SPEC, damping_setting=SETTING, gravity_table=FLAT, identified={"rows": []})
