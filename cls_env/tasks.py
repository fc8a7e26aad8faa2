"""ADS-33E-PRF mission task elements flown on the collective: references, scoring, reward.

The four tasks of docs/parameters.md §5 — hover, vertical manoeuvre, pirouette and the paper's
circuit — are built from one configurable table, :data:`TASK_TABLE`, which keeps the units
the sources give (ft, kt, deg, s). :func:`make_task` converts to SI at that boundary; task
objects and every function here take and return SI (m, m/s, rad, s), except the scored
standards, whose values and margins are in the standard's own unit (ft, deg, s).

The pilot flies the collective only. The horizontal path and heading are flown by a scripted
autopilot; each task gives that trajectory (:meth:`horizontal_trajectory`) so that 3-D plots
as in the paper's Figures 18–21 can be drawn, and scoring accepts the horizontal and heading
errors when a caller has them.

Standards and grades
--------------------
Each standard has a desired and an adequate limit (ADS-33E-PRF, as quoted in docs/parameters.md §5;
secondary sources, hence configurable). A standard's ``value`` is compared with the limits:
desired if ``value ≤ desired``, adequate if ``value ≤ adequate``, else inadequate. Margins are
``limit − value`` (positive = inside) in the standard's unit. The overall performance is the
worst grade over the evaluated standards; a run that stops before the task's end (a crash or
other termination) is inadequate overall.

``height``, ``horizontal``, ``heading``
    value = the largest absolute error over the task's scored windows (ft, ft, deg).
``time`` (vertical manoeuvre)
    the time from the start of the climb until the aircraft is stabilised back at the start
    height: within the height tolerance of the final hold and staying there for
    ``stabilise_dwell_s`` (and until the record ends). Evaluated twice, with the desired
    height band against the desired time and with the adequate band against the adequate
    time; ``value`` is the desired-band time (∞ if never stabilised).
``time`` (pirouette)
    the circle time flown by the scripted autopilot (a task setting, not a pilot result).

Reward and termination (for the env)
------------------------------------
``reward(t, h, w) = −min((e / e_adq)², reward_cap)`` with ``e = h − h_ref(t)`` and ``e_adq``
the task's adequate height tolerance: 0 on the reference, −0.25 at the desired edge of the
±2/±4 ft hover standard, −1 at the adequate edge, bounded below by ``−reward_cap`` (4, i.e.
twice the adequate tolerance). ``termination(t, h, w)`` returns ``"ground_contact"`` if
``h ≤ 0`` (all four tasks are flown in the air), ``"height_error"`` if ``|e|`` exceeds the
task's crash bound (20 ft by default, chosen: five adequate tolerances of the hover), else
None; reaching ``duration_s`` is a truncation, the env's business. ``w`` is part of the
signature so that every task has the same protocol; these MTEs judge height only.

:meth:`reward` is the env's *tracking* term. The env's full step reward
(:class:`RewardOptions`, :class:`StepReward`) weights it with a climb-rate error, a
grip-force effort and a force-feel error term, and adds a termination penalty so that a
crash never pays (docs/env.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numba import njit

__all__ = [
    "FT_TO_M",
    "KT_TO_MPS",
    "TASK_TABLE",
    "Grade",
    "Standard",
    "StandardResult",
    "TaskScore",
    "Task",
    "HoverTask",
    "VerticalManoeuvreTask",
    "PirouetteTask",
    "CircuitTask",
    "make_task",
    "cosine_blend",
    "RewardOptions",
    "StepReward",
    "step_reward",
]

FT_TO_M = 0.3048
KT_TO_MPS = 1852.0 / 3600.0

ArrayLike = np.ndarray | float

#: One table for all mission task elements, in the sources' units (docs/parameters.md §5).
#: ``standards`` maps a quantity to (unit, desired, adequate). Geometry and timing marked
#: "chosen" in the comments are engineering choices where the sources give no number.
TASK_TABLE: dict[str, dict[str, Any]] = {
    "hover": {
        "height_ft": 10.0,  # chosen; ADS-33E-PRF hover: below 20 ft
        "entry_speed_kt": 8.0,  # ADS-33E-PRF: from 6-10 kt ground speed
        "deceleration_s": 6.0,  # chosen; flown by the scripted autopilot
        "hold_s": 30.0,  # ADS-33E-PRF: hold the stabilised hover 30 s
        "crash_height_error_ft": 20.0,  # chosen
        "standards": {
            "height": ("ft", 2.0, 4.0),
            "horizontal": ("ft", 3.0, 6.0),
            "heading": ("deg", 5.0, 10.0),
        },
    },
    "vertical_manoeuvre": {
        "height_ft": 15.0,  # ADS-33E-PRF: from a stabilised hover at ~15 ft
        "climb_ft": 25.0,  # ADS-33E-PRF: climb ~25 ft
        "initial_hold_s": 3.0,  # chosen
        "climb_s": 3.5,  # chosen; cosine-blended
        "top_hold_s": 3.0,  # chosen; "stabilise"
        "descent_s": 3.5,  # chosen; cosine-blended
        "final_hold_s": 10.0,  # chosen; covers the adequate time plus the dwell
        "settle_allowance_s": 1.0,  # chosen; holds are scored from 1 s after a transition
        "stabilise_dwell_s": 2.0,  # chosen; time in the band that counts as stabilised
        "crash_height_error_ft": 20.0,  # chosen
        "standards": {
            "height": ("ft", 2.0, 4.0),
            "heading": ("deg", 5.0, 10.0),
            "time": ("s", 13.0, 18.0),
        },
    },
    "pirouette": {
        "height_ft": 10.0,  # ADS-33E-PRF: ~10 ft
        "radius_ft": 100.0,  # ADS-33E-PRF: 100 ft circle
        "lead_in_s": 3.0,  # chosen; stabilised hover on the circle before starting
        "circle_s": 40.0,  # chosen; autopilot's time around the circle (desired 45 s)
        "final_hold_s": 5.0,  # chosen
        "variant": "against_spring",  # the paper's two cases: against_spring / ftr_held
        "crash_height_error_ft": 20.0,  # chosen
        "standards": {
            "horizontal": ("ft", 10.0, 15.0),
            "height": ("ft", 3.0, 4.0),
            "heading": ("deg", 10.0, 15.0),
            "time": ("s", 45.0, 60.0),
        },
    },
    "circuit": {
        "height_ft": 30.0,  # chosen; "low-level course at constant height"
        "length_ft": 1500.0,  # chosen; rounded-rectangle course
        "width_ft": 600.0,  # chosen
        "corner_radius_ft": 150.0,  # chosen
        "speed_kt": 30.0,  # chosen
        "crash_height_error_ft": 20.0,  # chosen
        "standards": {"height": ("ft", 3.0, 6.0)},
    },
}

_UNITS = {"height": "ft", "horizontal": "ft", "heading": "deg", "time": "s"}
_INSTANTANEOUS = ("height", "horizontal", "heading")


class Grade(IntEnum):
    """ADS-33E-PRF performance level; a larger value is worse, so ``max`` is the worst."""

    DESIRED = 0
    ADEQUATE = 1
    INADEQUATE = 2


@dataclass(frozen=True)
class Standard:
    """One performance standard, limits in the source's unit.

    Attributes
    ----------
    quantity : str
        ``"height"``, ``"horizontal"``, ``"heading"`` or ``"time"``.
    unit : str
        ``"ft"``, ``"deg"`` or ``"s"``, matching the quantity.
    desired, adequate : float
        Limits, ``0 < desired ≤ adequate``.
    """

    quantity: str
    unit: str
    desired: float
    adequate: float

    def __post_init__(self) -> None:
        if self.quantity not in _UNITS:
            raise ValueError(f"unknown standard quantity {self.quantity!r}; expected one of {list(_UNITS)}")
        if self.unit != _UNITS[self.quantity]:
            raise ValueError(
                f"standard {self.quantity!r} must be in {_UNITS[self.quantity]!r}, got {self.unit!r}"
            )
        d, a = float(self.desired), float(self.adequate)
        if not (math.isfinite(d) and math.isfinite(a) and 0.0 < d <= a):
            raise ValueError(
                f"standard {self.quantity!r}: need 0 < desired <= adequate, got "
                f"desired={self.desired!r}, adequate={self.adequate!r}"
            )

    def grade(self, value: float, value_adequate: float | None = None) -> Grade:
        """Grade ``value`` (and ``value_adequate`` against the adequate limit, if given)."""
        va = value if value_adequate is None else value_adequate
        if value <= self.desired:
            return Grade.DESIRED
        if va <= self.adequate:
            return Grade.ADEQUATE
        return Grade.INADEQUATE


@dataclass(frozen=True)
class StandardResult:
    """A scored standard. Values and margins are in ``unit``; margin > 0 means inside."""

    quantity: str
    unit: str
    value: float
    desired_limit: float
    adequate_limit: float
    desired_margin: float
    adequate_margin: float
    grade: Grade
    time_outside_desired_s: float


@dataclass(frozen=True)
class TaskScore:
    """Score of a recorded run.

    Attributes
    ----------
    task : str
    standards : dict[str, StandardResult]
        The evaluated standards, by quantity.
    not_evaluated : tuple[str, ...]
        Standards of the task without data in the record (e.g. no heading error given).
    overall : Grade
        Worst grade over ``standards``; inadequate if the run is incomplete.
    complete : bool
        True if the record reaches the task's duration.
    time_outside_desired_s : float
        Time in the scored windows during which any instantaneous standard was outside its
        desired limit [s].
    """

    task: str
    standards: dict[str, StandardResult]
    not_evaluated: tuple[str, ...]
    overall: Grade
    complete: bool
    time_outside_desired_s: float


@runtime_checkable
class Task(Protocol):
    """What the env and the pilots need from a mission task element."""

    name: str
    duration_s: float
    start_height_m: float

    def reference_height_m(self, t_s: ArrayLike) -> ArrayLike: ...

    def horizontal_trajectory(self, t_s: ArrayLike) -> tuple[ArrayLike, ArrayLike, ArrayLike]: ...

    def reward(self, t_s: float, height_m: float, climb_rate_mps: float) -> float: ...

    def termination(self, t_s: float, height_m: float, climb_rate_mps: float) -> str | None: ...

    def termination_at(self, height_m: float, reference_m: float) -> str | None: ...

    def score(
        self,
        t_s: np.ndarray,
        height_m: np.ndarray,
        horizontal_error_m: np.ndarray | None = None,
        heading_error_rad: np.ndarray | None = None,
    ) -> TaskScore: ...


def cosine_blend(s: ArrayLike) -> ArrayLike:
    """Smooth 0 → 1 blend (1 − cos πs)/2 for s in [0, 1], clipped outside.

    Continuous with its first derivative (zero rate at both ends), so the reference height
    has no rate steps.
    """
    x = np.clip(s, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(math.pi * x))


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} = {value!r} must be finite and > 0")
    return v


def _non_negative(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} = {value!r} must be finite and >= 0")
    return v


def _as_output(t: ArrayLike, values: np.ndarray) -> ArrayLike:
    return float(values) if np.ndim(t) == 0 else values


@dataclass(frozen=True, kw_only=True)
class _MissionTaskElement:
    """Shared reward, termination and scoring; subclasses define the geometry."""

    standards: tuple[Standard, ...]
    crash_height_error_m: float
    reward_cap: float = 4.0

    name = "task"

    def __post_init__(self) -> None:
        _positive("crash_height_error_m", self.crash_height_error_m)
        _positive("reward_cap", self.reward_cap)
        quantities = [s.quantity for s in self.standards]
        if len(set(quantities)) != len(quantities):
            raise ValueError(f"duplicate standards in {quantities}")
        if "height" not in quantities:
            raise ValueError("every collective task needs a 'height' standard")

    # Subclass interface ---------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        raise NotImplementedError

    @property
    def start_height_m(self) -> float:
        return float(self.reference_height_m(0.0))

    def reference_height_m(self, t_s: ArrayLike) -> ArrayLike:
        raise NotImplementedError

    def reference_climb_rate_mps(self, t_s: ArrayLike) -> ArrayLike:
        """The reference height's rate [m/s] (0 for the constant-height tasks)."""
        t = np.asarray(t_s, dtype=float)
        return _as_output(t_s, np.zeros(t.shape))

    def horizontal_trajectory(self, t_s: ArrayLike) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
        raise NotImplementedError

    def episode_steps(self, agent_hz: int) -> int:
        """Agent steps of a whole episode: the first step whose time reaches ``duration_s``
        (the env truncates there)."""
        return int(math.ceil(self.duration_s * agent_hz - 1e-6))

    def scored_windows_s(self) -> tuple[tuple[float, float], ...]:
        """Time windows [s] in which the instantaneous standards apply (whole run here)."""
        return ((0.0, self.duration_s),)

    # Shared behaviour -----------------------------------------------------------------
    def standard(self, quantity: str) -> Standard:
        """The standard for ``quantity``."""
        for s in self.standards:
            if s.quantity == quantity:
                return s
        raise ValueError(
            f"task {self.name!r} has no {quantity!r} standard; it has {[s.quantity for s in self.standards]}"
        )

    @property
    def adequate_height_error_m(self) -> float:
        """Adequate height tolerance [m] (the reward's normalisation)."""
        return self.standard("height").adequate * FT_TO_M

    def reward_array(self, t_s: ArrayLike, height_m: ArrayLike) -> np.ndarray:
        """:meth:`reward` for arrays of times and heights (one env each, or a history)."""
        e = np.asarray(height_m, dtype=float) - np.asarray(self.reference_height_m(t_s), dtype=float)
        e = e / self.adequate_height_error_m
        return -np.minimum(e * e, self.reward_cap)

    def termination_array(self, t_s: ArrayLike, height_m: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`termination` for arrays: ``(ground_contact, height_error)`` flags."""
        h = np.asarray(height_m, dtype=float)
        ground = h <= 0.0
        high = ~ground & (
            np.abs(h - np.asarray(self.reference_height_m(t_s), dtype=float)) > self.crash_height_error_m
        )
        return ground, high

    def reward(self, t_s: float, height_m: float, climb_rate_mps: float) -> float:
        """Per-step reward, −min((e/e_adq)², reward_cap), in [−reward_cap, 0] (module doc)."""
        return float(self.reward_array(float(t_s), float(height_m)))

    def termination(self, t_s: float, height_m: float, climb_rate_mps: float) -> str | None:
        """Reason to end the episode now, or None (module doc)."""
        return self.termination_at(float(height_m), float(self.reference_height_m(float(t_s))))

    def termination_at(self, height_m: float, reference_m: float) -> str | None:
        """:meth:`termination` for a height and the reference height at that time (floats;
        :meth:`termination_array`'s rule): ``"ground_contact"`` at or below the ground,
        ``"height_error"`` beyond the crash bound, else None."""
        if height_m <= 0.0:
            return "ground_contact"
        if abs(height_m - reference_m) > self.crash_height_error_m:
            return "height_error"
        return None

    def terminated(self, t_s: float, height_m: float, climb_rate_mps: float) -> bool:
        """True if :meth:`termination` gives a reason."""
        return self.termination(t_s, height_m, climb_rate_mps) is not None

    def score(
        self,
        t_s: np.ndarray,
        height_m: np.ndarray,
        horizontal_error_m: np.ndarray | None = None,
        heading_error_rad: np.ndarray | None = None,
    ) -> TaskScore:
        """Score a recorded run against the task's standards (module doc).

        Parameters
        ----------
        t_s : ndarray, shape (n,)
            Sample times [s] from the task start, strictly increasing, n ≥ 2.
        height_m : ndarray, shape (n,)
            Height above ground [m].
        horizontal_error_m : ndarray, shape (n,), optional
            Horizontal distance from the reference track [m] (hover: from the hover point;
            pirouette: radial deviation from the circle).
        heading_error_rad : ndarray, shape (n,), optional
            Heading error [rad], wrapped or not (it is wrapped to (−π, π]).

        Returns
        -------
        TaskScore
        """
        t = np.asarray(t_s, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"t_s must be 1-D with at least 2 samples, got shape {t.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0.0)):
            raise ValueError("t_s must be finite and strictly increasing")
        signals: dict[str, np.ndarray] = {}
        h = self._signal("height_m", height_m, t.size)
        signals["height"] = np.abs(h - np.asarray(self.reference_height_m(t))) / FT_TO_M
        if horizontal_error_m is not None:
            he = self._signal("horizontal_error_m", horizontal_error_m, t.size)
            signals["horizontal"] = np.abs(he) / FT_TO_M
        if heading_error_rad is not None:
            psi = self._signal("heading_error_rad", heading_error_rad, t.size)
            signals["heading"] = np.degrees(np.abs(np.angle(np.exp(1j * psi))))

        # Left-point rule: sample i stands for [t_i, t_{i+1}); the last for one more interval.
        durations = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
        in_window = np.zeros(t.size, dtype=bool)
        for lo, hi in self.scored_windows_s():
            in_window |= (t >= lo) & (t <= hi)

        results: dict[str, StandardResult] = {}
        not_evaluated: list[str] = []
        outside_any = np.zeros(t.size, dtype=bool)
        for std in self.standards:
            if std.quantity == "time":
                results["time"] = self._score_time(std, t, h)
                continue
            if std.quantity not in signals:
                not_evaluated.append(std.quantity)
                continue
            err = signals[std.quantity][in_window]
            value = float(np.max(err)) if err.size else 0.0
            outside = in_window & (signals[std.quantity] > std.desired)
            outside_any |= outside
            results[std.quantity] = StandardResult(
                quantity=std.quantity,
                unit=std.unit,
                value=value,
                desired_limit=std.desired,
                adequate_limit=std.adequate,
                desired_margin=std.desired - value,
                adequate_margin=std.adequate - value,
                grade=std.grade(value),
                time_outside_desired_s=float(np.sum(durations[outside])),
            )
        # Half a sample of slack: a record sampled at dt may end at duration − dt/2.
        complete = bool(t[-1] >= self.duration_s - 0.5 * float(np.median(np.diff(t))))
        overall = max((r.grade for r in results.values()), default=Grade.DESIRED)
        if not complete:
            overall = Grade.INADEQUATE
        return TaskScore(
            task=self.name,
            standards=results,
            not_evaluated=tuple(not_evaluated),
            overall=overall,
            complete=complete,
            time_outside_desired_s=float(np.sum(durations[outside_any])),
        )

    def _score_time(self, std: Standard, t: np.ndarray, h: np.ndarray) -> StandardResult:
        raise ValueError(f"task {self.name!r} has no way to score a 'time' standard")

    @staticmethod
    def _signal(name: str, values: np.ndarray, n: int) -> np.ndarray:
        x = np.asarray(values, dtype=float)
        if x.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},) like t_s, got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} contains non-finite values")
        return x


@dataclass(frozen=True, kw_only=True)
class HoverTask(_MissionTaskElement):
    """Hover MTE: decelerate from ``entry_speed_mps`` to a hover point, then hold.

    The deceleration is horizontal and flown by the scripted autopilot along +x (north),
    ending over the origin; heading is 0 (north). The height reference is constant; the
    instantaneous standards apply over the hold.
    """

    height_m: float
    entry_speed_mps: float
    deceleration_s: float
    hold_s: float

    name = "hover"

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive("height_m", self.height_m)
        _non_negative("entry_speed_mps", self.entry_speed_mps)
        _positive("deceleration_s", self.deceleration_s)
        _positive("hold_s", self.hold_s)

    @property
    def duration_s(self) -> float:
        return self.deceleration_s + self.hold_s

    def reference_height_m(self, t_s: ArrayLike) -> ArrayLike:
        t = np.asarray(t_s, dtype=float)
        return _as_output(t_s, np.full(t.shape, self.height_m))

    def horizontal_trajectory(self, t_s: ArrayLike) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
        """(x north [m], y east [m], heading [rad]); speed V₀(1 + cos πt/T)/2 to a stop."""
        t = np.asarray(t_s, dtype=float)
        td = self.deceleration_s
        v0 = self.entry_speed_mps
        s = np.clip(t, 0.0, td)
        x = 0.5 * v0 * (s + td / math.pi * np.sin(math.pi * s / td)) - 0.5 * v0 * td
        zero = np.zeros(t.shape)
        return _as_output(t_s, x), _as_output(t_s, zero), _as_output(t_s, zero.copy())

    def scored_windows_s(self) -> tuple[tuple[float, float], ...]:
        return ((self.deceleration_s, self.duration_s),)


@dataclass(frozen=True, kw_only=True)
class VerticalManoeuvreTask(_MissionTaskElement):
    """Vertical manoeuvre MTE: hold, climb ``climb_m``, hold, descend back, hold.

    Transitions are cosine-blended (:func:`cosine_blend`). Height is scored in the holds,
    from ``settle_allowance_s`` after each transition; the time standard is described in the
    module docstring. The aircraft stays over the origin, heading north.
    """

    height_m: float
    climb_m: float
    initial_hold_s: float
    climb_s: float
    top_hold_s: float
    descent_s: float
    final_hold_s: float
    settle_allowance_s: float
    stabilise_dwell_s: float

    name = "vertical_manoeuvre"

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive("height_m", self.height_m)
        _positive("climb_m", self.climb_m)
        for n in ("initial_hold_s", "top_hold_s", "settle_allowance_s", "stabilise_dwell_s"):
            _non_negative(n, getattr(self, n))
        for n in ("climb_s", "descent_s", "final_hold_s"):
            _positive(n, getattr(self, n))
        if self.settle_allowance_s >= min(self.top_hold_s, self.final_hold_s):
            raise ValueError(
                f"settle_allowance_s = {self.settle_allowance_s} leaves no scored part of a "
                f"hold (top {self.top_hold_s} s, final {self.final_hold_s} s)"
            )

    @property
    def climb_start_s(self) -> float:
        """Start of the climb [s], the origin of the time standard."""
        return self.initial_hold_s

    @property
    def descent_end_s(self) -> float:
        """End of the reference descent [s]."""
        return self.initial_hold_s + self.climb_s + self.top_hold_s + self.descent_s

    @property
    def duration_s(self) -> float:
        return self.descent_end_s + self.final_hold_s

    def reference_height_m(self, t_s: ArrayLike) -> ArrayLike:
        t = np.asarray(t_s, dtype=float)
        t_up = self.initial_hold_s
        t_down = t_up + self.climb_s + self.top_hold_s
        up = cosine_blend((t - t_up) / self.climb_s)
        down = cosine_blend((t - t_down) / self.descent_s)
        return _as_output(t_s, self.height_m + self.climb_m * (up - down))

    def reference_climb_rate_mps(self, t_s: ArrayLike) -> ArrayLike:
        """d/dt of :meth:`reference_height_m` [m/s]: the cosine blends' rates."""
        t = np.asarray(t_s, dtype=float)
        t_up = self.initial_hold_s
        t_down = t_up + self.climb_s + self.top_hold_s

        def rate(s: np.ndarray, T: float) -> np.ndarray:
            inside = (s > 0.0) & (s < 1.0)
            return np.where(inside, 0.5 * math.pi / T * np.sin(math.pi * np.clip(s, 0.0, 1.0)), 0.0)

        up = rate((t - t_up) / self.climb_s, self.climb_s)
        down = rate((t - t_down) / self.descent_s, self.descent_s)
        return _as_output(t_s, self.climb_m * (up - down))

    def horizontal_trajectory(self, t_s: ArrayLike) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
        """(x north [m], y east [m], heading [rad]): stationary over the origin."""
        zero = np.zeros(np.shape(t_s))
        return _as_output(t_s, zero), _as_output(t_s, zero.copy()), _as_output(t_s, zero.copy())

    def scored_windows_s(self) -> tuple[tuple[float, float], ...]:
        top_start = self.initial_hold_s + self.climb_s
        allowance = self.settle_allowance_s
        return (
            (0.0, self.initial_hold_s),
            (top_start + allowance, top_start + self.top_hold_s),
            (self.descent_end_s + allowance, self.duration_s),
        )

    def completion_time_s(self, t_s: np.ndarray, height_m: np.ndarray, band_ft: float) -> float:
        """Time from the climb start until stabilised within ±``band_ft`` of the start height.

        The aircraft must first have reached the top (within ±``band_ft`` of the top height);
        from the first such instant, the completion instant is the one after which the height
        stays inside the band of the start height until the end of the record, for at least
        ``stabilise_dwell_s``. ∞ if the top is never reached or the aircraft never stabilises.
        """
        t = np.asarray(t_s, dtype=float)
        h = np.asarray(height_m, dtype=float)
        band = band_ft * FT_TO_M
        reached = np.flatnonzero(np.abs(h - (self.height_m + self.climb_m)) <= band)
        if reached.size == 0:
            return math.inf
        i0 = int(reached[0])
        outside = np.flatnonzero(np.abs(h[i0:] - self.height_m) > band)
        j = i0 + int(outside[-1]) + 1 if outside.size else i0
        if j >= t.size or t[-1] - t[j] < self.stabilise_dwell_s:
            return math.inf
        return float(t[j] - self.climb_start_s)

    def _score_time(self, std: Standard, t: np.ndarray, h: np.ndarray) -> StandardResult:
        band = self.standard("height")
        t_des = self.completion_time_s(t, h, band.desired)
        t_adq = self.completion_time_s(t, h, band.adequate)
        return StandardResult(
            quantity="time",
            unit="s",
            value=t_des,
            desired_limit=std.desired,
            adequate_limit=std.adequate,
            desired_margin=std.desired - t_des,
            adequate_margin=std.adequate - t_adq,
            grade=std.grade(t_des, t_adq),
            time_outside_desired_s=math.nan,
        )


@dataclass(frozen=True, kw_only=True)
class PirouetteTask(_MissionTaskElement):
    """Pirouette MTE: lateral translation once around a circle, nose on the centre.

    The autopilot starts on the circle at (x, y) = (R, 0) relative to the centre at the
    origin (x north, y east), waits ``lead_in_s``, goes once around clockwise seen from above
    (north → east → south, angle φ = 2π·cosine_blend over ``circle_s`` so that it starts and
    stops smoothly) and holds ``final_hold_s``. Heading points
    at the centre. ``variant`` tells the pilot how to fly the collective: ``"against_spring"``
    or ``"ftr_held"`` (the paper's two recorded cases); the task itself is the same.
    """

    height_m: float
    radius_m: float
    lead_in_s: float
    circle_s: float
    final_hold_s: float
    variant: Literal["against_spring", "ftr_held"] = "against_spring"

    name = "pirouette"

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive("height_m", self.height_m)
        _positive("radius_m", self.radius_m)
        _non_negative("lead_in_s", self.lead_in_s)
        _positive("circle_s", self.circle_s)
        _non_negative("final_hold_s", self.final_hold_s)
        if self.variant not in ("against_spring", "ftr_held"):
            raise ValueError(f"variant = {self.variant!r}; expected 'against_spring' or 'ftr_held'")

    @property
    def duration_s(self) -> float:
        return self.lead_in_s + self.circle_s + self.final_hold_s

    def reference_height_m(self, t_s: ArrayLike) -> ArrayLike:
        t = np.asarray(t_s, dtype=float)
        return _as_output(t_s, np.full(t.shape, self.height_m))

    def horizontal_trajectory(self, t_s: ArrayLike) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
        """(x north [m], y east [m], heading [rad] from north, towards east positive)."""
        t = np.asarray(t_s, dtype=float)
        phi = 2.0 * math.pi * cosine_blend((t - self.lead_in_s) / self.circle_s)
        x = self.radius_m * np.cos(phi)
        y = self.radius_m * np.sin(phi)
        heading = np.arctan2(-y, -x)
        return _as_output(t_s, x), _as_output(t_s, y), _as_output(t_s, heading)

    def _score_time(self, std: Standard, t: np.ndarray, h: np.ndarray) -> StandardResult:
        value = self.circle_s
        return StandardResult(
            quantity="time",
            unit="s",
            value=value,
            desired_limit=std.desired,
            adequate_limit=std.adequate,
            desired_margin=std.desired - value,
            adequate_margin=std.adequate - value,
            grade=std.grade(value),
            time_outside_desired_s=math.nan,
        )


@dataclass(frozen=True, kw_only=True)
class CircuitTask(_MissionTaskElement):
    """Circuit: one lap of a rounded-rectangle course at constant height and ground speed.

    The course is ``length_m`` (along x, north) by ``width_m`` (along y, east) with corners of
    ``corner_radius_m``, centred on the origin, flown anticlockwise seen from above (left
    turns: north along the east side, west along the north side, …) starting at the middle of
    the east side, heading along the track. The aircraft is at speed at t = 0 (a circuit is
    entered in forward flight).
    """

    height_m: float
    length_m: float
    width_m: float
    corner_radius_m: float
    speed_mps: float

    name = "circuit"

    def __post_init__(self) -> None:
        super().__post_init__()
        for n in ("height_m", "length_m", "width_m", "corner_radius_m", "speed_mps"):
            _positive(n, getattr(self, n))
        if 2.0 * self.corner_radius_m > min(self.length_m, self.width_m):
            raise ValueError(
                f"corner_radius_m = {self.corner_radius_m} is too large for a "
                f"{self.length_m} x {self.width_m} m course (need 2 r <= the shorter side)"
            )

    @property
    def perimeter_m(self) -> float:
        """Course length [m]."""
        r = self.corner_radius_m
        return 2.0 * (self.length_m - 2 * r) + 2.0 * (self.width_m - 2 * r) + 2 * math.pi * r

    @property
    def duration_s(self) -> float:
        return self.perimeter_m / self.speed_mps

    def reference_height_m(self, t_s: ArrayLike) -> ArrayLike:
        t = np.asarray(t_s, dtype=float)
        return _as_output(t_s, np.full(t.shape, self.height_m))

    def horizontal_trajectory(self, t_s: ArrayLike) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
        """(x north [m], y east [m], heading [rad]) along the course at constant speed."""
        t = np.asarray(t_s, dtype=float)
        s = np.mod(np.clip(t, 0.0, self.duration_s) * self.speed_mps, self.perimeter_m)
        s = np.where(t >= self.duration_s, 0.0, s)
        r = self.corner_radius_m
        a = 0.5 * self.length_m - r  # half straight along x
        b = 0.5 * self.width_m - r  # half straight along y
        # Segments, travelled in order from (x=0, y=+W/2) heading north (0 rad), turning left:
        # ½ east side, NE corner, north side, NW corner, west side, SW corner, south side,
        # SE corner, ½ east side. Each: (length, start x, start y, start heading, curvature).
        quarter = 0.5 * math.pi * r
        segs = [
            (a, 0.0, b + r, 0.0, 0.0),
            (quarter, a, b + r, 0.0, -1.0 / r),
            (2 * b, a + r, b, -0.5 * math.pi, 0.0),
            (quarter, a + r, -b, -0.5 * math.pi, -1.0 / r),
            (2 * a, a, -b - r, -math.pi, 0.0),
            (quarter, -a, -b - r, -math.pi, -1.0 / r),
            (2 * b, -a - r, -b, 0.5 * math.pi, 0.0),
            (quarter, -a - r, b, 0.5 * math.pi, -1.0 / r),
            (a, -a, b + r, 0.0, 0.0),
        ]
        x = np.empty(t.shape)
        y = np.empty(t.shape)
        psi = np.empty(t.shape)
        start = 0.0
        done = np.zeros(t.shape, dtype=bool)
        for length, x0, y0, psi0, kappa in segs:
            m = (~done) & (s <= start + length)
            ds = s[m] - start
            if kappa == 0.0:
                x[m] = x0 + ds * math.cos(psi0)
                y[m] = y0 + ds * math.sin(psi0)
                psi[m] = psi0
            else:
                dpsi = kappa * ds
                x[m] = x0 + (np.sin(psi0 + dpsi) - math.sin(psi0)) / kappa
                y[m] = y0 - (np.cos(psi0 + dpsi) - math.cos(psi0)) / kappa
                psi[m] = psi0 + dpsi
            done |= m
            start += length
        psi = np.angle(np.exp(1j * psi))
        return _as_output(t_s, x), _as_output(t_s, y), _as_output(t_s, psi)


_TASK_CLASSES = {
    "hover": HoverTask,
    "vertical_manoeuvre": VerticalManoeuvreTask,
    "pirouette": PirouetteTask,
    "circuit": CircuitTask,
}


def _standards_from(entry: Mapping[str, tuple[str, float, float]]) -> tuple[Standard, ...]:
    return tuple(Standard(q, u, d, a) for q, (u, d, a) in entry.items())


def make_task(
    name: str, table: Mapping[str, Mapping[str, Any]] | None = None, **overrides: Any
) -> _MissionTaskElement:
    """Build a task from the table, converting its feet and knots to SI.

    Parameters
    ----------
    name : str
        ``"hover"``, ``"vertical_manoeuvre"``, ``"pirouette"`` or ``"circuit"``.
    table : mapping, optional
        A table shaped like :data:`TASK_TABLE` (the default).
    **overrides
        Entries of the task's table row to replace, in the table's units
        (e.g. ``height_ft=12.0``, ``variant="ftr_held"``, ``standards={...}``).

    Returns
    -------
    Task
    """
    tab = TASK_TABLE if table is None else table
    if name not in _TASK_CLASSES or name not in tab:
        raise ValueError(f"unknown task {name!r}; expected one of {sorted(_TASK_CLASSES)}")
    row = dict(tab[name])
    unknown = set(overrides) - set(row)
    if unknown:
        raise ValueError(f"unknown entries {sorted(unknown)} for task {name!r}; it has {sorted(row)}")
    row.update(overrides)
    common = {
        "standards": _standards_from(row.pop("standards")),
        "crash_height_error_m": row.pop("crash_height_error_ft") * FT_TO_M,
    }
    kwargs: dict[str, Any] = {}
    for key, value in row.items():
        if key.endswith("_ft"):
            kwargs[key[:-3] + "_m"] = float(value) * FT_TO_M
        elif key.endswith("_kt"):
            kwargs[key[:-3] + "_mps"] = float(value) * KT_TO_MPS
        else:
            kwargs[key] = value
    return _TASK_CLASSES[name](**common, **kwargs)


# ---------------------------------------------------------------------------------------
#: weights and settings of the env's step reward, with their defaults (docs/env.md)
REWARD_DEFAULTS: dict[str, Any] = {
    "height_weight": 1.0,
    "climb_rate_weight": 0.0,
    "effort_weight": 0.0,
    "feel_weight": 0.0,
    "termination_penalty": "remaining",
    "climb_rate_scale_mps": None,
    "feel_scale_N": 2.0,
}


@dataclass(frozen=True)
class RewardOptions:
    """The env's step reward (``reward_options`` of ``CLSCollective-v0``; docs/env.md).

    Per step ``r = -(w_h T_h + w_w T_w + w_f T_f + w_q T_q)``, each term in ``[0, cap]``
    (the effort in ``[0, 1]``), so ``r`` is in ``[-c, 0]`` with the per-step cap
    ``c = (w_h + w_w + w_q) cap + w_f``. The step that terminates the episode earns, with the
    default ``"remaining"`` penalty, ``-c (N - k + 1)`` after ``k`` of ``N`` steps: the cap for
    itself and for every step left, so a crash returns exactly what the worst flight from
    the step before would; with a fixed penalty ``p``, its tracking terms minus ``p``.

    Attributes
    ----------
    height_weight : float
        ``w_h`` of ``T_h = min((e / e_adq)^2, cap)``, ``e`` the height error [m], ``e_adq``
        the task's adequate height tolerance [m] (the task's :meth:`reward`, negated).
    climb_rate_weight : float
        ``w_w`` of ``T_w = min(((w_ref - w) / climb_rate_scale_mps)^2, cap)``.
    effort_weight : float
        ``w_f`` of ``T_f = (F_grip / max_grip_force_N)^2``, the grip force of the step's last
        control period [N].
    feel_weight : float
        ``w_q`` of ``T_q = min((max(|F_filt - F_ref| - band, 0) / feel_scale_N)^2, cap)``: the
        force-feel error, the filtered measured force against the live reference force and
        its band (``info`` keys ``force_frp_filtered_N``, ``reference_force_N``,
        ``reference_force_band_N``) [N].
    termination_penalty : "remaining" or float
        ``"remaining"``: the terminating step earns ``-c`` for itself and for each step left
        to the task's end; a number ``>= 0``: that fixed penalty on top of the step's terms
        (``0.0`` is the reward before the penalty existed).
    climb_rate_scale_mps : float or None
        Climb-rate error that costs as much as the adequate height error [m/s]; None: the
        task's adequate height tolerance per second (chosen).
    feel_scale_N : float
        Force-feel error that costs 1 [N]; default the paper's 2 N maximum force error.
    """

    height_weight: float = 1.0
    climb_rate_weight: float = 0.0
    effort_weight: float = 0.0
    feel_weight: float = 0.0
    termination_penalty: str | float = "remaining"
    climb_rate_scale_mps: float | None = None
    feel_scale_N: float = 2.0

    def __post_init__(self) -> None:
        for name in ("height_weight", "climb_rate_weight", "effort_weight", "feel_weight"):
            _weight(name, getattr(self, name))
        tp = self.termination_penalty
        if isinstance(tp, str):
            if tp != "remaining":
                raise ValueError(
                    f"reward_options['termination_penalty'] must be 'remaining' or a number >= 0, got {tp!r}"
                )
        else:
            _weight("termination_penalty", tp)
        if self.climb_rate_scale_mps is not None:
            _weight("climb_rate_scale_mps", self.climb_rate_scale_mps, positive=True)
        _weight("feel_scale_N", self.feel_scale_N, positive=True)

    @classmethod
    def from_mapping(cls, options: Mapping[str, Any] | RewardOptions | None) -> RewardOptions:
        """Options from a dict (unknown keys are a ValueError naming them and the allowed)."""
        if options is None:
            return cls()
        if isinstance(options, RewardOptions):
            return options
        if not isinstance(options, Mapping):
            raise ValueError(f"reward_options must be a dict, got {type(options).__name__}")
        unknown = set(options) - set(REWARD_DEFAULTS)
        if unknown:
            raise ValueError(
                f"reward_options has unknown keys {sorted(map(str, unknown))}; allowed: {sorted(REWARD_DEFAULTS)}"
            )
        return cls(**options)


def _weight(name: str, value: Any, positive: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        v = float(value)
        ok = math.isfinite(v) and (v > 0.0 if positive else v >= 0.0)
    if not ok:
        rule = "> 0" if positive else ">= 0"
        raise ValueError(f"reward_options[{name!r}] must be a finite number {rule}, got {value!r}")
    return float(value)


def step_reward(
    rp: tuple,
    height_m: float,
    href_m: float,
    climb_ref_mps: float,
    climb_rate_mps: float,
    grip_N: float,
    force_filtered_N: float,
    reference_force_N: float,
    band_N: float,
    terminated: bool,
    steps_done: int,
) -> float:
    """One step's reward from :attr:`StepReward.params` ``rp`` (plain float arithmetic: the
    env calls it as Python, the vector env compiled, :data:`step_reward_compiled`)."""
    cap = rp[0]
    e = (height_m - href_m) * rp[1]
    r = rp[5] * min(e * e, cap)
    if rp[6] != 0.0:
        ew = (climb_ref_mps - climb_rate_mps) * rp[2]
        r += rp[6] * min(ew * ew, cap)
    if rp[7] != 0.0:
        ef = grip_N * rp[3]
        r += rp[7] * min(ef * ef, 1.0)
    if rp[8] != 0.0:
        eq = max(abs(force_filtered_N - reference_force_N) - band_N, 0.0) * rp[4]
        r += rp[8] * min(eq * eq, cap)
    if terminated:
        if rp[10] != 0.0:  # "remaining": the cap for this step and every step left
            return -rp[9] * (max(rp[12] - steps_done, 0.0) + 1.0)
        return -r - rp[11]
    return -r


#: :func:`step_reward` compiled (the vector env's rows; the same source, the same numbers)
step_reward_compiled = njit(cache=True, fastmath=False)(step_reward)


@njit(cache=True, fastmath=False)
def _step_rewards(rp, h, href, wref, w, grip, ff, fr, band, term, k, out):
    for i in range(out.shape[0]):
        out[i] = step_reward_compiled(
            rp, h[i], href[i], wref[i], w[i], grip[i], ff[i], fr[i], band[i], term[i], k[i]
        )


class StepReward:
    """The step reward of one task, for scalars (the env) and rows (the vector env).

    Parameters
    ----------
    task : Task
        The task flown (height reference, adequate tolerance, ``reward_cap``).
    options : RewardOptions
    episode_steps : int
        Agent steps of a whole episode (:meth:`_MissionTaskElement.episode_steps`).
    max_grip_force_N : float
        The action's normalisation [N] (the effort term's scale).

    Attributes
    ----------
    step_cap : float
        ``c``: the per-step reward is in ``[-c, 0]``.
    return_range : tuple[float, float]
        ``(-c N, 0)``: every episode's return, terminated or not, lies in it (with the
        ``"remaining"`` penalty; with a fixed penalty ``p`` the lower end is ``-c N - p``).
    """

    def __init__(self, task: Any, options: RewardOptions, episode_steps: int, max_grip_force_N: float):
        self.task = task
        self.options = o = options
        self.n_steps = int(episode_steps)
        cap = float(task.reward_cap)
        self.cap = cap
        self._inv_e = 1.0 / task.adequate_height_error_m
        scale_w = (
            o.climb_rate_scale_mps if o.climb_rate_scale_mps is not None else task.adequate_height_error_m
        )
        self._inv_w = 1.0 / float(scale_w)
        self._inv_f = 1.0 / float(max_grip_force_N)
        self._inv_q = 1.0 / float(o.feel_scale_N)
        self._wh, self._ww = float(o.height_weight), float(o.climb_rate_weight)
        self._wf, self._wq = float(o.effort_weight), float(o.feel_weight)
        self.step_cap = (self._wh + self._ww + self._wq) * cap + self._wf
        self._remaining = isinstance(o.termination_penalty, str)
        self._fixed = 0.0 if self._remaining else float(o.termination_penalty)
        low = -self.step_cap * self.n_steps - self._fixed
        self.return_range = (low, 0.0)
        #: :func:`step_reward`'s constants: (cap, 1/e_adq, 1/climb scale, 1/max grip, 1/feel
        #: scale, the four weights, step cap, "remaining" (1.0) or not, fixed penalty, N)
        self.params = (
            cap, self._inv_e, self._inv_w, self._inv_f, self._inv_q, self._wh, self._ww, self._wf, self._wq,
            self.step_cap, 1.0 if self._remaining else 0.0, self._fixed, float(self.n_steps),
        )  # fmt: skip

    def terminal_reward(self, steps_done: int, tracking: float) -> float:
        """The reward of a terminating step after ``steps_done`` agent steps, whose tracking
        terms sum to ``tracking`` (<= 0): ``-c (N - k + 1)`` with ``"remaining"``, else
        ``tracking - p``."""
        if self._remaining:
            return -self.step_cap * (max(self.n_steps - steps_done, 0) + 1)
        return tracking - self._fixed

    def __call__(
        self,
        t_s: float,
        href_m: float,
        height_m: float,
        climb_rate_mps: float,
        grip_N: float,
        force_filtered_N: float,
        reference_force_N: float,
        band_N: float,
        terminated: bool,
        steps_done: int,
    ) -> float:
        """One env's step reward (scalars; plain float arithmetic on the hot path)."""
        w_ref = float(self.task.reference_climb_rate_mps(t_s)) if self._ww else 0.0
        return step_reward(
            self.params, height_m, href_m, w_ref, climb_rate_mps, grip_N, force_filtered_N, reference_force_N,
            band_N, terminated, steps_done,
        )  # fmt: skip

    def array(
        self,
        t_s: np.ndarray,
        href_m: np.ndarray,
        height_m: np.ndarray,
        climb_rate_mps: np.ndarray,
        grip_N: np.ndarray,
        force_filtered_N: np.ndarray,
        reference_force_N: np.ndarray,
        band_N: np.ndarray,
        terminated: np.ndarray,
        steps_done: np.ndarray,
    ) -> np.ndarray:
        """:meth:`__call__` for rows (the vector env's formula: :func:`step_reward` compiled)."""
        n = np.shape(height_m)[0]

        def f(x):
            return np.broadcast_to(np.asarray(x, dtype=float), (n,))

        k = np.asarray(steps_done)
        if k.dtype.kind not in "iu":
            raise ValueError(f"steps_done must be whole numbers of agent steps, got dtype {k.dtype}")
        w_ref = np.asarray(self.task.reference_climb_rate_mps(t_s), dtype=float) if self._ww else 0.0
        out = np.empty(n)
        _step_rewards(
            self.params, f(height_m), f(href_m), f(w_ref), f(climb_rate_mps), f(grip_N), f(force_filtered_N),
            f(reference_force_N), f(band_N), np.broadcast_to(np.asarray(terminated, dtype=bool), (n,)),
            np.broadcast_to(k.astype(np.int64), (n,)), out,
        )  # fmt: skip
        return out
