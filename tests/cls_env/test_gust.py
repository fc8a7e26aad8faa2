"""Specification of the Dryden vertical gust (MIL-F-8785C low-altitude form)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.signal import welch

from cls_env.gust import (
    G_C0,
    G_C1,
    G_L00,
    G_L10,
    G_L11,
    G_PHI,
    LIGHT_TURBULENCE_SIGMA_W_MPS,
    MODERATE_TURBULENCE_SIGMA_W_MPS,
    DrydenParams,
    GustGenerator,
    dryden_autocovariance,
    dryden_psd,
    dryden_step,
)

SIGMA = 0.5
DT = 0.01  # exact discretisation, so the sample rate only sets the aliasing band


@pytest.fixture(scope="module")
def long_record() -> tuple[GustGenerator, np.ndarray]:
    gen = GustGenerator(SIGMA, np.random.default_rng(2024), DT)
    return gen, gen.block(2**18)  # 2621 s ≈ 2900 time constants


def test_defaults_follow_the_low_altitude_form() -> None:
    p = DrydenParams()
    # MIL-F-8785C low altitude: σ_w = 0.1 W₂₀, light W₂₀ = 15 kt, moderate 30 kt
    assert p.intensity_mps == pytest.approx(0.1 * 15 * 1852 / 3600) == LIGHT_TURBULENCE_SIGMA_W_MPS
    assert pytest.approx(2 * LIGHT_TURBULENCE_SIGMA_W_MPS) == MODERATE_TURBULENCE_SIGMA_W_MPS
    assert p.length_scale_m == pytest.approx(15 * 0.3048)  # L_w = h at 15 ft
    assert DrydenParams(reference_height_m=1.0).length_scale_m == pytest.approx(3.048)  # floor
    assert p.time_constant_s == pytest.approx(15 * 0.3048 / 5.0)


def test_spectrum_integrates_to_the_intensity_squared() -> None:
    p = DrydenParams(intensity_mps=0.7)
    total, _ = quad(lambda w: float(dryden_psd(w, p)), 0.0, np.inf, limit=200)
    assert total == pytest.approx(0.49, rel=1e-6)


def test_sample_variance_matches_sigma_squared(long_record) -> None:
    _, x = long_record
    # Relative std of a variance estimate over D seconds: sqrt(4 ∫ρ² dτ / D) = sqrt(1.25 T/D)
    # ≈ 2 % here; 8 % is 4 σ.
    assert np.var(x) == pytest.approx(SIGMA**2, rel=0.08)
    # Mean: std sqrt(2·(T/2)·σ²/D) ≈ 0.009 m/s; 0.04 m/s is over 4 σ.
    assert abs(np.mean(x)) < 0.04


def test_welch_psd_matches_the_dryden_spectrum(long_record) -> None:
    gen, x = long_record
    fs = 1.0 / DT
    f, s = welch(x, fs=fs, nperseg=8192)
    # One-sided in Hz: S(f) = 2π Φ(2πf). The exactly sampled process has the aliased
    # spectrum Σ_k S(f + k fs); aliasing adds 1 % at 8 Hz and 48 % near Nyquist (50 Hz).
    theory = sum(
        2.0 * math.pi * dryden_psd(2.0 * math.pi * np.abs(f + k * fs), gen.params) for k in range(-50, 51)
    )
    # Band-averaged ratio; tolerances are 5 σ of the Welch estimate in each band (σ measured
    # over 30 seeds: 4.2, 2.6, 1.3, 0.9 % up to 8 Hz, below 1 % above).
    bands = [(0.1, 0.3), (0.3, 1.0), (1.0, 3.0), (3.0, 8.0), (8.0, 20.0), (20.0, 45.0)]
    for (lo, hi), tol in zip(bands, [0.21, 0.13, 0.065, 0.05, 0.05, 0.05], strict=True):
        band = (f >= lo) & (f < hi)
        assert np.mean(s[band] / theory[band]) == pytest.approx(1.0, abs=tol), (lo, hi)
    # Shape check that a white or first-order spectrum would fail: the roll-off from 0.1 Hz
    # to 5 Hz is that of the Dryden form (a factor ≈ 300 for T = 0.91 s; first order would
    # give ≈ 600, white 1), within 20 % (≈ 4 σ of the low band's estimate).
    lo_band = (f >= 0.05) & (f < 0.15)
    hi_band = (f >= 4.0) & (f < 6.0)
    ratio_meas = np.mean(s[lo_band]) / np.mean(s[hi_band])
    ratio_theory = np.mean(theory[lo_band]) / np.mean(theory[hi_band])
    assert ratio_meas == pytest.approx(ratio_theory, rel=0.20)


def test_discretisation_reproduces_the_continuous_autocovariance_exactly() -> None:
    gen = GustGenerator(SIGMA, np.random.default_rng(0), DT)
    p = gen.p
    phi = p[G_PHI : G_PHI + 4].reshape(2, 2)
    chol = np.array([[p[G_L00], 0.0], [p[G_L10], p[G_L11]]])
    c = np.array([p[G_C0], p[G_C1]])
    p_inf = gen._p_inf
    # Stationary covariance is invariant under one exact step (Lyapunov, discrete form).
    np.testing.assert_allclose(phi @ p_inf @ phi.T + chol @ chol.T, p_inf, atol=1e-13)
    assert SIGMA**2 * c @ p_inf @ c == pytest.approx(SIGMA**2, rel=1e-12)
    # R(k dt) = σ² c Φ^k P∞ cᵀ equals σ² (1 − τ/2T) e^{−τ/T}: the Dryden autocovariance.
    k = np.arange(0, 400, 13)
    r_disc = [SIGMA**2 * c @ np.linalg.matrix_power(phi, int(i)) @ p_inf @ c for i in k]
    np.testing.assert_allclose(r_disc, dryden_autocovariance(k * DT, gen.params), atol=1e-12)


def test_first_sample_is_drawn_from_the_stationary_distribution() -> None:
    rng = np.random.default_rng(11)
    first = np.array([GustGenerator(SIGMA, rng, DT).block(1)[0] for _ in range(2000)])
    # Std of a variance estimate from 2000 normals: sqrt(2/2000) ≈ 3.2 %; 13 % is 4 σ.
    assert np.var(first) == pytest.approx(SIGMA**2, rel=0.13)


def test_same_seed_same_sequence_and_blocks_concatenate() -> None:
    a = GustGenerator(SIGMA, np.random.default_rng(5), DT).block(1000)
    g = GustGenerator(SIGMA, np.random.default_rng(5), DT)
    b = np.concatenate([g.block(1), g.block(499), g.block(0), g.block(500)])
    np.testing.assert_array_equal(a, b)
    c = GustGenerator(SIGMA, np.random.default_rng(6), DT).block(1000)
    assert not np.allclose(a, c)


def test_zero_intensity_gives_zero_gust_and_intensity_scales_one_realisation() -> None:
    zero = GustGenerator(0.0, np.random.default_rng(5), DT).block(500)
    assert np.all(zero == 0.0)
    half = GustGenerator(0.5, np.random.default_rng(5), DT).block(500)
    one = GustGenerator(1.0, np.random.default_rng(5), DT).block(500)
    np.testing.assert_allclose(one, 2.0 * half, rtol=1e-14, atol=0.0)


def test_compiled_step_equals_the_block_generator() -> None:
    gen = GustGenerator(SIGMA, np.random.default_rng(9), DT)
    state = gen.state.copy()
    white = np.random.default_rng(9)
    white.standard_normal(2)  # the generator's stationary initial draw
    expected = gen.block(50)
    got = [dryden_step(state, gen.p, white.standard_normal(2)) for _ in range(50)]
    np.testing.assert_array_equal(got, expected)


def test_bad_input_raises_value_error() -> None:
    with pytest.raises(ValueError, match="intensity_mps"):
        GustGenerator(-0.1, np.random.default_rng(0), DT)
    with pytest.raises(ValueError, match="numpy.random.Generator"):
        GustGenerator(0.5, 42, DT)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dt_s"):
        GustGenerator(0.5, np.random.default_rng(0), 0.0)
    with pytest.raises(ValueError, match="1000 ft"):
        DrydenParams(reference_height_m=400.0)
    with pytest.raises(ValueError, match="whole number"):
        GustGenerator(0.5, np.random.default_rng(0), DT).block(2.5)  # type: ignore[arg-type]
