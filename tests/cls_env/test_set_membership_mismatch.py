"""Per-sample model-mismatch bounds of the set-membership solver (issue 6, PUI tightness).

Continuous-time data (model (1) simulated exactly at 1 ms, decimated to 10 ms) do not obey
the Euler model (3): the equation error is, to leading order, ``Ts^3 jerk + p1 Ts^2 a / 2``.
:func:`estimate_model_mismatch` with ``per_sample=True`` bounds it sample by sample from a
simulation driven by the *measured* force; these tests check that the bound covers the
true equation error at every sample, that the true parameters stay inside the PUIs and that
the PUIs are narrower than with the record's worst case.
"""

from __future__ import annotations

import numpy as np
import pytest
from sm_data import MASS, STIFF, continuous_data

from cls_env.identification import (
    decimate_samples,
    estimate_model_mismatch,
    minimum_noise_scale,
    p_from_physical,
    set_membership_pui,
    set_membership_pui_windowed,
)

TS = 0.01
E_BOUND, N_BOUND = 0.055, 5e-6
#: the excitation of these tests: 0.05-0.5 Hz, filter transient of 20 s discarded
SLOW_BAND = dict(band=(0.05, 0.5), warmup=20000)


@pytest.mark.parametrize("c", [14.64 / 0.033, 14.64 / 0.3], ids=["setting0.033", "setting0.3"])
def test_per_sample_bound_covers_the_true_euler_error_and_tightens_the_puis(c):
    x1, f1, _, x_true = continuous_data(c, 8000, seed=3, **SLOW_BAND)
    x, f, ts = decimate_samples(x1, f1, 0.001, TS)
    E, N = 1.5 * E_BOUND, 1.5 * N_BOUND
    # true equation error of (3) at the true parameters: noise-free position, measured force
    p = p_from_physical(MASS, c, STIFF, ts)
    xt = x_true[::10]
    d_true = xt[2:] - 2 * xt[1:-1] + xt[:-2] + p[0] * (xt[1:-1] - xt[:-2]) + p[1] * xt[:-2] - p[2] * f[:-2]
    # nominal parameters 10 % off, as an LS estimate may be
    nominal = (0.95 * MASS, 1.1 * c, 1.05 * STIFF)
    D_max = estimate_model_mismatch(f, ts, *nominal)
    D_k = estimate_model_mismatch(f, ts, *nominal, per_sample=True, force_bound_N=E)
    assert D_k.shape == (x.size - 2,)
    # a valid bound at every sample (the eps term of the LP adds p3 E on top)
    assert np.all(np.abs(d_true) <= D_k + p[2] * E)
    assert D_k.mean() < 0.6 * D_max
    # the true parameters are consistent with the per-sample bound
    assert minimum_noise_scale(x, f, ts, E, N, D_k, p=p) <= 1.0
    worst = set_membership_pui(x, f, ts, E, N, D_max)
    local = set_membership_pui(x, f, ts, E, N, D_k)
    for r in (worst, local):
        assert r.status != "empty", r.message
        assert r.damping_pui_N_s_per_m[0] <= c <= r.damping_pui_N_s_per_m[1]
        assert r.stiffness_pui_N_per_m[0] <= STIFF <= r.stiffness_pui_N_per_m[1]
        assert r.mass_pui_kg[0] <= MASS <= r.mass_pui_kg[1]
    assert local.mismatch_bound_m == pytest.approx(D_k.max())
    for a, b in (
        (local.damping_pui_N_s_per_m, worst.damping_pui_N_s_per_m),
        (local.stiffness_pui_N_per_m, worst.stiffness_pui_N_per_m),
    ):
        assert a[1] - a[0] < b[1] - b[0]


def test_windowed_pui_accepts_a_per_sample_bound():
    c = 14.64 / 0.2
    x1, f1, _, _ = continuous_data(c, 12000, seed=5, **SLOW_BAND)
    x, f, ts = decimate_samples(x1, f1, 0.001, TS)
    E, N = 1.5 * E_BOUND, 1.5 * N_BOUND
    D_k = estimate_model_mismatch(f, ts, MASS, c, STIFF, per_sample=True, force_bound_N=E)
    r = set_membership_pui_windowed(x, f, ts, E, N, D_k, window=400, overlap=20)
    assert r.status != "empty", r.message
    assert r.damping_pui_N_s_per_m[0] <= c <= r.damping_pui_N_s_per_m[1]
    assert r.stiffness_pui_N_per_m[0] <= STIFF <= r.stiffness_pui_N_per_m[1]


def test_per_sample_bound_rejects_bad_shapes_and_values():
    x1, f1, _, _ = continuous_data(14.64 / 0.1, 3000, seed=1, **SLOW_BAND)
    x, f, ts = decimate_samples(x1, f1, 0.001, TS)
    with pytest.raises(ValueError, match="shape"):
        set_membership_pui(x, f, ts, E_BOUND, N_BOUND, np.full(x.size, 1e-7))
    with pytest.raises(ValueError, match="mismatch_bound_m"):
        set_membership_pui(x, f, ts, E_BOUND, N_BOUND, np.full(x.size - 2, -1e-7))
    with pytest.raises(ValueError, match="force_bound_N"):
        estimate_model_mismatch(f, ts, MASS, 100.0, STIFF, per_sample=True, force_bound_N=-1.0)
