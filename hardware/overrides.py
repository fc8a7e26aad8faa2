"""Overrides of an :class:`~hardware.params.EmulatorConfig` by dotted path: the way faults and
mistunings are put into an emulated CLS (``cls_overrides=`` of the env, ``--cls-set`` of
every command that builds an emulator, ``cls-env serve`` included).

A path names a field of a part of the configuration, ``part.field`` (``feel.reference_mass_kg``,
``profile.preload_N``, ``faults.latency_ms``, ``inner_loop.gain_scale``, ``lever.backlash_mm``),
or a top-level field (``sensor_noise``). Values are converted to the field's type (an ``int``
where a ``float`` is expected is fine; ``true``/``false`` for booleans; a JSON list for a
tuple). The part is rebuilt with the new value, so its own validation runs.

Every error is a :class:`ValueError` with one line that names the path and what is allowed;
the configuration given is never changed (they are frozen).

Overrides describe the **unit under test**; they never change a feel specification.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from collections.abc import Iterable, Mapping
from typing import Any

from .params import EmulatorConfig

__all__ = ["apply_overrides", "parse_assignment", "parse_assignments", "override_paths", "describe_overrides"]


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def override_paths(config: EmulatorConfig | None = None) -> list[str]:
    """Every dotted path that :func:`apply_overrides` accepts (for help texts and errors)."""
    cfg = config if config is not None else EmulatorConfig()
    out = []
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            out += [f"{f.name}.{g.name}" for g in dataclasses.fields(v)]
        else:
            out.append(f.name)
    return out


def _parts(cfg: EmulatorConfig) -> list[str]:
    return [f.name for f in dataclasses.fields(cfg) if dataclasses.is_dataclass(getattr(cfg, f.name))]


def _convert(path: str, value: Any, hint: Any) -> Any:
    """``value`` as the type ``hint`` asks for, or a ValueError naming ``path``."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        errors = []
        for a in rest:
            try:
                return _convert(path, value, a)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError(errors[0] if errors else f"{path}: cannot convert {value!r}")
    if hint is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no", "on", "off"):
            return value.lower() in ("true", "1", "yes", "on")
        raise ValueError(f"{path} takes true or false, got {value!r}")
    if hint is float:
        if isinstance(value, bool):
            raise ValueError(f"{path} takes a number, got {value!r}")
        if not isinstance(value, (int, float)):
            try:
                value = float(value)  # a string from the command line
            except (TypeError, ValueError):
                raise ValueError(f"{path} takes a number, got {value!r}") from None
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"{path} takes a finite number, got {value!r}")
        return v
    if hint is int:
        if isinstance(value, bool):
            raise ValueError(f"{path} takes an integer, got {value!r}")
        try:
            f = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{path} takes an integer, got {value!r}") from None
        if not (math.isfinite(f) and f == int(f)):
            raise ValueError(f"{path} takes an integer, got {value!r}")
        return int(f)
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{path} takes a string, got {value!r}")
        return value
    if origin is tuple:
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                raise ValueError(f"{path} takes a JSON list of numbers, got {value!r}") from None
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{path} takes a list of numbers, got {value!r}")
        elem = args[0] if args else float
        return tuple(_convert(f"{path}[{i}]", v, elem) for i, v in enumerate(value))
    raise ValueError(f"{path} cannot be overridden (type {hint!r})")


def apply_overrides(config: EmulatorConfig, overrides: Mapping[str, Any] | None) -> EmulatorConfig:
    """A copy of ``config`` with each ``path: value`` of ``overrides`` applied (module docstring).

    Raises
    ------
    ValueError
        One line naming the path: an unknown part or field (with the valid names), a value
        of the wrong type, or a value the part's own validation rejects.
    """
    if not overrides:
        return config
    if not isinstance(overrides, Mapping):
        raise ValueError(f"overrides must be a mapping of 'part.field' to value, got {type(overrides).__name__}")
    cfg = config
    top = _hints(EmulatorConfig)
    for path, value in overrides.items():
        if not isinstance(path, str) or not path:
            raise ValueError(f"override path must be a non-empty string like 'feel.reference_mass_kg', got {path!r}")
        head, _, name = path.partition(".")
        if head not in top:
            raise ValueError(
                f"unknown override {path!r}: {head!r} is not a part of the CLS configuration; "
                f"parts are {_parts(cfg)}, fields {[p for p in override_paths(cfg) if '.' not in p]}"
            )
        part = getattr(cfg, head)
        if dataclasses.is_dataclass(part):
            names = [f.name for f in dataclasses.fields(part)]
            if not name or "." in name or name not in names:
                raise ValueError(f"unknown override {path!r}: {head} has the fields {names}")
            new_value = _convert(path, value, _hints(type(part))[name])
            try:
                new_part = dataclasses.replace(part, **{name: new_value})
            except ValueError as exc:
                raise ValueError(f"{path}={value!r} rejected: {exc}") from None
            cfg = dataclasses.replace(cfg, **{head: new_part})
        else:
            if name:
                raise ValueError(f"unknown override {path!r}: {head} is a plain field, write {head}=VALUE")
            cfg = dataclasses.replace(cfg, **{head: _convert(path, value, top[head])})
    # the whole configuration must still make an emulator (e.g. travel vs FRP radius)
    from .emulator import pack_params

    try:
        pack_params(cfg)
    except ValueError as exc:
        raise ValueError(f"overrides {dict(overrides)} give an invalid CLS: {exc}") from None
    return cfg


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"part.field=value"`` -> ``("part.field", value)`` (the value still a string, or the
    JSON value it spells); a ValueError with the expected form otherwise."""
    if not isinstance(text, str) or "=" not in text:
        raise ValueError(f"--cls-set takes PATH=VALUE (e.g. feel.reference_mass_kg=70), got {text!r}")
    path, _, raw = text.partition("=")
    path, raw = path.strip(), raw.strip()
    if not path or not raw:
        raise ValueError(f"--cls-set takes PATH=VALUE (e.g. feel.reference_mass_kg=70), got {text!r}")
    try:
        value: Any = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return path, value


def parse_assignments(texts: Iterable[str] | None, config: EmulatorConfig | None = None) -> dict[str, Any]:
    """Parse repeated ``--cls-set PATH=VALUE`` options and check them against ``config``
    (the default configuration if None) at once, so that a bad one stops a run before it starts."""
    out: dict[str, Any] = {}
    for t in texts or ():
        path, value = parse_assignment(t)
        out[path] = value
    if out:
        apply_overrides(config if config is not None else EmulatorConfig(), out)
    return out


def describe_overrides(overrides: Mapping[str, Any] | None) -> str:
    """One line for reports: ``feel.reference_mass_kg=70, faults.latency_ms=120`` or ``none``."""
    if not overrides:
        return "none"
    return ", ".join(f"{k}={v}" for k, v in overrides.items())
