"""The compiled table lookups give exactly the numbers of their references.

``lut`` finds its interval by a guess from the table's ends and a short walk (with
bisection as the fallback); the interval, and so every result, is the one the plain
bisection finds. ``interp`` is ``np.interp`` on a scalar, the same numbers bit for bit.
"""

import numpy as np
import pytest
from numba import njit

from hardware.lookup import interp, lut
from hardware.params import EmulatorConfig


@njit(cache=True)
def _lut_bisect(x, xp, fp):
    """The previous lut: bisection from the whole table."""
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    w = (x - xp[lo]) / (xp[hi] - xp[lo])
    return fp[lo] + w * (fp[hi] - fp[lo])


@njit(cache=True)
def _np_interp(x, xp, fp):
    return np.interp(x, xp, fp)


def _tables():
    rng = np.random.default_rng(0)
    cfg = EmulatorConfig()
    gx, gf = cfg.lever.gravity_table(cfg.profile.travel_mm)
    th = np.linspace(-0.6, 0.6, 2241)
    yield th, 0.5 * np.sin(th)  # the gearing: near-uniform
    yield 0.5 * np.sin(th), th  # and back
    yield np.asarray(gx, float), np.asarray(gf, float)  # the gravity table
    yield np.array([-1.0, 1.0]), np.array([-3.0, 5.0])  # a linear map
    yield np.cumsum(rng.exponential(1.0, 300) ** 3), rng.normal(size=300)  # far from uniform
    yield np.array([0.0, 1.0, 1.0, 1.0, 2.0, 5.0, 5.0, 9.0]), np.arange(8.0)  # repeated breakpoints


@pytest.mark.parametrize("k", range(6))
def test_lut_and_interp_match_their_references_exactly(k):
    xp, fp = list(_tables())[k]
    rng = np.random.default_rng(k)
    span = xp[-1] - xp[0]
    xs = np.r_[
        rng.uniform(xp[0] - 0.1 * span, xp[-1] + 0.1 * span, 5000),
        xp,
        np.nextafter(xp, np.inf),
        np.nextafter(xp, -np.inf),
        [np.inf, -np.inf],
    ]
    for x in xs:
        assert lut(x, xp, fp) == _lut_bisect(x, xp, fp)
        a, b = interp(x, xp, fp), _np_interp(x, xp, fp)
        assert a == b or (np.isnan(a) and np.isnan(b))
    assert np.isnan(interp(np.nan, xp, fp))
