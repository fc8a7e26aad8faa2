"""Compiled 1-D table lookups, shared by the emulator, the host's gearing tables and the
drive model."""

from __future__ import annotations

import math

from .noalloc import njit_noalloc

__all__ = ["lut", "interp"]


@njit_noalloc(cache=True, error_model="numpy")
def _bracket(x, xp):
    """The largest ``lo`` in ``[0, n - 2]`` with ``xp[lo] <= x``, for ``xp[0] <= x < xp[n - 1]``
    (``xp`` non-decreasing): the interval a binary search finds, but started from the
    linear guess between the table's ends and walked from there, so that on the
    (near-)uniform gearing and gravity tables it costs a couple of loads instead of ~11
    dependent, unpredictable branches. Falls back to bisection after 8 steps."""
    n = xp.shape[0]
    x0 = xp[0]
    g = (x - x0) / (xp[n - 1] - x0) * (n - 1)
    lo = int(g) if g < n - 2 else n - 2
    if lo < 0:
        lo = 0
    for _ in range(8):
        if xp[lo] > x:
            lo -= 1
        elif xp[lo + 1] <= x:
            lo += 1
        else:
            return lo
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@njit_noalloc(cache=True, error_model="numpy")
def lut(x, xp, fp):
    """Linear interpolation in a 1-D table (``xp`` increasing), clamped at the ends.

    No allocation: numba's ``np.interp`` on a scalar costs several times more inside the
    5 kHz loop.
    """
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    lo = _bracket(x, xp)
    hi = lo + 1
    w = (x - xp[lo]) / (xp[hi] - xp[lo])
    return fp[lo] + w * (fp[hi] - fp[lo])


@njit_noalloc(cache=True, error_model="numpy")
def interp(x, xp, fp):
    """``np.interp(x, xp, fp)`` for a scalar ``x``: the same numbers (numba's and NumPy's
    algorithm: the same interval, formula and special cases), without numba's array round
    trip (~0.15 us a call)."""
    n = xp.shape[0]
    if math.isnan(x):
        return x
    if n == 1 or x < xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    j = _bracket(x, xp)
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j]
    if math.isnan(r):
        # a non-finite slope: from the other end, as NumPy does
        r = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(r) and fp[j] == fp[j + 1]:
            r = fp[j]
    return r
