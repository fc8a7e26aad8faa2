"""Golden trajectories: a scripted and an OCM run, decimated to 20 Hz, against .npz files.

Regenerate (after an intended behaviour change, and say why in the commit) with
``CLS_ENV_REGEN_GOLDEN=1 pytest tests/pilots/test_golden.py``.

Tolerances. The emulator is deterministic for a seed, so on one machine the runs repeat
bit for bit; the tolerances allow for floating-point reassociation across numba/LLVM
versions, BLAS builds and the fused control loop (same maths, different operation order):
* scripted doublet (open loop, no gust): lever 0.05 mm, forces 0.05 N, height 0.02 m —
  sensor quantisation steps are 0.01 mm / 0.01 N, so this is a few steps;
* OCM hover (closed loop with seeded perception/motor noise and gust): lever 0.5 mm,
  forces 0.5 N, height 0.05 m — the loop is stable, so tiny differences stay small, but
  the pilot's noise enters through the Kalman filter and the breakout switch (tanh over
  1 mm), which can amplify a 1e-12 difference by its gain for a few samples.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from pilots.base import FlightSetup
from pilots.flight import fly

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
SIGNALS = (
    "time_s",
    "position_frp_m",
    "trim_position_frp_m",
    "force_frp_N",
    "reference_force_N",
    "aircraft_height_m",
)
EVERY = 50  # 1 kHz -> 20 Hz

CASES = {
    "scripted_doublet": (FlightSetup(gust_intensity=0.0), "doublet", 3, {"m": 5e-5, "N": 0.05, "h": 0.02}),
    "ocm_hover": (
        FlightSetup(task="hover", task_options={"hold_s": 6.0}, gust_intensity=0.5),
        "ocm",
        7,
        {"m": 5e-4, "N": 0.5, "h": 0.05},
    ),
}


def _run(setup, pilot, seed):
    r = fly(setup, pilot, seed, keep_recording=True)
    return {k: np.asarray(r.recording[k])[EVERY - 1 :: EVERY] for k in SIGNALS}


@pytest.mark.parametrize("name", sorted(CASES))
def test_run_matches_its_golden_trajectory(name):
    setup, pilot, seed, tol = CASES[name]
    got = _run(setup, pilot, seed)
    path = GOLDEN / f"{name}.npz"
    if os.environ.get("CLS_ENV_REGEN_GOLDEN") == "1":
        GOLDEN.mkdir(exist_ok=True)
        np.savez_compressed(path, **{k: v.astype(np.float32) if k != "time_s" else v for k, v in got.items()})
        pytest.skip(f"regenerated {path}")
    ref = np.load(path)
    assert ref["time_s"].shape == got["time_s"].shape
    np.testing.assert_allclose(got["time_s"], ref["time_s"], atol=1e-9)
    for k in ("position_frp_m", "trim_position_frp_m"):
        np.testing.assert_allclose(got[k], ref[k], atol=tol["m"], err_msg=k)
    for k in ("force_frp_N", "reference_force_N"):
        np.testing.assert_allclose(got[k], ref[k], atol=tol["N"], err_msg=k)
    np.testing.assert_allclose(got["aircraft_height_m"], ref["aircraft_height_m"], atol=tol["h"])
