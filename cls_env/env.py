"""Gymnasium environment of the full collective CLS: drive model, CLS (emulated or real over
UDP), gearing and XV-15 heave coupling, flying an ADS-33E task."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hardware.emulator import EmulatorBackend
from hardware.fastcall import FastCall
from hardware.noalloc import njit_noalloc
from hardware.overrides import apply_overrides
from hardware.params import EmulatorConfig, FeelParams, SpringProfile, get_profile

from .aircraft import HeaveModel, HeaveParams
from .drive_model import DP, DriveParams
from .envelope import EnvelopeParams, ForceEnvelope
from .feel_spec import FeelSpec
from .gearing import Gearing
from .gust import LIGHT_TURBULENCE_SIGMA_W_MPS, GustGenerator
from .host import ClsHost, HostSettings, damping_fraction, estimate_gravity_table
from .jitnotice import ENV_KERNELS, compile_notice
from .period import SIG, ArmModel, Disturbances, TrimButtons, aircraft_period, fused_agent_step, hand_force
from .signals import bounds, markdown_table, observation_signals
from .tasks import FT_TO_M, RewardOptions, StepReward, make_task

__all__ = ["CLSCollectiveEnv", "RLActionWrapper", "OBSERVATION_TABLE"]

#: env task names -> cls_env.tasks names
_TASKS = {
    "hover": "hover",
    "vertical": "vertical_manoeuvre",
    "vertical_manoeuvre": "vertical_manoeuvre",
    "pirouette": "pirouette",
    "circuit": "circuit",
}


#: the return of "desired performance" per task, default options at 100 Hz (docs/env.md:
#: measured from tracker and optimal-control pilot flights graded desired)
DESIRED_RETURN: dict[str, float] = {
    "hover": -190.0,
    "vertical_manoeuvre": -220.0,
    "pirouette": -310.0,
    "circuit": -200.0,
}


@lru_cache(maxsize=16)
def _gravity_table_for(cfg: EmulatorConfig) -> tuple[np.ndarray, np.ndarray]:
    """The drive model's gravity table for an emulated CLS, estimated once per hardware
    configuration from up and down trim ramps (paper Figure 8) — never its true table."""
    emu = EmulatorBackend(cfg, np.random.default_rng(12345))
    g = Gearing.from_geometry(cfg.lever.frp_radius_m)
    x, G, _ = estimate_gravity_table(emu, g, cfg.profile.half_travel_m, seed=12345)
    x.setflags(write=False)
    G.setflags(write=False)
    return x, G


class CLSCollectiveEnv(gym.Env):
    """
    ## Description

    A rotorcraft collective lever on a control loading system (CLS), as in the source
    paper: the **trim-system drive model** (FTR, PTR, trim beep, detent, anti-gravity,
    initialisation) drives an **emulated CLS** (PMSM under field-oriented control, inner
    position/velocity loop, model-follower outer loop, lever with gravity and end stops,
    force sensed at the hinge; or the real hardware over UDP with ``CLSCollectiveUDP-v0``),
    whose measured position, geared to the finger reference point (FRP), flies the heave
    axis of an **XV-15 tiltrotor in helicopter mode** through an ADS-33E mission task.
    The control loop runs at ``control_hz`` (1 kHz), the agent acts at ``agent_hz``
    (100 Hz); the CLS emulator runs its own 5 kHz and 20 kHz inner loops.

    ## Action Space

    ``Dict`` (canonical):

    | key | space | meaning |
    |---|---|---|
    | ``grip_force`` | ``Box(-1, 1, (1,))`` | grip force at the FRP / ``max_grip_force_N``, pull up positive (``action_mode="force"``) |
    | ``hand_position`` | ``Box(-1, 1, (1,))`` | hand position target / (half travel + ``max_grip_force_N`` / arm stiffness) (``action_mode="hand"``) |
    | ``ftr`` | ``Discrete(2)`` | force trim release held |
    | ``ptr`` | ``Discrete(2)`` | permanent trim release button (the latch toggles on each 0 -> 1) |
    | ``trim`` | ``Discrete(3)`` | trim beep: 0 none, 1 up, 2 down |

    In hand mode the grip force is ``k (x_hand - x) - c v - m a`` (arm stiffness, damping
    and mass, docs/parameters.md §6), limited to ``max_grip_force_N``, at the control rate.
    NaN/inf -> ``ValueError`` naming the field; Box values out of range are clipped and
    ``info["action_clipped"]`` is True; Discrete out of range -> ``ValueError``; the state
    is unchanged on error. :class:`RLActionWrapper` maps a float ``Box(-1, 1, (4,))``.

    ## Observation Space

    ``Box`` float32, from :mod:`cls_env.signals` (values clipped to the bounds; the
    position bounds are the profile's half travel + 10 mm, the force bounds
    ``max_grip_force_N`` + 50 N):

    {observation_table}

    ## Rewards

    At the end of each agent step (:class:`cls_env.tasks.RewardOptions`, docs/env.md)::

        r = -(w_h min((e/e_adq)^2, 4) + w_w min((e_w/s_w)^2, 4)
              + w_f (F_grip/F_max)^2 + w_q min((e_q/s_q)^2, 4))  [- penalty if terminated]

    ``e`` the height error, ``e_adq`` the task's adequate height tolerance, ``e_w`` the
    climb-rate error (scale ``s_w``, default ``e_adq`` per second), ``F_grip`` the grip force
    of the last control period and ``F_max = max_grip_force_N``, ``e_q`` the force-feel error
    outside the reference band (scale ``s_q`` = 2 N). Defaults ``w_h = 1``, the other weights
    0, so a step earns ``r`` in ``[-c, 0]``, ``c = 4 (w_h + w_w + w_q) + w_f`` (4 by default).
    With the termination penalty (default ``"remaining"``) the step that terminates after
    ``k`` steps earns ``-c (N - k + 1)``, the cap for itself and for every step left
    (``N = max_episode_steps``): a crash returns exactly what the worst flight from the step
    before would, so flying on never returns less than crashing, and every return lies in
    ``[-c N, 0]``.
    ``reward_options={"termination_penalty": 0.0}`` is the reward of v0 before the penalty.
    ``env.unwrapped.reward_threshold``: the return of "desired performance" for the task
    (measured; None for non-default reward, task options or ``agent_hz``).

    ## Info

    Every signal of the last control period (``cls_env.period.SIG``: positions, forces, the
    drive model's state, ``measurement_fresh``), the aircraft's height and climb rate, the
    reference height, ``action_clipped`` and ``termination_reason``; counts over **all** the
    step's control periods: ``stale_periods`` (periods without a fresh measurement),
    ``lost_periods`` (a request unanswered), ``retries``, ``stale_replies`` and
    ``link_alarms`` (with ``link_alarm``, the last message: a watchdog trip, a write refused
    by another owner) on CLS2Sim; with a force envelope ``envelope_force_limited``,
    ``envelope_slew_limited``, ``envelope_stop_band_cut``, ``envelope_estop_periods`` and
    ``emergency_stop``. With ``record=True`` the step that ends the episode adds
    ``fidelity``, the run's verdicts.

    ## Starting State

    The lever starts at a random position (uniform over 90 % of the travel, seeded) and the
    CLS initialises to the starting trim at 100 mm/s (BP = 0 for the first two samples).
    ``start="flight"``: the aircraft starts at the task's start height with the lever trim
    at ``starting_trim`` (fraction of travel; the default 0.5 is the hover trim, so it
    hovers; another value starts it climbing or descending); ``start="ground"``:
    on the ground, starting trim at the lower travel limit. The aircraft receives the
    starting trim for the first 2 s, then the measured lever position.

    ## Episode End

    Termination: the task's (ground contact once airborne, or height error beyond the
    crash bound, 20 ft). Truncation: the task's duration is flown, after
    ``env.unwrapped.max_episode_steps`` agent steps (at 100 Hz: hover 3600, vertical 2300,
    pirouette 4800, circuit 7787); the registration sets no ``TimeLimit`` of its own.

    ## Rendering

    ``render_mode="rgb_array"``: ``render()`` returns a 480 x 640 x 3 uint8 frame drawn with
    matplotlib's Agg canvas (no display needed, :mod:`cls_env.render`): the lever position
    against the trim anchor and the detent on the travel scale (mm), the grip force and the
    reference feel force as bars with their values (N), the height against the task's
    reference with its desired and adequate bands (ft), the FTR / PTR / out-of-detent /
    spring-released / trim-frozen lamps, and the time. ``render_mode="human"`` shows the
    same picture in a matplotlib window, updated every step and reset. ``render_fps`` is
    ``agent_hz``. ``gymnasium.wrappers.RecordVideo`` records ``rgb_array`` episodes where
    moviepy is installed (not a dependency).

    ## Arguments

    ``gym.make("CLSCollective-v0", profile="fly-by-wire", damping_setting=0.1,
    friction_N=1.0, start="flight", starting_trim=0.5, gust_intensity=0.772, task="hover",
    control_hz=1000, agent_hz=100, action_mode="force", max_grip_force_N=100.0,
    arm_mass_kg=2.0, arm_damping_Ns_per_m=15.0, arm_stiffness_N_per_m=300.0,
    render_mode=None, feel_spec=None, identified=None, cls_overrides=None,
    force_envelope="default", reward_options=None)``

    * ``profile``: ``"fly-by-wire"``, ``"nextgen"``, ``"classic"`` (paper Table 2) or a
      :class:`hardware.params.SpringProfile`.
    * ``damping_setting``: the CLS damping numerator/denominator ratio, 0.01 to 1.0 (not
      the control-theory damping ratio); damping = 0.01464 N s/mm / setting. Sent as the
      fraction with the smallest denominator up to 1000.
    * ``friction_N``: dynamic friction at the FRP, 0 to 10 N.
    * ``task``: ``"hover"``, ``"vertical"`` (vertical manoeuvre), ``"pirouette"``, ``"circuit"``;
      ``task_options`` go to :func:`cls_env.tasks.make_task` (e.g. ``{"variant": "ftr_held"}``).
    * ``reward_options``: ``{"height_weight": 1.0, "climb_rate_weight": 0.0, "effort_weight":
      0.0, "feel_weight": 0.0, "termination_penalty": "remaining", "climb_rate_scale_mps":
      None, "feel_scale_N": 2.0}`` (the defaults; see Rewards). An unknown key or a bad value
      is a ``ValueError`` naming it.
    * ``gust_intensity``: rms vertical gust (Dryden), m/s; default MIL-F-8785C light
      turbulence at low altitude, 0.1 × 15 kt = 0.772 m/s (:mod:`cls_env.gust`).
    * ``emulator_config``: a :class:`hardware.params.EmulatorConfig` for the emulated CLS
      (the unit under test).
    * ``cls_overrides``: ``{"feel.reference_mass_kg": 70, "faults.latency_ms": 120, ...}``,
      any field of the emulated CLS's configuration by its dotted path
      (:mod:`hardware.overrides`), applied after the profile is selected: how faults are
      put into the unit. A bad path or value is a ``ValueError`` naming it. Overrides never
      change the feel spec.
    * ``feel_spec``: the required feel, a :class:`cls_env.feel_spec.FeelSpec` or the path of
      a JSON/TOML spec file; default ``FeelSpec.nominal(profile, friction_N=friction_N)`` (the
      paper's nominal feel). Never derived from the unit under test.
    * ``identified``: ``cls-env identify --json`` output (a dict or a file path): adds the
      rendering-fidelity verdict against the identified parameters (paper Figure 22).
    * ``force_envelope``: an :class:`cls_env.envelope.EnvelopeParams` (maximum injected force,
      slew rate, a band at the stops), or None; ``"default"`` puts the default envelope on a
      backend that injects the pilot's force into hardware (CLS2Sim) and none on the
      emulator. ``env.unwrapped.emergency_stop()`` latches it (no injected force, no force
      offset) until ``clear_emergency_stop()``. Its counts are in ``info``.
    * ``backend_options``: for ``CLSCollectiveUDP-v0``, keyword arguments of
      :class:`hardware.cls2sim.client.Cls2SimBackend` (``host``, ``port``, ``message_id``,
      ``damping_ids``, ``calibration``, ...).
    * ``gravity_table``: ``(positions_m, forces_N)`` of a previous calibration
      (:func:`cls_env.host.estimate_gravity_table`); by default it is estimated from trim
      ramps on the backend at construction (about 20 s of ramps on real hardware).
    * ``backend``: ``"emulator"`` (default) or ``"udp"`` (what ``CLSCollectiveUDP-v0`` sets).
    * ``anti_gravity``: apply the drive model's anti-gravity offset while the spring is
      released (default True; off only to show why it is there).
    * ``record``: keep every control period's signals; ``env.unwrapped.recorded_arrays()``.
      With ``record=True`` the step that ends an episode carries ``info["fidelity"]``: the
      run's verdicts (:meth:`fidelity_metrics`: spec conformance, rendering fidelity if
      ``identified`` was given, vibration, the force source).
    * ``fused``: run the emulator's agent step in one compiled call (default for the
      emulator; ``False`` runs the same compiled pieces period by period from Python).

    ## Version History

    * v0: initial version; the termination penalty, ``reward_options``, the ``human`` render
      mode and ``render_fps = agent_hz`` came later in v0.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 100}

    def __init__(
        self,
        profile: str | SpringProfile = "fly-by-wire",
        damping_setting: float = 0.1,
        friction_N: float = 1.0,
        start: str = "flight",
        starting_trim: float = 0.5,
        gust_intensity: float = LIGHT_TURBULENCE_SIGMA_W_MPS,
        task: str = "hover",
        task_options: dict[str, Any] | None = None,
        control_hz: int = 1000,
        agent_hz: int = 100,
        action_mode: str = "force",
        max_grip_force_N: float = 100.0,
        arm_mass_kg: float = 2.0,
        arm_damping_Ns_per_m: float = 15.0,
        arm_stiffness_N_per_m: float = 300.0,
        render_mode: str | None = None,
        emulator_config: EmulatorConfig | None = None,
        backend: str = "emulator",
        backend_options: dict[str, Any] | None = None,
        anti_gravity: bool = True,
        gravity_table: tuple[Any, Any] | None = None,
        record: bool = False,
        fused: bool | None = None,
        cls_overrides: dict[str, Any] | None = None,
        feel_spec: FeelSpec | str | None = None,
        identified: dict[str, Any] | str | None = None,
        force_envelope: EnvelopeParams | None | str = "default",
        reward_options: dict[str, Any] | RewardOptions | None = None,
    ):
        super().__init__()
        self.profile = get_profile(profile)
        _check_range("damping_setting", damping_setting, 0.01, 1.0)
        _check_range("friction_N", friction_N, 0.0, 10.0)
        _check_range("starting_trim", starting_trim, 0.0, 1.0)
        _check_range("gust_intensity", gust_intensity, 0.0, 10.0)
        _check_range("max_grip_force_N", max_grip_force_N, 1.0, 1000.0)
        _check_range("arm_mass_kg", arm_mass_kg, 0.0, 20.0)
        _check_range("arm_damping_Ns_per_m", arm_damping_Ns_per_m, 0.0, 1000.0)
        _check_range("arm_stiffness_N_per_m", arm_stiffness_N_per_m, 1.0, 1e5)
        if start not in ("flight", "ground"):
            raise ValueError(f"start must be 'flight' or 'ground', got {start!r}")
        if task not in _TASKS:
            raise ValueError(f"task must be one of {sorted(_TASKS)}, got {task!r}")
        if action_mode not in ("force", "hand"):
            raise ValueError(f"action_mode must be 'force' or 'hand', got {action_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")
        if backend not in ("emulator", "udp"):
            raise ValueError(f"backend must be 'emulator' or 'udp', got {backend!r}")
        if not (isinstance(control_hz, int) and isinstance(agent_hz, int) and 0 < agent_hz <= control_hz):
            raise ValueError(
                f"control_hz and agent_hz must be positive integers, agent <= control; got "
                f"{control_hz!r}, {agent_hz!r}"
            )
        if control_hz % agent_hz:
            ok = [d for d in range(1, control_hz + 1) if control_hz % d == 0 and d <= 1000][-8:]
            raise ValueError(f"agent_hz must divide control_hz={control_hz}; valid values include {ok}")
        self.damping_setting = damping_setting
        self.damping_fraction = damping_fraction(damping_setting)
        self.friction_N = friction_N
        self.start = start
        self.starting_trim = starting_trim
        self.gust_intensity = gust_intensity
        self.task_name = task
        self.task = make_task(_TASKS[task], **(task_options or {}))
        self.control_hz, self.agent_hz = control_hz, agent_hz
        self.n_sub = control_hz // agent_hz
        self.metadata = {**type(self).metadata, "render_fps": agent_hz}
        #: agent steps of a whole episode: the env truncates at the task's duration
        self.max_episode_steps = self.task.episode_steps(agent_hz)
        self.reward_options = RewardOptions.from_mapping(reward_options)
        self._reward = StepReward(self.task, self.reward_options, self.max_episode_steps, max_grip_force_N)
        default_run = reward_options is None and not task_options and agent_hz == 100
        #: the return of "desired performance" (docs/env.md); None where it was not measured
        self.reward_threshold = DESIRED_RETURN[_TASKS[task]] if default_run else None
        self._renderer = None
        self.action_mode = action_mode
        self.max_grip_force_N = float(max_grip_force_N)
        self.arm = (float(arm_mass_kg), float(arm_damping_Ns_per_m), float(arm_stiffness_N_per_m))
        #: the arm as the compiled step takes it (cls_env.period.hand_force)
        self.arm_model = ArmModel(1 if action_mode == "hand" else 0, *self.arm, self.max_grip_force_N)
        self.render_mode = render_mode
        self.record = record
        self.backend_name = backend
        if fused and backend != "emulator":
            raise ValueError("fused=True needs backend='emulator'")
        if cls_overrides and backend != "emulator":
            raise ValueError("cls_overrides describe an emulated CLS; they need backend='emulator'")
        self.feel_spec = _load_spec(feel_spec, self.profile, friction_N)
        self.identified, self.identified_source = _load_identified(identified)
        if self.identified is not None:  # refuse a damping setting identification does not cover, now
            from .fidelity import identified_feel

            identified_feel(
                self.identified, self.feel_spec, damping_setting, friction_N / FeelParams().friction_N_per_unit,
                where=self.identified_source,
            )  # fmt: skip

        cfg = emulator_config if emulator_config is not None else EmulatorConfig()
        cfg = cfg.with_profile(self.profile)
        if cfg.rates.control_hz != control_hz:
            from hardware.params import RateParams

            r = cfg.rates
            cfg = replace(cfg, rates=RateParams(r.current_hz, r.loop_hz, control_hz))
        # the unit under test: overrides (faults) after the profile, never into the spec
        self.cls_overrides = dict(cls_overrides or {})
        cfg = apply_overrides(cfg, self.cls_overrides)
        self.emulator_config = cfg
        half = self.profile.half_travel_m
        self.half_travel_m = half
        self.gearing = Gearing.from_geometry(cfg.lever.frp_radius_m)
        self._warm = False  # the period-by-period pieces compiled (_warm_period_pieces)
        # one call site each, of fixed argument types: no per-call type dispatch (FastCall)
        self._fused_step = FastCall(fused_agent_step)
        self._hand_force = FastCall(hand_force)
        self._aircraft_period = FastCall(aircraft_period)
        if gravity_table is not None:
            gx, gG = (np.asarray(v, dtype=float) for v in gravity_table)
            if gx.ndim != 1 or gx.shape != gG.shape or gx.size < 2 or np.any(np.diff(gx) <= 0):
                raise ValueError(
                    "gravity_table must be (positions_m, forces_N): 1-D, equal lengths >= 2, "
                    "positions strictly increasing"
                )
        trim_frac = starting_trim if start == "flight" else 0.0
        self.starting_trim_m = (trim_frac - 0.5) * 2 * half
        drive = DriveParams(
            starting_trim_m=self.starting_trim_m,
            half_travel_m=half,
            control_period_s=1.0 / control_hz,
            anti_gravity=anti_gravity,
        )
        # what the host knows: the documented friction calibration of the CLS and the spec's
        # mass for its live reference signal -- never the unit's own configuration
        self.friction_N_per_unit = FeelParams().friction_N_per_unit
        settings = HostSettings(
            self.profile,
            damping_setting,
            friction_N,
            self.friction_N_per_unit,
            self.feel_spec.mass_kg,
            drive,
        )
        if backend == "emulator":
            compile_notice("the emulator", 15, ENV_KERNELS)  # one line, only on a cold cache
            self.backend = EmulatorBackend(cfg)
            if gravity_table is None:
                gx, gG = _gravity_table_for(cfg)
            self.force_source = "grip"  # the synthetic pilot's own force: an instrumented grip
        else:
            from hardware.cls2sim.client import Cls2SimBackend

            # compile the period's pieces before the first exchange: on a cold numba cache a
            # compile between two exchanges would pause the link and trip the CLS's watchdog
            _warm_period_pieces(self.gearing, settings, control_hz, gust_intensity, self.n_sub)
            self._warm = True
            opts = dict(backend_options or {})
            travel_rad = math.asin(half / cfg.lever.frp_radius_m)
            self.backend = Cls2SimBackend(travel_rad=travel_rad, control_period_s=1.0 / control_hz, **opts)
            if gravity_table is None:  # ~20 s of trim ramps on the hardware (paper Figure 8)
                gx, gG, _ = estimate_gravity_table(self.backend, self.gearing, half, seed=0)
            self.force_source = "injected"  # the pilot's force, realised by the force offset
        # the envelope bounds a force injected into hardware (a person may hold the grip); the
        # emulator's simulated hand is no person: off there unless asked for
        if isinstance(force_envelope, str) and force_envelope == "default":
            force_envelope = EnvelopeParams() if backend != "emulator" else None
        if force_envelope is not None and not isinstance(force_envelope, EnvelopeParams):
            raise ValueError(f"force_envelope must be an EnvelopeParams or None, got {force_envelope!r}")
        self.envelope = ForceEnvelope(force_envelope) if force_envelope is not None else None
        # the emulator runs the whole agent step in one compiled call; other backends (and an
        # emulator with delayed replies or an envelope) go through the same compiled pieces
        # period by period around their Python exchange
        can_fuse = (
            backend == "emulator" and getattr(self.backend, "supports_fused", True) and self.envelope is None
        )
        self.fused = can_fuse if fused is None else bool(fused)
        if self.fused and not can_fuse:
            raise ValueError(
                "fused=True needs backend='emulator' without a latency fault or a force envelope"
            )
        self.gravity_table = (gx, gG)
        # a fused env runs the host pieces only inlined in its kernel: its host does not
        # compile them on their own (ClsHost.warm)
        self.host = ClsHost(
            self.backend, self.gearing, settings, gx, gG, envelope=self.envelope, warm=not self.fused
        )
        self._closed = False
        self.heave = HeaveModel(HeaveParams(), 1.0 / control_hz)

        self._signals = observation_signals(half, self.max_grip_force_N)
        self._obs_index = observation_index(self._signals)
        lo, hi = bounds(self._signals)
        self.observation_space = spaces.Box(lo, hi, dtype=np.float32)
        hand_key = "grip_force" if action_mode == "force" else "hand_position"
        self._hand_key = hand_key
        self.action_space = spaces.Dict(
            {
                hand_key: spaces.Box(-1.0, 1.0, (1,), dtype=np.float32),
                "ftr": spaces.Discrete(2),
                "ptr": spaces.Discrete(2),
                "trim": spaces.Discrete(3),
            }
        )
        self._gust = None
        self._t = 0.0
        self._airborne = False
        self.recording: list[np.ndarray] = []
        self._last_info: dict[str, Any] = {}
        # the step's constant pieces, built once (docs/env.md, "Speed")
        self._emu = self.backend.kernel_bundle if self.fused else None
        self._host = self.host.kernel_bundle
        self._heave = self.heave.bundle
        self._rec = np.empty((self.n_sub, SIG.size))  # the step's periods when not recording
        self._buttons = TrimButtons(False, False, False, False)
        self._hand_scale = self.half_travel_m + self.max_grip_force_N / self.arm[2]
        self._t_end = self.task.duration_s - 1e-9
        self._fused_counts = {"stale_periods": 0, **dict.fromkeys(self.host.link_counts, 0)}
        self._n_obs = self._obs_index.size
        self._obs_low = self.observation_space.low
        self._obs_high = self.observation_space.high
        self._observe = FastCall(observe)
        # the task's reference height at the end of every agent step, evaluated once
        # (_reference_height: used where the step's time is the grid's, to the bit)
        dt = float(self._host.drive.params[DP.TS])
        grid = (np.arange(1, self.max_episode_steps + 2) * self.n_sub).astype(float) * dt
        self._href_t = grid.tolist()
        self._href_v = np.asarray(self.task.reference_height_m(grid), dtype=float).tolist()

    # ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if self._closed:
            raise RuntimeError("reset() after close(): make a new env")
        super().reset(seed=seed)
        self._step_counts = self._link_counts(None)
        rng = self.np_random
        x0 = float(rng.uniform(-0.9, 0.9)) * self.half_travel_m
        if options and "lever_position_m" in options:
            x0 = float(options["lever_position_m"])
            _check_range("lever_position_m", x0, -self.half_travel_m, self.half_travel_m)
        hw_seed = int(rng.integers(2**31))
        if not self.fused and not self._warm:
            _warm_period_pieces(self.gearing, self.host.settings, self.control_hz, self.gust_intensity, self.n_sub)
            self._warm = True
        sig = self.host.reset(seed=hw_seed, hinge_angle_rad=float(self.gearing.hinge_from_position(x0)))
        self._gust = GustGenerator(self.gust_intensity, rng, 1.0 / self.control_hz)
        if self.start == "flight":
            self.heave.reset(self.task.start_height_m, 0.0, self.starting_trim)
            self._airborne = True
        else:
            self.heave.reset(0.0, 0.0, 0.0)
            self._airborne = False
        self._t = 0.0
        self._k = 0
        self.recording = []
        self._buttons = TrimButtons(False, False, False, False)
        obs = self._observation(sig)
        info = self._info(sig, clipped=False, reason=None)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action):
        if self._closed:
            raise RuntimeError("step() after close(): make a new env")
        parsed = self._fast_action(action)
        grip, ftr, ptr, trim, clipped = parsed if parsed is not None else self._parse_action(action)
        n = self.n_sub
        host = self.host
        gust = self._gust.block(n)
        if self.action_mode == "hand":
            u_hand = grip * self._hand_scale  # hand position target, m
        else:
            u_hand = grip * self.max_grip_force_N  # grip force, N
        buttons = (ftr, ptr, trim == 1, trim == 2)
        if buttons != self._buttons:  # they change rarely: keep the bundle while they hold
            self._buttons = TrimButtons(*buttons)
        rec = np.empty((n, SIG.size)) if self.record else self._rec
        # both paths run the same compiled pieces (cls_env.period): the fused one in one
        # call, the other period by period around the backend's exchange
        if self.fused:
            nf, na = self.backend.take_noise(n)
            self._fused_step(
                self._emu, self._host, self._heave, Disturbances(nf, na, gust), self._buttons, self.arm_model,
                u_hand, rec,
            )  # fmt: skip
            host.sync_after_kernel()
            # no exchange ran: no link to count (every period's measurement is the emulator's own)
            self._step_counts = self._fused_counts
        else:
            host.reset_link_counts()
            if self.envelope is not None:
                self.envelope.reset_counts()
            sig = host.signal_vector
            for k in range(n):
                hand = float(self._hand_force(self.arm_model, u_hand, sig))
                sig = host.step_vector(ftr, ptr, buttons[2], buttons[3], hand)
                self._aircraft_period(self._heave, float(gust[k]), sig, rec[k])
            self._step_counts = self._link_counts(rec)
        if self.record:
            self.recording.append(rec)
        v = host.signal_vector
        t = self._t = float(v[SIG.time_s])
        h = float(v[SIG.aircraft_height_m])
        if h > 0.05:
            self._airborne = True
        k = self._k = self._k + 1
        href = self._reference_height(k, t)
        reason = self.task.termination_at(h, href) if self._airborne else None
        terminated = reason is not None
        truncated = (not terminated) and t >= self._t_end
        reward = self._reward(
            t, href, h, float(v[SIG.aircraft_climb_rate_mps]), float(v[SIG.grip_force_applied_N]),
            float(v[SIG.force_frp_filtered_N]), float(v[SIG.reference_force_N]),
            float(v[SIG.reference_force_band_N]), terminated, k,
        )  # fmt: skip
        obs = np.empty(self._n_obs, np.float32)
        self._observe(v, href, self._obs_index, self._obs_low, self._obs_high, obs)
        info = dict(zip(SIG.names, v.tolist(), strict=True))
        info["reference_height_m"] = href
        info["action_clipped"] = clipped
        info["termination_reason"] = reason
        info.update(self._step_counts)
        self._last_info = info
        if self.record and (terminated or truncated):
            info["fidelity"] = self.fidelity_metrics().as_json()
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def fidelity_metrics(self):
        """The verdicts on the run recorded since reset (:func:`cls_env.fidelity.evaluate_run`):
        spec conformance, rendering fidelity (with ``identified``), vibration, workload and the
        task's score. Needs ``record=True``."""
        from .fidelity import evaluate_run

        if not self.record:
            raise ValueError("fidelity_metrics needs an env made with record=True")
        rec = self.recorded_arrays()
        if rec["time_s"].size < 2:
            raise ValueError("nothing recorded yet: step the env first")
        return evaluate_run(
            rec, self.task, spec=self.feel_spec, damping_setting=self.damping_setting,
            gravity_table=self.gravity_table, agent_hz=self.agent_hz, force_source=self.force_source,
            identified=self.identified, friction_setting=self.friction_N / self.friction_N_per_unit,
            identified_source=self.identified_source,
        )  # fmt: skip

    # ------------------------------------------------------------------------------
    def _reference_height(self, k: int, t: float) -> float:
        """The task's reference height (m) at the end of agent step ``k`` (time ``t``)."""
        if k <= len(self._href_t) and self._href_t[k - 1] == t:
            return self._href_v[k - 1]
        return float(self.task.reference_height_m(t))

    def _fast_action(self, action):
        """``_parse_action`` for the common well-formed action (the grip as a float array of
        shape (1,), the buttons as ints), without numpy conversions; None sends any other
        action to ``_parse_action``, which accepts what it accepts and names what is wrong."""
        if type(action) is not dict or len(action) != 4:
            return None
        try:
            g, f, p, tr = action[self._hand_key], action["ftr"], action["ptr"], action["trim"]
        except KeyError:
            return None
        if type(g) is not np.ndarray or g.shape != (1,) or g.dtype.kind != "f":
            return None
        gv = float(g[0])
        if not math.isfinite(gv):
            return None
        ints = []
        for v, n in ((f, 2), (p, 2), (tr, 3)):
            if type(v) is int or isinstance(v, np.integer):
                iv = int(v)
                if 0 <= iv < n:
                    ints.append(iv)
                    continue
            return None
        clipped = not -1.0 <= gv <= 1.0
        return min(max(gv, -1.0), 1.0), ints[0] == 1, ints[1] == 1, ints[2], clipped

    def _parse_action(self, action):
        keys = sorted(self.action_space.spaces)
        if not isinstance(action, dict):
            raise ValueError(f"action must be a dict with keys {keys}, got {type(action).__name__}")
        missing = set(self.action_space.spaces) - set(action)
        if missing:
            raise ValueError(f"action is missing {sorted(missing)}; expected keys {keys}")
        extra = set(action) - set(self.action_space.spaces)
        if extra:
            raise ValueError(f"action has unknown keys {sorted(map(str, extra))}; expected keys {keys}")
        key = self._hand_key
        g = real_array(action[key], f"action[{key!r}]").reshape(-1)
        if g.size != 1:
            raise ValueError(f"action[{key!r}] must have shape (1,), got {np.shape(action[key])}")
        gv = float(g[0])
        if not math.isfinite(gv):
            raise ValueError(f"action[{key!r}] must be finite, got {gv!r}")
        clipped = not -1.0 <= gv <= 1.0
        gv = min(max(gv, -1.0), 1.0)
        out = []
        for name, n in (("ftr", 2), ("ptr", 2), ("trim", 3)):
            v = action[name]
            a = np.asarray(v)
            if a.dtype.kind not in "iubf" or a.size != 1:
                raise ValueError(f"action[{name!r}] must be an integer in 0..{n - 1}, got {v!r}")
            x = a.reshape(())
            if not (np.isfinite(x) and x == np.round(x) and 0 <= x < n):
                raise ValueError(f"action[{name!r}] must be an integer in 0..{n - 1}, got {v!r}")
            out.append(int(x))
        return gv, bool(out[0]), bool(out[1]), out[2], clipped

    def _observation(self, sig, href: float | None = None) -> np.ndarray:
        v = self.host.signal_vector
        v[SIG.aircraft_height_m] = self.heave.height_m
        v[SIG.aircraft_climb_rate_mps] = self.heave.climb_rate_mps
        if href is None:
            href = float(self.task.reference_height_m(sig["time_s"]))
        return build_observation(v, href, self._obs_index, self.observation_space)[0]

    def _link_counts(self, rec: np.ndarray | None) -> dict[str, Any]:
        """This step's link and envelope counts, over all of its control periods."""
        stale = 0 if rec is None else int(rec.shape[0] - np.count_nonzero(rec[:, SIG.measurement_fresh]))
        out: dict[str, Any] = {"stale_periods": stale}
        out.update(self.host.link_counts if rec is not None else dict.fromkeys(self.host.link_counts, 0))
        if out["link_alarms"]:
            out["link_alarm"] = str(getattr(self.backend, "last_alarm", "") or "")
        if self.envelope is not None:
            out.update(self.envelope.counts())
            out["emergency_stop"] = self.envelope.stopped
        return out

    def emergency_stop(self) -> None:
        """Latch the emergency stop of the force envelope: from the next period nothing is
        injected and the host commands no force offset (anti-gravity included) until
        :meth:`clear_emergency_stop`; ``reset`` does not clear it. Needs a force envelope (on by
        default for CLS2Sim hardware, ``force_envelope=EnvelopeParams()`` elsewhere)."""
        if self.envelope is None:
            raise ValueError("this env has no force envelope (force_envelope=None); nothing is injected")
        self.envelope.emergency_stop()

    def clear_emergency_stop(self) -> None:
        """Release the emergency stop; the injected force ramps back at the slew limit."""
        if self.envelope is not None:
            self.envelope.clear()

    def _info(self, sig, clipped, reason, href: float | None = None) -> dict[str, Any]:
        info = dict(sig)
        info["aircraft_height_m"] = self.heave.height_m
        info["aircraft_climb_rate_mps"] = self.heave.climb_rate_mps
        if href is None:
            href = float(self.task.reference_height_m(sig["time_s"]))
        info["reference_height_m"] = href
        info["action_clipped"] = clipped
        info["termination_reason"] = reason
        info.update(self._step_counts)
        self._last_info = info
        return info

    def recorded_arrays(self) -> dict[str, np.ndarray]:
        """Every control period since reset (``record=True``), by signal name."""
        if not self.recording:
            return {name: np.empty(0) for name in SIG.names}
        a = np.concatenate(self.recording)
        return {name: a[:, i].copy() for i, name in enumerate(SIG.names)}

    # ------------------------------------------------------------------------------
    def render(self):
        """The frame of the current state (``rgb_array``: ``(480, 640, 3)`` uint8), or show it
        in a matplotlib window (``human``); None without a render mode (class doc, Rendering)."""
        if self.render_mode is None:
            return None
        from .render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self, human=self.render_mode == "human")
        frame = self._renderer.draw(self.render_state())
        return frame if self.render_mode == "rgb_array" else None

    def render_state(self) -> dict[str, Any]:
        """What a frame shows, in SI units (:func:`cls_env.render.draw_state`)."""
        sig = self.host.signals
        task = self.task
        std = task.standard("height")
        return {
            "time_s": float(sig["time_s"]),
            "duration_s": float(task.duration_s),
            "task": self.task_name,
            "position_frp_m": float(sig["position_frp_m"]),
            "trim_position_frp_m": float(sig["trim_position_frp_m"]),
            "detent_half_width_m": float(self.profile.detent_half_width_m),
            "half_travel_m": float(self.half_travel_m),
            "grip_force_N": float(sig["grip_force_applied_N"]),
            "force_frp_N": float(sig["force_frp_N"]),
            "reference_force_N": float(sig["reference_force_N"]),
            "reference_force_band_N": float(sig["reference_force_band_N"]),
            "max_grip_force_N": self.max_grip_force_N,
            "height_m": float(self.heave.height_m),
            "climb_rate_mps": float(self.heave.climb_rate_mps),
            "reference_height_m": float(task.reference_height_m(sig["time_s"])),
            "desired_m": std.desired * FT_TO_M,
            "adequate_m": std.adequate * FT_TO_M,
            "crash_m": float(task.crash_height_error_m),
            "lamps": {
                "FTR": bool(sig["ftr_active"] > 0),
                "PTR": bool(sig["ptr_active"] > 0),
                "out of detent": bool(sig["out_of_detent"] > 0),
                "spring released": bool(sig["spring_released"] > 0),
                "trim frozen": bool(sig["trim_frozen"] > 0),
                "initialised": bool(sig["initialised"] > 0),
            },
        }

    def close(self):
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None
        if not getattr(self, "_closed", False):
            self._closed = True
            self.backend.close()


