"""Qualification against the feel spec: the healthy emulated unit passes, and a unit with a
fault fails -- and the test says which check caught the fault, with its figure against its
limit (measured 2026-12-16 on the emulator with seed 0; the figures below are those).

The reference of every check is the spec (``FeelSpec.nominal`` of the selected profile), the
faults go into the unit (``cls_overrides``, the ``--cls-set`` of the command line) after the
profile is selected, and the host around the unit knows only the spec and the documented
calibration: a unit that is its own reference (the old behaviour) passes with the same fault.

Damping: ``cls-env qualify`` runs at setting 0.1 by default; the inner-loop mistuning is only
caught over the paper's damping range (its first overshoot at setting 0.033), so that case runs
there. ``faults.force_gain=1.15`` (the load cell reads 15 % high) is NOT caught by qualify: its
breakout error (1.06 N) is inside the Part 60 band (±0.5 lb = 2.22 N or 25 %); qualify
catches a gain of about 1.36 and more (``test_load_cell_gain_...``).
"""

from __future__ import annotations

import math

import pytest

from cls_env.feel_spec import FeelSpec
from cls_env.period import HC
from cls_env.qualification import QualificationOptions, QualificationRig, qualify_emulator
from hardware.overrides import apply_overrides
from hardware.params import EmulatorConfig, FeelParams, SpringProfile

DAMPING_RANGE = (0.033, 0.1, 0.2, 0.3)
BASE_DAMPING = EmulatorConfig().feel.damping_base_Ns_per_mm

# (id, overrides, damping settings (None: qualify's default 0.1), the check that catches the
# fault, and its measured / reference / tolerance as measured; the tests run with seed 0)
FAULTS = [
    ("mass-30%", {"feel.reference_mass_kg": 70.0}, None,
     "control_dynamics.d0.1.+12.5mm.first_zero_crossing", 0.508, 0.583, 0.0583),
    ("damping-x2", {"feel.damping_base_Ns_per_mm": 2 * BASE_DAMPING}, None,
     "control_dynamics.d0.1.+25.0mm.overshoot_1", 13.32, 34.58, 3.458),
    ("damping-x0.5", {"feel.damping_base_Ns_per_mm": 0.5 * BASE_DAMPING}, None,
     "control_dynamics.d0.1.+25.0mm.overshoot_1", 57.81, 34.82, 3.482),
    ("preload-40%", {"profile.preload_N": 4.8}, None,
     "static_sweep.breakout_push", -5.176, -8.377, 2.224),
    ("gradient+60%", {"profile.gradient_N_per_mm": 0.272}, None,
     "static_sweep.force_vs_position_down", 22.03, 15.10, 4.448),
    ("detent-x3", {"profile.detent_half_width_mm": 1.5}, None,
     "static_sweep.breakout_pull", 5.372, 8.377, 2.224),
    ("backlash-3mm", {"lever.backlash_mm": 3.0}, None,
     "freeplay", 3.000, 0.0007, 2.540),
    ("inner-loop-gain-0.1", {"inner_loop.gain_scale": 0.1}, DAMPING_RANGE,
     "control_dynamics.d0.033.+12.5mm.overshoot_1", 12.68, 10.95, 1.095),
]  # fmt: skip


def _check(report, name):
    d = {c.name: c for c in report.checks}
    assert name in d, f"no check {name!r}; have e.g. {sorted(d)[:8]}"
    return d[name]


def _assert_caught(report, name, measured, reference, tolerance, rel=0.04):
    """``name`` failed, with the figures stated (to ``rel``, the reference to the larger of
    ``rel`` and 0.005 in its unit)."""
    assert not report.passed
    c = _check(report, name)
    assert not c.passed, (c.measured, c.reference, c.tolerance)
    assert c.measured == pytest.approx(measured, rel=rel, abs=0.005)
    assert c.reference == pytest.approx(reference, rel=rel, abs=0.005)
    assert c.tolerance == pytest.approx(tolerance, rel=rel)
    assert abs(c.measured - c.reference) > c.tolerance  # out of its band: measured vs limit
    return c


def test_healthy_unit_passes_against_the_nominal_spec():
    rep = qualify_emulator(seed=3)
    assert rep.passed, [(c.name, c.measured, c.reference, c.tolerance) for c in rep.failing]
    # the smallest margin is the uncompensated lever weight in the static sweep (a third of
    # the band left), not a dynamics check
    assert rep.worst.name.startswith("static_sweep.force_vs_position")
    assert rep.worst_margin_fraction == pytest.approx(0.33, abs=0.05)
    assert rep.header["spec"]["file"] == "nominal"
    assert rep.header["unit"]["overrides"] == "none"


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10))
def test_healthy_unit_passes_for_every_seed_over_the_damping_range(seed):
    rep = qualify_emulator(seed=seed, options=QualificationOptions(damping_settings=DAMPING_RANGE))
    assert rep.passed, [(c.name, c.measured, c.reference, c.tolerance) for c in rep.failing]
    assert rep.worst_margin_fraction > 0.25


