"""The servo's friction-reversal transient in the set-membership equation error (issue 6).

The lever follows the model follower's reference position through the inner loop. Away
from velocity reversals the tracking error is smooth and costs almost nothing in the 10 ms
equations of (3); at a reversal the axis's own Coulomb friction steps and the velocity loop
rejects it in ~50 ms, which puts a few micrometres of equation error on the equations that
span it. :func:`reversal_equations` finds those equations from the measured position and
``NoiseBounds.servo_reversal_error_m`` bounds the error there. These tests check the
mechanism on the emulator (model position vs lever position) and the marking on its own.
"""

from __future__ import annotations

import numpy as np
import pytest

from cls_env.gearing import Gearing
from cls_env.identification.experiments import ExperimentConfig, run_experiments
from cls_env.identification.pipeline import NoiseBounds, dynamic_signals, reversal_equations
from cls_env.identification.set_membership import p_from_physical
from hardware.emulator import EmulatorBackend
from hardware.params import EmulatorConfig

TS, DT, Q = 0.01, 0.001, 10e-6


def _euler_operator(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The position part of equation (3) at the 10 ms samples of a 1 kHz signal."""
    xd = x[:: int(round(TS / DT))]
    return xd[2:] - 2 * xd[1:-1] + xd[:-2] + p[0] * (xd[1:-1] - xd[:-2]) + p[1] * xd[:-2]


class _TracedEmulator(EmulatorBackend):
    """The emulator, also recording the model follower's reference and the true lever angle."""

    traces: list

    def run(self, commands, hand_torque_Nm, n_periods=None, record=()):
        tr = super().run(commands, hand_torque_Nm, n_periods, tuple(record) + ("XREF", "TH_L"))
        self.traces = [*getattr(self, "traces", []), tr]
        return tr


@pytest.fixture(scope="module")
def traced():
    be = _TracedEmulator(EmulatorConfig())
    g = Gearing.from_geometry(be.config.lever.frp_radius_m)
    cfg = ExperimentConfig(damping_settings=(0.033, 0.3), dynamic_duration_s=15.0)
    rec = run_experiments(be, g, cfg, seed=3, kinds=("dynamic",))
    return be, g, rec


def test_tracking_error_reaches_the_equations_only_next_to_reversals(traced):
    be, g, rec = traced
    r = be.config.lever.frp_radius_m
    bounds = NoiseBounds()
    for ds, tr in zip(rec.of_kind("dynamic"), be.traces, strict=True):
        s = ds.attrs["damping_setting"]
        keep, X, _ = dynamic_signals(ds, g, DT)
        anchor = ds.attrs["anchor_m"]
        model = (tr["XREF"] - anchor)[keep]
        lever = (r * np.sin(tr["TH_L"]) - anchor)[keep]
        assert np.abs(model - lever).max() > 5e-6  # the lever lags the model by micrometres
        p = p_from_physical(100.0, 14.64 / s, 170.0, TS)
        err = np.abs(_euler_operator(lever, p) - _euler_operator(model, p))
        rev = reversal_equations(X[keep], DT, TS, bounds.encoder_resolution_m, bounds.servo_settle_s)
        assert rev.shape == err.shape
        assert 0.02 < rev.mean() < 0.4, rev.mean()
        # next to reversals: the friction step's transient, micrometres, within the bound
        assert 1e-6 < err[rev].max() <= bounds.servo_reversal_error_m, (s, err[rev].max())
        # elsewhere the smooth lag: an order of magnitude smaller
        assert err[~rev].max() < 0.1 * err[rev].max(), (s, err[~rev].max())


def test_reversal_marking_covers_every_reversal_and_settle_time():
    t = np.arange(0.0, 20.0, DT)
    x_true = 0.03 * np.sin(2 * np.pi * 0.3 * t) + 0.01 * np.sin(2 * np.pi * 0.83 * t + 1.0)
    x = np.round(x_true / Q) * Q
    settle = 0.06
    rev = reversal_equations(x, DT, TS, Q, settle)
    v = np.gradient(x_true, DT)
    t_rev = t[np.flatnonzero(np.diff(np.sign(v)) != 0)]
    assert t_rev.size > 10
    # every equation whose span [t_j, t_j + 2 Ts] meets [t_rev, t_rev + settle] is marked
    t0 = np.arange(rev.size) * TS
    for tr in t_rev:
        hit = (t0 <= tr + settle) & (t0 + 2 * TS >= tr)
        assert np.all(rev[hit]), tr
    # and nothing where the lever moved fast from ``settle`` (plus the speed estimate's
    # half-span) before the equation to its end
    speed = np.abs(v)
    fast = np.array([speed[(t >= a - settle - 0.011) & (t <= a + 2 * TS)].min() > 5e-3 for a in t0])
    assert fast.mean() > 0.5
    assert not np.any(rev[fast])
    assert rev.mean() < 0.35


def test_reversal_bound_scales_with_safety_and_can_be_disabled():
    b = NoiseBounds()
    assert b.servo_reversal_bound_m == pytest.approx(1.5 * b.servo_reversal_error_m)
    assert NoiseBounds(servo_reversal_error_m=0.0).servo_reversal_bound_m == 0.0
    with pytest.raises(ValueError):
        NoiseBounds(servo_settle_s=-1.0)
    with pytest.raises(ValueError, match="decimated"):
        reversal_equations(np.zeros(10), DT, TS, Q, 0.06)