OBSERVATION_TABLE = markdown_table(observation_signals(0.05, 100.0))
CLSCollectiveEnv.__doc__ = CLSCollectiveEnv.__doc__.replace(
    "{observation_table}", OBSERVATION_TABLE.replace("\n", "\n    ")
)


#: catalogue names that are signal-vector slots under another name; two more are computed
#: from the task's reference height (index -1: the reference, -2: reference minus height)
_SIG_ALIAS = {"height_m": "aircraft_height_m", "climb_rate_mps": "aircraft_climb_rate_mps"}
_COMPUTED = {"reference_height_m": -1, "height_error_m": -2}


def _warm_period_pieces(gearing: Gearing, settings: HostSettings, control_hz: int, gust_sigma: float, n: int) -> None:
    """Compile what the period-by-period path calls (host loop, heave, gust) on a throwaway
    host with no backend: a cold numba cache then costs a pause before a link starts, never
    one between two exchanges with a CLS2Sim."""
    from types import SimpleNamespace

    dt = 1.0 / control_hz
    stub = SimpleNamespace(control_period_s=dt)  # no exchange ever runs on it
    ClsHost(stub, gearing, settings, np.array([-1.0, 1.0]), np.zeros(2)).warm_kernels()
    heave = HeaveModel(HeaveParams(), dt)
    heave.reset(0.0, 0.0, 0.5)
    heave.step(0.5, 0.0)
    sig = np.zeros(SIG.size)
    sig[SIG.collective_to_aircraft] = 0.5
    hand_force(ArmModel(1, 1.0, 1.0, 1.0, 1.0), 0.0, sig)
    aircraft_period(heave.bundle, 0.0, sig, np.zeros(SIG.size))
    GustGenerator(gust_sigma, np.random.default_rng(0), dt).block(n)