@pytest.mark.parametrize(
    ("overrides", "damping", "name", "measured", "reference", "tolerance"),
    [f[1:] for f in FAULTS],
    ids=[f[0] for f in FAULTS],
)
def test_unit_fault_fails_the_check_that_sees_it(overrides, damping, name, measured, reference, tolerance):
    opt = QualificationOptions(damping_settings=damping) if damping else None
    rep = qualify_emulator(cls_overrides=overrides, options=opt)
    _assert_caught(rep, name, measured, reference, tolerance)
    # the spec is untouched by the overrides; the header names them
    assert rep.header["spec"]["fields"] == FeelSpec.nominal("fly-by-wire").to_dict()
    for path in overrides:
        assert path in rep.header["unit"]["overrides"]


def test_backlash_also_shows_as_a_lost_breakout_and_in_the_dynamics():
    rep = qualify_emulator(cls_overrides={"lever.backlash_mm": 3.0})
    assert {c.test for c in rep.failing} == {"static_sweep", "control_dynamics", "freeplay"}
    b = _check(rep, "static_sweep.breakout_pull")
    assert not b.passed and b.measured < 1.0  # the lever leaves the detent through the gap


def test_reply_latency_fails_the_transport_delay():
    """faults.latency_ms = 120: the measured position reaches the host 120 ms late, so the
    aircraft model's input lags the lever by that much (limit 100 ms, Levels C/D). Needs the
    emulator's reply latency (hardware.emulator, ``supports_fused``): the rig then runs the
    host loop instead of the fused kernel."""
    rep = qualify_emulator(
        cls_overrides={"faults.latency_ms": 120}, options=QualificationOptions(tests=("transport_delay",))
    )
    _assert_caught(rep, "transport_delay", 121.1, 0.0, 100.0)
    # Level B allows 150 ms: the same unit passes there
    from cls_env.qualification import Part60Tolerances

    rep_b = qualify_emulator(
        cls_overrides={"faults.latency_ms": 120},
        options=QualificationOptions(tests=("transport_delay",)),
        tolerances=Part60Tolerances.for_level("B"),
    )
    assert rep_b.passed


def test_load_cell_gain_is_measured_but_15_percent_is_inside_the_part60_band():
    """faults.force_gain = 1.15: the breakout the grip feels drops by 1/1.15 (8.38 -> 7.31 N),
    inside ±2.22 N: not caught by qualify (the flight tests check it). A gain of 1.5 is
    caught by the same check (5.66 N)."""
    rep = qualify_emulator(cls_overrides={"faults.force_gain": 1.15})
    assert rep.passed
    c = _check(rep, "static_sweep.breakout_pull")
    assert c.measured == pytest.approx(8.377 / 1.15, rel=0.02)  # the fault is seen ...
    assert c.passed and c.margin == pytest.approx(1.16, abs=0.1)  # ... and is within the band
    big = qualify_emulator(
        cls_overrides={"faults.force_gain": 1.5}, options=QualificationOptions(tests=("static_sweep",))
    )
    _assert_caught(big, "static_sweep.breakout_pull", 5.656, 8.377, 2.224)


def test_a_unit_that_is_its_own_reference_hides_its_fault():
    """Why the spec: with the unit's own (faulty) spring as the reference, a 40 % low preload
    passes the breakout check; against the nominal spec it fails."""
    faulty = apply_overrides(EmulatorConfig(), {"profile.preload_N": 4.8})
    own = FeelSpec.nominal(SpringProfile("own", 4.8, 0.17, 100.0))
    opt = QualificationOptions(tests=("static_sweep",))
    assert qualify_emulator(faulty, spec=own, options=opt).passed
    assert not qualify_emulator(
        EmulatorConfig(), cls_overrides={"profile.preload_N": 4.8}, options=opt
    ).passed
    # a unit config built with the fault in it is judged by its profile's *name* too
    assert not qualify_emulator(faulty, options=opt).passed


def test_a_spec_from_a_file_is_the_reference(tmp_path):
    """A spec asking for 70 kg fails the healthy (100 kg) unit, and the header says where the
    spec came from."""
    path = FeelSpec.nominal("fly-by-wire", mass_kg=70.0).save(tmp_path / "light.json")
    spec = FeelSpec.load(path)
    rep = qualify_emulator(
        spec=spec, spec_file=str(path), options=QualificationOptions(tests=("control_dynamics",))
    )
    c = _check(rep, "control_dynamics.d0.1.+12.5mm.first_zero_crossing")
    assert not c.passed and c.measured > c.reference + c.tolerance  # the unit is slower than asked
    assert rep.header["spec"]["file"] == str(path)
    assert "mass 70 kg" in rep.header["spec"]["description"]


def test_host_settings_come_from_the_spec_and_the_documented_calibration():
    """A unit whose friction calibration and reference mass are off: the host still believes
    0.1 N per friction unit (FeelParams()) and the spec's mass, and commands accordingly."""
    cfg = apply_overrides(EmulatorConfig(), {"feel.friction_N_per_unit": 0.2, "feel.reference_mass_kg": 70.0})
    rig = QualificationRig.emulator(cfg, damping_setting=0.1, friction_N=1.0)
    assert rig.settings.friction_N_per_unit == FeelParams().friction_N_per_unit == 0.1
    assert rig.settings.reference_mass_kg == FeelSpec.nominal("fly-by-wire").mass_kg
    assert math.isclose(rig.host.hc[HC.FRICTION], 10.0)  # the setting commanded: 1 N / 0.1 N per unit
    # the host's spring is the spec's even when the unit's was overridden
    bad = apply_overrides(EmulatorConfig(), {"profile.preload_N": 4.8})
    assert QualificationRig.emulator(bad).settings.profile.preload_N == 8.0
