"""Fly one run: a pilot in a setup, with a seed, judged by :mod:`cls_env.fidelity`.

:func:`make_pilot` builds the pilots by name (the CLI's and the campaign's vocabulary);
:func:`fly` runs an episode with recording on and returns the recording (optionally) and
the metrics. Scripted feel-test pilots fly a **test stand**: the hover task lifted to
300 ft with a 2000 ft crash bound (chosen), so that open-loop pulls and sweeps that climb
the aircraft do not end the run; their task grade means nothing and is reported as such.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cls_env.fidelity import RunMetrics

from .base import FlightSetup, Pilot
from .none import NoPilot
from .ocm import OCMParams, OCMPilot
from .scripted import SCRIPTS, ScriptedPilot, TrackerPilot

__all__ = ["PILOTS", "SCRIPTED", "FlightResult", "make_pilot", "fly", "stand_setup", "fly_setup_for"]

#: pilot names understood by :func:`make_pilot`
PILOTS = ("ocm", "tracker", "none", *SCRIPTS)
#: open-loop feel-test pilots (flown on the test stand by :func:`fly_setup_for`)
SCRIPTED = tuple(SCRIPTS)

_STAND = {"height_ft": 300.0, "crash_height_error_ft": 2000.0}


def stand_setup(setup: FlightSetup, duration_s: float | None = None) -> FlightSetup:
    """The setup's hover lifted to a test-stand height (module docstring)."""
    opts: dict[str, Any] = dict(_STAND)
    if duration_s is not None:
        opts["hold_s"] = max(float(duration_s) - 6.0, 1.0)  # hover = 6 s deceleration + hold
    return replace(setup, task="hover", task_options=opts)


def make_pilot(
    name: str, setup: FlightSetup, options: dict[str, Any] | None = None, agent_hz: int = 100
) -> Pilot:
    """Build a pilot by name for a setup.

    Parameters
    ----------
    name : str
        One of :data:`PILOTS`.
    setup : FlightSetup
        The run's setup (the pilot's own model of the lever and task).
    options : dict, optional
        ``ocm``: :class:`OCMParams` fields; scripted: the builder's keyword arguments.
    agent_hz : int
        The env's agent rate [Hz].
    """
    opts = dict(options or {})
    if name == "ocm":
        return OCMPilot(setup, OCMParams(**opts), agent_hz)
    if name == "tracker":
        return TrackerPilot(setup, agent_hz=agent_hz)
    if name == "none":
        return NoPilot(setup)
    if name in SCRIPTS:
        if setup.action_mode != "force":
            raise ValueError(f"scripted pilot {name!r} plays grip forces; use action_mode='force'")
        return ScriptedPilot(SCRIPTS[name](**opts), name, setup.max_grip_force_N, agent_hz)
    raise ValueError(f"unknown pilot {name!r}; expected one of {list(PILOTS)}")


def fly_setup_for(pilot_name: str, setup: FlightSetup) -> FlightSetup:
    """The setup a pilot actually flies: scripted pilots go on the test stand."""
    if pilot_name in SCRIPTED:
        script = SCRIPTS[pilot_name]()
        return stand_setup(setup, sum(s.duration_s for s in script))
    return setup


@dataclass
class FlightResult:
    """One run: what was flown, its metrics and (optionally) the recording."""

    pilot: str
    setup: FlightSetup
    seed: int
    metrics: RunMetrics
    terminated: bool
    termination_reason: str | None
    wall_s: float
    recording: dict[str, np.ndarray] | None = None
    #: the weight profile the host estimated (the spec's W, for re-deriving the comparison)
    gravity_table: tuple[np.ndarray, np.ndarray] | None = None

    def row(self) -> dict[str, Any]:
        """One flat row: identification of the run plus its metrics."""
        s = self.setup
        row: dict[str, Any] = {
            "task": s.task,
            "variant": s.variant,
            "pilot": self.pilot,
            "profile": s.profile,
            "damping_setting": s.damping_setting,
            "friction_N": s.friction_N,
            "gust_intensity": s.gust_intensity,
            "action_mode": s.action_mode,
            "seed": self.seed,
            "terminated": self.terminated,
            "termination_reason": self.termination_reason or "",
        }
        row.update(self.metrics.as_row())
        return row


def fly(
    setup: FlightSetup,
    pilot: Pilot | str,
    seed: int = 0,
    *,
    pilot_options: dict[str, Any] | None = None,
    keep_recording: bool = False,
    env: Any = None,
) -> FlightResult:
    """Fly one episode and judge it.

    Parameters
    ----------
    setup : FlightSetup
        What to fly (for a scripted pilot given by name, the test stand is used).
    pilot : Pilot or str
        A pilot object or a name from :data:`PILOTS`.
    seed : int
        Seeds the env (lever start, gust, sensors) and the pilot's own noise.
    pilot_options : dict, optional
        Passed to :func:`make_pilot` when ``pilot`` is a name.
    keep_recording : bool
        Keep the 1 kHz recording in the result (large: ≈ 25 arrays × 1000 per second).
    env : gymnasium.Env, optional
        An env made by ``setup.make_env(record=True)`` to reuse (saves its construction).

    Returns
    -------
    FlightResult
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if isinstance(pilot, str):
        name = pilot
        setup = fly_setup_for(name, setup)
        pilot = make_pilot(name, setup, pilot_options)
    else:
        name = getattr(pilot, "name", type(pilot).__name__)
    own_env = env is None
    if own_env:
        env = setup.make_env(record=True)
    u = env.unwrapped
    if not getattr(u, "record", False):
        raise ValueError("the env must record (make it with setup.make_env(record=True))")
    t0 = time.perf_counter()
    try:
        obs, _ = env.reset(seed=int(seed))
        pilot.reset(int(seed))
        terminated = truncated = False
        info: dict[str, Any] = {}
        while not (terminated or truncated):
            obs, _, terminated, truncated, info = env.step(pilot.act(obs))
        rec = u.recorded_arrays()
        metrics = u.fidelity_metrics()
    finally:
        if own_env:
            env.close()
    wall = time.perf_counter() - t0
    return FlightResult(
        pilot=name,
        setup=setup,
        seed=int(seed),
        metrics=metrics,
        terminated=bool(terminated),
        termination_reason=info.get("termination_reason"),
        wall_s=wall,
        recording=rec if keep_recording else None,
        gravity_table=u.gravity_table,
    )
