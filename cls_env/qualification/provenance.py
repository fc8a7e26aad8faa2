"""What a report was made with: the header of every qualification and tuning report.

A verdict is worth what its provenance says: when it was made (UTC), by which version of
this tool, on which unit (backend, profile selected, damping settings, the overrides put
into it, a short hash of its whole configuration) and against which required feel (the
spec, and the file it came from or "nominal").
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import math
from collections.abc import Mapping, Sequence
from typing import Any

from hardware.overrides import describe_overrides
from hardware.params import PROFILES, EmulatorConfig

from ..feel_spec import FeelSpec

__all__ = ["config_hash", "tool_version", "utc_now", "spec_origin", "report_header", "json_safe"]


def tool_version() -> str:
    """The installed ``cls-env`` version (``importlib.metadata``), ``unknown`` if not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cls-env")
    except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "unknown"


def utc_now() -> str:
    """The current time, UTC, ISO 8601 to the second (``2026-12-16T09:30:00+00:00``)."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def config_hash(cfg: EmulatorConfig | None) -> str:
    """Short hash of a unit's whole configuration: the first 12 hex digits of the sha256 of
    ``repr(cfg)`` (frozen dataclasses, so the repr states every field); ``unknown`` for a
    unit whose configuration the host cannot see (hardware over UDP)."""
    if cfg is None:
        return "unknown"
    return hashlib.sha256(repr(cfg).encode()).hexdigest()[:12]


def spec_origin(spec: FeelSpec, spec_file: str | None = None) -> str:
    """Where a spec came from: its file, ``nominal`` (equal to the nominal spec of its
    profile), or ``custom (not from a file)``."""
    if spec_file:
        return str(spec_file)
    if spec.name in PROFILES and spec == FeelSpec.nominal(spec.name):
        return "nominal"
    return "custom (not from a file)"


def report_header(
    *,
    backend: str,
    profile: str,
    damping_settings: Sequence[float],
    spec: FeelSpec,
    spec_file: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    unit_config: EmulatorConfig | None = None,
    seed: int | None = None,
    date_utc: str | None = None,
) -> dict[str, Any]:
    """The header fields of a report (module docstring), JSON-ready."""
    return {
        "date_utc": date_utc or utc_now(),
        "tool": "cls-env",
        "tool_version": tool_version(),
        "unit": {
            "backend": backend,
            "profile": profile,
            "damping_settings": [float(s) for s in damping_settings],
            "overrides": describe_overrides(overrides),
            "config_hash": config_hash(unit_config),
            "seed": seed,
        },
        "spec": {
            "description": spec.describe(),
            "file": spec_origin(spec, spec_file),
            "fields": spec.to_dict(),
        },
    }


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` (JSON has no NaN), tuples as
    lists, numpy scalars as Python numbers; other objects unchanged."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item) and getattr(obj, "ndim", 1) == 0:
        return json_safe(obj.item())
    return obj
