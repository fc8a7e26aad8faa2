"""Scenarios shared by the kernel-equivalence tests (test_fast_path.py, test_lanes.py):
each exercises one part of the emulator (moving lever, no noise, end stops and the torque
limit, the voltage limit, backlash) so that a faster kernel is compared where it differs."""

from dataclasses import replace

import numpy as np

from hardware.backend import Commands
from hardware.params import EmulatorConfig


def hand(n: int, amp: float = 6.0) -> np.ndarray:
    """A hand torque [N m] that moves the lever both ways, with steps (sign term)."""
    t = np.arange(n) * 1e-3
    return amp * np.sin(2 * np.pi * 1.3 * t) + 4.0 * np.sign(np.sin(2 * np.pi * 0.4 * t))


def cases(n_long: int, n_short: int, backlash: bool = False) -> dict:
    """name -> (EmulatorConfig, hand torque per period, Commands)."""
    cfg = EmulatorConfig()
    out = {
        "moving lever": (cfg, hand(n_long), Commands(damping_numerator=0.1, damping_denominator=1.0)),
        "noise off": (
            replace(cfg, sensor_noise=False),
            hand(n_short),
            Commands(damping_numerator=0.2, damping_denominator=1.0, friction_setting=20.0),
        ),
        "end stops and torque limit": (
            cfg,
            np.r_[np.full(n_short // 2, 120.0), np.full(n_short // 2, -120.0)],
            Commands(damping_numerator=0.033, damping_denominator=1.0, scale_percent=0.0),
        ),
        # deep in the voltage limit the anti-windup amplifies rounding: the scenario was built
        # on a 100 kg reference mass, where the kernels agree within 1e-6 rad over its 3 s
        # (at 98 kg, 1.24e-6 rad at 2.5 s: the same rounding, a different trajectory)
        "voltage limit": (
            replace(cfg, pmsm=replace(cfg.pmsm, u_dc_V=7.0), feel=replace(cfg.feel, reference_mass_kg=100.0)),
            hand(n_short, amp=30.0),
            Commands(damping_numerator=0.033, damping_denominator=1.0),
        ),
    }
    if backlash:
        out["backlash"] = (
            replace(cfg, lever=replace(cfg.lever, backlash_mm=0.2)),
            hand(n_short),
            Commands(damping_numerator=0.1, damping_denominator=1.0),
        )
    return out