def observation_index(signals) -> np.ndarray:
    """Signal-vector slot of each observation signal of the catalogue, in order."""
    return np.array(
        [_COMPUTED.get(s.name, None) or SIG[_SIG_ALIAS.get(s.name, s.name)] for s in signals], dtype=np.int64
    )


_H = SIG.aircraft_height_m


@njit_noalloc(cache=True)
def observe(sig, href, index, low, high, out):
    """One env's observation into ``out`` (float32): :func:`build_observation` for one
    signal vector, in compiled code (the env's step)."""
    for j in range(index.shape[0]):
        i = index[j]
        if i == -1:
            x = np.float32(href)
        elif i == -2:
            x = np.float32(href - sig[_H])
        else:
            x = np.float32(sig[i])
        if x < low[j]:
            x = low[j]
        elif x > high[j]:
            x = high[j]
        out[j] = x


def build_observation(sig: np.ndarray, href, index: np.ndarray, space: spaces.Box) -> np.ndarray:
    """Observations of one or many signal vectors (rows) and reference heights, laid out
    by ``observation_index`` and clipped to the space (the env and the vector env both
    build theirs here)."""
    sig = np.atleast_2d(sig)
    href = np.atleast_1d(np.asarray(href, dtype=float))
    # one gather for the signal columns (the slots of the reference height and its error
    # take column 0 and are overwritten), no boolean masks
    obs = sig[:, np.maximum(index, 0)].astype(np.float32)
    for j in np.flatnonzero(index < 0):
        obs[:, j] = href if index[j] == -1 else href - sig[:, SIG.aircraft_height_m]
    return np.clip(obs, space.low, space.high, out=obs)


