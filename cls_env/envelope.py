"""The host's force and position envelope for a pilot's force injected into real hardware.

A synthetic pilot flies a real CLS by having its grip force injected through the CLS's force
offset (the CLS2Sim backend adds it to the anti-gravity offset). A person may hold the grip,
so the host bounds what it injects, every control period, before the backend sees it:

* **force**: ``|F| <= max_force_N``;
* **slew**: the injected force changes by at most ``max_slew_N_per_s`` per second;
* **stop band**: within ``stop_band_mm`` of either travel limit, injected force toward that
  stop is cut to zero (force away from it passes);
* **emergency stop**: :meth:`ForceEnvelope.emergency_stop` latches; while latched nothing is
  injected and the whole force offset (the host's anti-gravity command too) is zero, until
  :meth:`ForceEnvelope.clear` (``env.reset`` does not clear it).

Each limit that acts is counted; the grip force the host reports for the pilot is the force
after the envelope. The in-process emulator's simulated hand is no person: there the envelope
is off unless asked for (the pilot's force stays bounded by ``max_grip_force_N``).

Defaults (chosen for a pilot's hand on a collective grip): 40 N (the feel's full-travel force
is 8 N of preload plus 0.17 N/mm x 50 mm = 16.5 N on fly-by-wire, 28 N on nextgen), 400 N/s
(the synthetic pilots' grip-force rate is 35-40 N/s rms), a 5 mm stop band.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["EnvelopeParams", "ForceEnvelope"]


@dataclass(frozen=True)
class EnvelopeParams:
    """Limits of the injected force (module docstring)."""

    max_force_N: float = 40.0
    max_slew_N_per_s: float = 400.0
    stop_band_mm: float = 5.0

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("max_force_N", 0.0, 1000.0),
            ("max_slew_N_per_s", 1.0, 1e6),
            ("stop_band_mm", 0.0, 100.0),
        ):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not (math.isfinite(v) and lo <= v <= hi)
            ):
                raise ValueError(f"EnvelopeParams.{name} must be a number in [{lo:g}, {hi:g}], got {v!r}")


@dataclass
class ForceEnvelope:
    """The envelope's state: the last injected force, the latch and the counters."""

    params: EnvelopeParams = field(default_factory=EnvelopeParams)
    last_N: float = 0.0
    stopped: bool = False
    force_limited: int = 0
    slew_limited: int = 0
    stop_band_cut: int = 0
    estop_periods: int = 0

    def apply(self, force_N: float, position_m: float, half_travel_m: float, dt_s: float) -> float:
        """The force to inject this period for the pilot's ``force_N`` at ``position_m``."""
        p = self.params
        if self.stopped:
            self.estop_periods += 1
            self.last_N = 0.0
            return 0.0
        f = float(force_N)
        if abs(f) > p.max_force_N:
            f = math.copysign(p.max_force_N, f)
            self.force_limited += 1
        band = p.stop_band_mm * 1e-3
        if (f > 0.0 and position_m > half_travel_m - band) or (
            f < 0.0 and position_m < -half_travel_m + band
        ):
            f = 0.0
            self.stop_band_cut += 1
        step = p.max_slew_N_per_s * dt_s
        if abs(f - self.last_N) > step + 1e-12:
            f = self.last_N + math.copysign(step, f - self.last_N)
            self.slew_limited += 1
        self.last_N = f
        return f

    def emergency_stop(self) -> None:
        """Latch: inject nothing and command no force offset until :meth:`clear`."""
        self.stopped = True
        self.last_N = 0.0

    def clear(self) -> None:
        """Release the emergency stop (the injected force then ramps up at the slew limit)."""
        self.stopped = False

    def counts(self) -> dict[str, int]:
        return {
            "envelope_force_limited": self.force_limited,
            "envelope_slew_limited": self.slew_limited,
            "envelope_stop_band_cut": self.stop_band_cut,
            "envelope_estop_periods": self.estop_periods,
        }

    def reset_counts(self) -> None:
        self.force_limited = self.slew_limited = self.stop_band_cut = self.estop_periods = 0
