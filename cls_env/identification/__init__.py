"""Identification of the CLS feel parameters (paper section "Experimental set-up and
parameters estimation", equations (1)-(7), Table 1).

* :mod:`.least_squares` -- the static model (2) ``F = c v + F_d sign(v) + e`` by least
  squares, joint and decoupled, after subtracting the gravity profile.
* :mod:`.accelerometer` -- the accelerometer cross-check: filtered, gravity-compensated,
  synchronised and integrated acceleration gives an independent velocity for (2).
* :mod:`.set_membership` -- errors-in-variables set-membership PUIs of the Euler model
  (3)-(4) under bounded noise (5)-(7), by an LP relaxation solved with HiGHS.

* :mod:`.experiments` -- the experiments on any backend (gravity ramps, damping, friction,
  dynamic and force-gearing calibration data sets); :mod:`.recording` -- their file format;
  :mod:`.pipeline` -- identification from a recording (Table 1); :mod:`.report` -- text,
  JSON and the Figures 8-15 plots. These are imported lazily (they pull in the host).

Pure functions on arrays, SI units (m, N, s) inside.
"""

from .accelerometer import (
    AccelerometerCrossCheck,
    accelerometer_cross_check,
    estimate_time_offset,
    filter_acceleration,
    remove_drift,
    synchronise,
)
from .least_squares import (
    LeastSquaresResult,
    fit_damping_friction,
    fit_damping_with_friction_imposed,
    fit_friction_with_damping_imposed,
    gravity_force,
    velocity_from_position,
)
from .recording import Dataset, Recording
from .set_membership import (
    FRAGILE_RATIO,
    SetMembershipResult,
    decimate_samples,
    estimate_model_mismatch,
    minimum_noise_scale,
    p_from_physical,
    physical_from_p,
    relaxation_bound,
    set_membership_pui,
    set_membership_pui_windowed,
    theta_from_p,
    theta_least_squares,
)

_LAZY = {
    "ExperimentConfig": "experiments",
    "run_experiments": "experiments",
    "NoiseBounds": "pipeline",
    "IdentificationResult": "pipeline",
    "identify": "pipeline",
    "reversal_equations": "pipeline",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Dataset",
    "Recording",
    "ExperimentConfig",
    "run_experiments",
    "NoiseBounds",
    "IdentificationResult",
    "identify",
    "reversal_equations",
    "AccelerometerCrossCheck",
    "LeastSquaresResult",
    "accelerometer_cross_check",
    "estimate_time_offset",
    "filter_acceleration",
    "fit_damping_friction",
    "fit_damping_with_friction_imposed",
    "fit_friction_with_damping_imposed",
    "gravity_force",
    "remove_drift",
    "synchronise",
    "velocity_from_position",
    "FRAGILE_RATIO",
    "SetMembershipResult",
    "decimate_samples",
    "estimate_model_mismatch",
    "minimum_noise_scale",
    "p_from_physical",
    "physical_from_p",
    "relaxation_bound",
    "set_membership_pui",
    "set_membership_pui_windowed",
    "theta_from_p",
    "theta_least_squares",
]