def _load_spec(spec, profile: SpringProfile, friction_N: float) -> FeelSpec:
    """The env's feel spec: given, read from a file, or the nominal one of the profile."""
    if spec is None:
        if profile.name not in ("fly-by-wire", "nextgen", "classic"):
            return FeelSpec.nominal(profile, friction_N=float(friction_N))
        return FeelSpec.nominal(profile.name, friction_N=float(friction_N))
    if isinstance(spec, FeelSpec):
        return spec
    if isinstance(spec, str) or hasattr(spec, "__fspath__"):
        return FeelSpec.load(spec)
    raise ValueError(f"feel_spec must be a FeelSpec or a spec file path, got {type(spec).__name__}")


def _load_identified(identified) -> tuple[dict[str, Any] | None, str]:
    """``identified``: a dict (``cls-env identify --json``) or a path to such a JSON file."""
    if identified is None:
        return None, ""
    if isinstance(identified, dict):
        return identified, "identification"
    if isinstance(identified, str) or hasattr(identified, "__fspath__"):
        import json
        from pathlib import Path

        p = Path(identified)
        try:
            data = json.loads(p.read_text())
        except OSError as exc:
            raise ValueError(f"cannot read identification {p}: {exc.strerror or exc}") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}: not the JSON of cls-env identify --json ({exc})") from None
        if not isinstance(data, dict) or "rows" not in data:
            raise ValueError(f"{p}: not the JSON of cls-env identify --json (no 'rows')")
        return data, str(p)
    raise ValueError(f"identified must be a dict or a JSON file path, got {type(identified).__name__}")


def real_array(value, name: str) -> np.ndarray:
    """``value`` as a float array if it holds real numbers only (ints or floats, not bools,
    complex numbers, strings or objects); a ValueError naming ``name`` otherwise."""
    a = np.asarray(value)
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be a real number (int or float), got {value!r}")
    return a.astype(float, copy=False)


def _check_range(name: str, value, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number in [{lo}, {hi}], got {value!r}")
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {value!r}")


class RLActionWrapper(gym.ActionWrapper):
    """Maps a float32 ``Box(-1, 1, (4,))`` to the canonical Dict action, for RL libraries:
    ``[force (or hand position), FTR if > 0, PTR if > 0, trim up above 1/3, down below -1/3]``."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)
        self._key = env.unwrapped._hand_key

    def action(self, act):
        a = real_array(act, "action").reshape(-1)
        if a.size != 4:
            raise ValueError(f"action must have 4 values, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        trim = 1 if a[3] > 1 / 3 else (2 if a[3] < -1 / 3 else 0)
        return {
            self._key: np.array([a[0]], np.float32),
            "ftr": int(a[1] > 0),
            "ptr": int(a[2] > 0),
            "trim": trim,
        }
