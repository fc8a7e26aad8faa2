"""JSON without NaN: every JSON this project writes goes through :func:`dumps`.

A figure that cannot be computed is ``null``, never ``NaN`` or ``Infinity`` (which strict JSON
parsers reject); NumPy scalars become plain numbers.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["finite_or_none", "dumps"]


def finite_or_none(v: Any) -> Any:
    """``v`` with every non-finite float replaced by None (recursively), NumPy scalars and
    arrays as plain Python values."""
    if isinstance(v, dict):
        return {k: finite_or_none(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [finite_or_none(x) for x in v]
    if isinstance(v, np.ndarray):
        return finite_or_none(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` of ``finite_or_none(obj)``, refusing any NaN that slipped through."""
    return json.dumps(finite_or_none(obj), allow_nan=False, **kwargs)
