"""The feel specification: what the collective must feel like, kept apart from the unit under test.

A :class:`FeelSpec` states the required force feel at the finger reference point (FRP) and
the tolerances every fidelity check uses. It is the reference of the verdicts
(:mod:`cls_env.fidelity`, ``cls-env fly``, ``qualify``, ``tune``, campaigns) and it is never
derived from an :class:`~hardware.params.EmulatorConfig` or any backend's internals: a CLS
with a wrong mass, spring or damping is compared with what the aircraft needs, not with
itself (docs/verdicts.md).

The required grip force of the spec at position ``x``, velocity ``v`` and acceleration ``a``
(pull up positive, SI inside, the file's units in the field names)::

    F_spec = s * spring(x - trim) + c(r) v + F_d sign(v) + m a - W(x) - F_offset

* ``spring``: preload and gradient about the anchor (trim), with a detent: inside
  ``+-detent_half_width_mm`` the force rises linearly from 0 to the preload (a stiff spring
  of ``preload / half-width``, 16 N/mm by default), beyond it ``preload + gradient *
  (|d| - half-width)``; ``s`` is the force-profile scale the host commands (0 while FTR or
  PTR release the spring).
* ``c(r) = damping_Ns_per_mm_at_setting_1 / r``: one damping map for every damping setting
  ``r`` (the CLS's numerator/denominator), so one spec serves every setting.
* ``F_d``: dynamic friction; at rest (``|v|`` below the rest speed) it is set-valued: any
  force within ``+-F_d``.
* ``m``: the mass felt at the grip.
* weight (``weight``): ``"drive_model"`` (default, the paper's drive model) -- with the
  spring engaged the pilot feels the lever's weight ``-W(x)``, ``W`` the gravity profile
  the host *estimated* from its trim ramps (a measurement, paper Figure 8), and while FTR/
  PTR release the spring the host's anti-gravity offset ``F_offset`` (a host command)
  cancels it; ``"none"``: no weight is felt in any state (and no offset is expected).

Default: :meth:`FeelSpec.nominal`, the paper's nominal feel for a spring profile (Table 2:
preload, gradient, travel; the 0.5 mm detent), the damping map 0.01464 N s/mm per setting
and the 0.1 N s^2/mm = 100 kg mass (Table 1), 1 N of dynamic friction, and the paper's
acceptance of the force error (mean 0.5 N, max 2 N from the breakout on).

Files: :meth:`FeelSpec.save` writes JSON, :meth:`FeelSpec.load` reads JSON or TOML (by
extension: ``.toml`` is TOML, anything else JSON). A file may give only some fields and a
``profile`` to start from: ``{"profile": "fly-by-wire", "mass_kg": 90}``. Unknown keys, a
wrong type or a value out of range are errors that name the file and the field.
``cls-env spec --profile P --out FILE`` writes the nominal spec of a profile.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hardware.params import DAMPING_BASE_NS_PER_MM, PROFILES, SpringProfile

__all__ = ["FeelSpec", "WEIGHT_MODES", "VIBRATION_LIMIT_MPS2"]

#: how the spec treats the lever's weight (module docstring)
WEIGHT_MODES = ("drive_model", "none")

#: Vibration limit: the band-limited (5-50 Hz) rms of the FRP accelerometer minus grip force /
#: spec mass. Twice the largest value of the healthy emulated unit over 10 seeds of the sweep
#: and of every OCM task (0.0376 m/s^2, the OCM's vertical manoeuvre; measured 2026-12-16,
#: docs/verdicts.md): what is left there is the servo's tracking of the model in that band
#: and the accelerometer's own noise (0.006 m/s^2 of its 0.02 rms in the band); a loader
#: that buzzes or limit-cycles exceeds it.
VIBRATION_LIMIT_MPS2 = 0.075


@dataclass(frozen=True)
class FeelSpec:
    """The required feel at the FRP and the tolerances of its checks (module docstring).

    Attributes
    ----------
    name : str
        A label (the profile it started from by default).
    preload_N, gradient_N_per_mm, detent_half_width_mm, travel_mm : float
        Spring: breakout (preload), gradient beyond the detent, detent half-width, and the
        lever travel (paper Table 2).
    damping_Ns_per_mm_at_setting_1 : float
        The damping map: damping = this / damping setting (paper Table 1: 0.01464).
    mass_kg : float
        Mass felt at the grip (100 kg = 0.1 N s^2/mm, paper Table 1).
    friction_N : float
        Dynamic friction at the FRP.
    weight : str
        ``"drive_model"`` or ``"none"`` (module docstring).
    force_error_mean_limit_N, force_error_max_limit_N : float
        Acceptance of the force error (paper: 0.5 N and 2 N from the breakout on).
    vibration_limit_mps2 : float
        Acceptance of the vibration check (:data:`VIBRATION_LIMIT_MPS2`).
    min_engaged_s, min_engaged_fraction : float
        A run gives a force-error verdict only if the feel beyond the detent (or released)
        was exercised for ``min(min_engaged_s, min_engaged_fraction * duration)``.
    rest_speed_mm_per_s : float
        Below this lever speed the friction is static (set-valued).
    source : str
        Where the numbers come from.
    """

    name: str = "fly-by-wire"
    preload_N: float = 8.0
    gradient_N_per_mm: float = 0.17
    detent_half_width_mm: float = 0.5
    travel_mm: float = 100.0
    damping_Ns_per_mm_at_setting_1: float = DAMPING_BASE_NS_PER_MM
    mass_kg: float = 100.0
    friction_N: float = 1.0
    weight: str = "drive_model"
    force_error_mean_limit_N: float = 0.5
    force_error_max_limit_N: float = 2.0
    vibration_limit_mps2: float = VIBRATION_LIMIT_MPS2
    min_engaged_s: float = 5.0
    min_engaged_fraction: float = 0.2
    rest_speed_mm_per_s: float = 1.0
    source: str = "paper Table 2 (spring), Table 1 (damping map, mass), acceptance 0.5 N / 2 N"

    def __post_init__(self) -> None:
        ranges = {
            "preload_N": (0.0, 200.0),
            "gradient_N_per_mm": (0.0, 10.0),
            "detent_half_width_mm": (1e-3, 20.0),
            "travel_mm": (10.0, 400.0),
            "damping_Ns_per_mm_at_setting_1": (0.0, 1.0),
            "mass_kg": (1.0, 10000.0),
            "friction_N": (0.0, 50.0),
            "force_error_mean_limit_N": (1e-6, 100.0),
            "force_error_max_limit_N": (1e-6, 1000.0),
            "vibration_limit_mps2": (1e-6, 100.0),
            "min_engaged_s": (0.0, 1e5),
            "min_engaged_fraction": (0.0, 1.0),
            "rest_speed_mm_per_s": (0.0, 100.0),
        }
        for name, (lo, hi) in ranges.items():
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not (math.isfinite(v) and lo <= v <= hi)
            ):
                raise ValueError(f"FeelSpec.{name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if self.detent_half_width_mm >= self.travel_mm / 4:
            raise ValueError(
                f"FeelSpec.detent_half_width_mm must be below a quarter of the travel "
                f"({self.travel_mm / 4:g} mm), got {self.detent_half_width_mm}"
            )
        if self.weight not in WEIGHT_MODES:
            raise ValueError(f"FeelSpec.weight must be one of {list(WEIGHT_MODES)}, got {self.weight!r}")
        for name in ("name", "source"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"FeelSpec.{name} must be a string, got {getattr(self, name)!r}")

    # -- construction -------------------------------------------------------------------
    @classmethod
    def nominal(cls, profile: str | SpringProfile = "fly-by-wire", **changes: Any) -> FeelSpec:
        """The paper's nominal feel for a spring profile (module docstring), with ``changes``."""
        if isinstance(profile, str):
            if profile.lower() not in PROFILES:
                raise ValueError(f"unknown profile {profile!r}; expected one of {sorted(PROFILES)}")
            p = PROFILES[profile.lower()]
        elif isinstance(profile, SpringProfile):
            p = profile
        else:
            raise ValueError(f"profile must be a name or a SpringProfile, got {profile!r}")
        base = cls(
            name=p.name,
            preload_N=float(p.preload_N),
            gradient_N_per_mm=float(p.gradient_N_per_mm),
            detent_half_width_mm=float(p.detent_half_width_mm),
            travel_mm=float(p.travel_mm),
            source=f"paper Table 2 ({p.name}), Table 1 (damping map, mass), acceptance 0.5 N / 2 N",
        )
        return base.replace(**changes) if changes else base

    def replace(self, **changes: Any) -> FeelSpec:
        """A copy with ``changes`` (validated); unknown names are an error naming them."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ValueError(f"FeelSpec has no field(s) {unknown}; fields are {self.field_names()}")
        return dataclasses.replace(self, **changes)

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, where: str = "feel spec") -> FeelSpec:
        """From a mapping of fields; an optional ``profile`` key names the nominal spec to start from."""
        if not isinstance(data, dict):
            raise ValueError(f"{where}: expected an object of FeelSpec fields, got {type(data).__name__}")
        d = dict(data)
        profile = d.pop("profile", "fly-by-wire")
        unknown = sorted(set(d) - set(cls.field_names()))
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: ['profile'] + {cls.field_names()}")
        for k, v in d.items():
            if k not in ("name", "weight", "source") and isinstance(v, int) and not isinstance(v, bool):
                d[k] = float(v)
        try:
            return cls.nominal(profile, **d)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> FeelSpec:
        """Read a spec from a JSON or TOML file (module docstring)."""
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise ValueError(f"cannot read feel spec {p}: {exc.strerror or exc}") from None
        if p.suffix.lower() == ".toml":
            import tomllib

            try:
                data = tomllib.loads(text)
            except tomllib.TOMLDecodeError as exc:
                raise ValueError(f"{p}: not valid TOML ({exc})") from None
        else:
            try:
                data = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{p}: not valid JSON ({exc})") from None
        return cls.from_dict(data, where=str(p))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def save(self, path: str | Path) -> Path:
        """Write the spec as JSON (every field, so the file states the whole requirement)."""
        p = Path(path)
        if p.suffix.lower() == ".toml":
            raise ValueError(f"{p}: specs are written as JSON (TOML is read too); use a .json name")
        if p.parent and not p.parent.exists():
            raise ValueError(f"cannot write {p}: directory {p.parent} does not exist")
        p.write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n")
        return p

    # -- the feel -------------------------------------------------------------------------
    @property
    def detent_stiffness_N_per_mm(self) -> float:
        """The detent's stiffness: the preload reached at the detent's edge."""
        return self.preload_N / self.detent_half_width_mm

    @property
    def gradient_N_per_m(self) -> float:
        return self.gradient_N_per_mm * 1e3

    @property
    def detent_half_width_m(self) -> float:
        return self.detent_half_width_mm * 1e-3

    @property
    def half_travel_m(self) -> float:
        return self.travel_mm * 0.5e-3

    @property
    def rest_speed_mps(self) -> float:
        return self.rest_speed_mm_per_s * 1e-3

    def damping_Ns_per_m(self, damping_setting: float) -> float:
        """Required damping at a CLS damping setting (the map), N s/m."""
        if not (isinstance(damping_setting, (int, float)) and 0.01 - 1e-12 <= damping_setting <= 1.0 + 1e-12):
            raise ValueError(f"damping_setting must be in [0.01, 1.0], got {damping_setting!r}")
        return self.damping_Ns_per_mm_at_setting_1 * 1e3 / damping_setting

    def spring_N(self, displacement_m: np.ndarray | float) -> np.ndarray:
        """Spring force at ``x - anchor`` (positive for positive displacement), N, vectorised."""
        d = np.asarray(displacement_m, dtype=float)
        w = self.detent_half_width_m
        ad = np.abs(d)
        inside = self.preload_N * d / w
        outside = np.sign(d) * (self.preload_N + self.gradient_N_per_m * (ad - w))
        return np.where(ad <= w, inside, outside)

    def spring_profile(self) -> SpringProfile:
        """The spec's spring as a :class:`~hardware.params.SpringProfile` (for the reference
        simulations of qualification); a copy of the numbers, not a shared object."""
        return SpringProfile(
            f"spec:{self.name}",
            self.preload_N,
            self.gradient_N_per_mm,
            self.travel_mm,
            self.detent_half_width_mm,
        )

    def describe(self) -> str:
        """One line for reports."""
        return (
            f"{self.name}: preload {self.preload_N:g} N, gradient {self.gradient_N_per_mm:g} N/mm, detent "
            f"+-{self.detent_half_width_mm:g} mm ({self.detent_stiffness_N_per_mm:g} N/mm), damping "
            f"{self.damping_Ns_per_mm_at_setting_1:g} N s/mm / setting, mass {self.mass_kg:g} kg, friction "
            f"{self.friction_N:g} N, weight {self.weight}; limits mean {self.force_error_mean_limit_N:g} N, max "
            f"{self.force_error_max_limit_N:g} N, vibration {self.vibration_limit_mps2:g} m/s^2"
        )
