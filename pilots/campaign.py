"""Campaigns: many runs of task × pilot × profile × settings × seed, on an executor.

A campaign is a list of :class:`RunSpec` (from :func:`grid` or :func:`random_sample`), run
through any executor with ``submit(fn, *args) -> future`` — a
:class:`concurrent.futures.ProcessPoolExecutor` by default, or a Dask
``distributed.Client`` as a drop-in (ARCHITECTURE §5: past one machine, an existing engine,
never a home-made scheduler). Each run is one CSV row of metrics
(:meth:`pilots.flight.FlightResult.row`); rows come back in spec order whatever the
completion order, and contain nothing that depends on the machine (no wall times), so a
rerun with the same specs gives identical rows. A tqdm bar shows progress and
:func:`summarise` prints a table per task/variant/pilot.

The verdicts of every run compare with a feel spec and judge the unit under test as it is:
``base=FlightSetup(feel_spec=FeelSpec.load("spec.json"), cls_overrides={...},
identified=...)`` gives every run of :func:`grid` or :func:`random_sample` the same spec,
unit overrides (faults) and identified reference; without a spec each run takes the nominal
spec of its own profile (docs/verdicts.md).
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import itertools
import math
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cls_env.fidelity import FORCE_ERROR_MAX_LIMIT_N, FORCE_ERROR_MEAN_LIMIT_N
from cls_env.gust import LIGHT_TURBULENCE_SIGMA_W_MPS

from .base import FlightSetup
from .flight import PILOTS, fly, fly_setup_for
from .ocm import OCMParams

__all__ = [
    "RunSpec",
    "CampaignResult",
    "grid",
    "random_sample",
    "run_spec",
    "run_campaign",
    "summarise",
    "write_csv",
]


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign.

    Attributes
    ----------
    setup : FlightSetup
        Task and CLS/env settings.
    pilot : str
        A name from :data:`pilots.flight.PILOTS`.
    seed : int
        Env and pilot seed.
    pilot_options : dict
        :func:`pilots.flight.make_pilot` options (e.g. sampled :class:`OCMParams` fields).
    index : int
        Position in the campaign (rows are returned in this order).
    """

    setup: FlightSetup
    pilot: str
    seed: int
    pilot_options: dict[str, Any] = field(default_factory=dict)
    index: int = 0

    def __post_init__(self) -> None:
        if self.pilot not in PILOTS:
            raise ValueError(f"unknown pilot {self.pilot!r}; expected one of {list(PILOTS)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an int >= 0, got {self.seed!r}")


@dataclass
class CampaignResult:
    """Rows (spec order), the wall time and the path of the CSV written, if any."""

    rows: list[dict[str, Any]]
    wall_s: float
    csv_path: str | None = None


def _variants(task: str, variants: Sequence[str] | None) -> list[dict[str, Any]]:
    if task != "pirouette":
        return [{}]
    vs = variants if variants is not None else ("against_spring", "ftr_held")
    return [{"variant": v} for v in vs]


def grid(
    tasks: Sequence[str] = ("hover",),
    pilots: Sequence[str] = ("ocm",),
    seeds: Iterable[int] = range(3),
    *,
    profiles: Sequence[str] = ("fly-by-wire",),
    damping_settings: Sequence[float] = (0.1,),
    friction_N: Sequence[float] = (1.0,),
    gust_intensities: Sequence[float] = (LIGHT_TURBULENCE_SIGMA_W_MPS,),
    pirouette_variants: Sequence[str] | None = None,
    task_options: dict[str, dict[str, Any]] | None = None,
    base: FlightSetup | None = None,
) -> list[RunSpec]:
    """Full factorial: tasks (pirouette in both cases) × pilots × settings × seeds.

    ``task_options`` maps a task name to extra :func:`cls_env.tasks.make_task` overrides
    (e.g. ``{"hover": {"hold_s": 10.0}}``); ``base`` gives the other setup fields.
    """
    b = base if base is not None else FlightSetup()
    seeds = list(seeds)
    specs: list[RunSpec] = []
    for task in tasks:
        for var in _variants(task, pirouette_variants):
            opts = {**(task_options or {}).get(task, {}), **var}
            for pilot, prof, damp, fric, gust, seed in itertools.product(
                pilots, profiles, damping_settings, friction_N, gust_intensities, seeds
            ):
                setup = replace(
                    b,
                    task=task,
                    task_options=opts,
                    profile=prof,
                    damping_setting=float(damp),
                    friction_N=float(fric),
                    gust_intensity=float(gust),
                )
                specs.append(RunSpec(setup, pilot, int(seed), {}, len(specs)))
    return specs


def random_sample(
    n: int,
    seed: int = 0,
    *,
    tasks: Sequence[str] = ("hover", "vertical", "pirouette", "circuit"),
    pilots: Sequence[str] = ("ocm",),
    profiles: Sequence[str] = ("fly-by-wire",),
    damping_range: tuple[float, float] = (0.05, 0.3),
    friction_range_N: tuple[float, float] = (0.5, 2.0),
    gust_range_mps: tuple[float, float] = (0.2, 0.8),
    arm_mass_range_kg: tuple[float, float] = (1.0, 3.0),
    arm_damping_range_Ns_per_m: tuple[float, float] = (5.0, 30.0),
    arm_stiffness_range_N_per_m: tuple[float, float] = (50.0, 1000.0),
    hand_fraction: float = 0.0,
    sample_pilot: bool = True,
    task_options: dict[str, dict[str, Any]] | None = None,
    base: FlightSetup | None = None,
) -> list[RunSpec]:
    """``n`` runs drawn from ranges with ``numpy.random.default_rng(seed)``.

    Settings are uniform in their ranges; the arm impedance is drawn from the PARAMETERS §6
    ranges (relaxed to stiff; stiffness log-uniform); a fraction ``hand_fraction`` of the
    runs fly in hand mode; OCM pilots get :meth:`OCMParams.sample` parameters when
    ``sample_pilot``. The same arguments give the same specs.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an int >= 1, got {n!r}")
    if not 0.0 <= hand_fraction <= 1.0:
        raise ValueError(f"hand_fraction must be in [0, 1], got {hand_fraction!r}")
    for name, (lo, hi) in (
        ("damping_range", damping_range),
        ("friction_range_N", friction_range_N),
        ("gust_range_mps", gust_range_mps),
        ("arm_mass_range_kg", arm_mass_range_kg),
        ("arm_damping_range_Ns_per_m", arm_damping_range_Ns_per_m),
        ("arm_stiffness_range_N_per_m", arm_stiffness_range_N_per_m),
    ):
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
            raise ValueError(f"{name} must be (low, high) with 0 <= low <= high, got {(lo, hi)!r}")
    rng = np.random.default_rng(seed)
    b = base if base is not None else FlightSetup()
    specs: list[RunSpec] = []
    for i in range(n):
        task = str(rng.choice(list(tasks)))
        opts = dict((task_options or {}).get(task, {}))
        if task == "pirouette":
            opts["variant"] = str(rng.choice(["against_spring", "ftr_held"]))
        pilot = str(rng.choice(list(pilots)))
        hand = bool(rng.random() < hand_fraction) and pilot == "ocm"
        lo_k, hi_k = arm_stiffness_range_N_per_m
        setup = replace(
            b,
            task=task,
            task_options=opts,
            profile=str(rng.choice(list(profiles))),
            damping_setting=float(rng.uniform(*damping_range)),
            friction_N=float(rng.uniform(*friction_range_N)),
            gust_intensity=float(rng.uniform(*gust_range_mps)),
            action_mode="hand" if hand else "force",
            arm_mass_kg=float(rng.uniform(*arm_mass_range_kg)),
            arm_damping_Ns_per_m=float(rng.uniform(*arm_damping_range_Ns_per_m)),
            arm_stiffness_N_per_m=float(
                math.exp(rng.uniform(math.log(max(lo_k, 1.0)), math.log(max(hi_k, 1.0))))
            ),
        )
        popts: dict[str, Any] = {}
        if pilot == "ocm" and sample_pilot:
            p = OCMParams.sample(rng)
            popts = {
                k: getattr(p, k) for k in ("delay_s", "neuromuscular_lag_s", "observation_noise_ratio_dB")
            }
            popts.update({"motor_noise_ratio_dB": p.motor_noise_ratio_dB, "attention": p.attention})
        run_seed = int(rng.integers(0, 2**31 - 1))
        specs.append(RunSpec(setup, pilot, run_seed, popts, i))
    return specs


#: per-process env cache: building an env (and its gravity table) costs more than a short run
_ENVS: dict[str, Any] = {}


def run_spec(spec: RunSpec) -> dict[str, Any]:
    """Run one spec in this process and return its row (the campaign's worker function)."""
    setup = fly_setup_for(spec.pilot, spec.setup)
    key = repr(setup)
    env = _ENVS.get(key)
    if env is None:
        if len(_ENVS) >= 8:
            _ENVS.pop(next(iter(_ENVS))).close()
        env = _ENVS[key] = setup.make_env(record=True)
    result = fly(setup, spec.pilot, spec.seed, pilot_options=spec.pilot_options, env=env)
    row = {"index": spec.index}
    row.update(result.row())
    if spec.pilot_options:
        for k, v in spec.pilot_options.items():
            row[f"pilot_{k}"] = v if not isinstance(v, tuple) else ";".join(f"{x:.6g}" for x in v)
    if setup.action_mode == "hand":
        row.update(
            arm_mass_kg=setup.arm_mass_kg,
            arm_damping_Ns_per_m=setup.arm_damping_Ns_per_m,
            arm_stiffness_N_per_m=setup.arm_stiffness_N_per_m,
        )
    return row


def _is_dask(executor: Any) -> bool:
    return type(executor).__module__.startswith("distributed")


def run_campaign(
    specs: Sequence[RunSpec],
    executor: Any = None,
    *,
    max_workers: int | None = None,
    csv_path: str | os.PathLike[str] | None = None,
    progress: bool = True,
    summary: bool = True,
) -> CampaignResult:
    """Run a campaign and collect one row per run, in spec order.

    Parameters
    ----------
    specs : sequence of RunSpec
    executor : optional
        Anything with ``submit(fn, *args)`` returning futures with ``result()``: a
        ``concurrent.futures`` executor or a Dask ``distributed.Client``. Default: a
        ``ProcessPoolExecutor(max_workers)`` made (and shut down) here.
    max_workers : int, optional
        For the default executor (default ``os.cpu_count()``).
    csv_path : path, optional
        Write the rows there (:func:`write_csv`).
    progress : bool
        Show a tqdm progress bar (on stderr).
    summary : bool
        Print :func:`summarise` of the rows.

    Returns
    -------
    CampaignResult
    """
    specs = list(specs)
    if not specs or not all(isinstance(s, RunSpec) for s in specs):
        raise ValueError("specs must be a non-empty sequence of RunSpec (see grid() and random_sample())")
    specs = [replace(s, index=i) for i, s in enumerate(specs)]
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    own = executor is None
    if own:
        executor = cf.ProcessPoolExecutor(max_workers=max_workers)
    rows: list[dict[str, Any] | None] = [None] * len(specs)
    try:
        futures = [executor.submit(run_spec, s) for s in specs]
        index = {id(f): i for i, f in enumerate(futures)}
        if _is_dask(executor):
            from distributed import as_completed as completed
        else:
            completed = cf.as_completed
        with tqdm(total=len(specs), desc="campaign", unit="run", disable=not progress) as bar:
            for fut in completed(futures):
                rows[index[id(fut)]] = fut.result()
                bar.update(1)
    finally:
        if own:
            executor.shutdown()
    out = [r for r in rows if r is not None]
    wall = time.perf_counter() - t0
    path = None
    if csv_path is not None:
        path = write_csv(out, csv_path)
    if summary:
        print(summarise(out, wall))
    return CampaignResult(out, wall, path)


def write_csv(rows: Sequence[dict[str, Any]], path: str | os.PathLike[str]) -> str:
    """Write rows to CSV (columns: the union of the rows' keys, first-seen order)."""
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    p = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(p)), exist_ok=True)
    with open(p, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return p


def summarise(rows: Sequence[dict[str, Any]], wall_s: float | None = None) -> str:
    """A table per (task, variant, pilot): runs, force-error verdicts and worst figures,
    task grades, and the workload proxies' means."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["task"], r["variant"], r["pilot"]), []).append(r)
    head = (
        f"{'task':9s} {'variant':14s} {'pilot':10s} {'runs':>4s} {'F pass':>6s} {'F insuf':>7s} "
        f"{'mean N':>7s} {'worst mean':>10s} {'worst max':>9s} {'des/adq/inad':>12s} "
        f"{'grip rms N':>10s} {'grip rate':>9s} {'trim':>5s} {'FTR':>4s}"
    )
    lines = [head, "-" * len(head)]
    for (task, var, pilot), rs in sorted(groups.items()):
        means = np.array([r["force_error_mean_N"] for r in rs], float)
        maxes = np.array([r["force_error_max_N"] for r in rs], float)
        st = [r["force_error_status"] for r in rs]
        perf = [r["performance"] for r in rs]
        lines.append(
            f"{task:9s} {var:14s} {pilot:10s} {len(rs):4d} {st.count('pass'):6d} {st.count('insufficient'):7d} "
            f"{np.nanmean(means) if np.any(np.isfinite(means)) else math.nan:7.3f} "
            f"{np.nanmax(means) if np.any(np.isfinite(means)) else math.nan:10.3f} "
            f"{np.nanmax(maxes) if np.any(np.isfinite(maxes)) else math.nan:9.3f} "
            f"{perf.count('desired'):4d}/{perf.count('adequate'):3d}/{perf.count('inadequate'):3d} "
            f"{np.mean([r['grip_force_rms_N'] for r in rs]):10.2f} "
            f"{np.mean([r['grip_force_rate_rms_N_per_s'] for r in rs]):9.1f} "
            f"{np.mean([r['trim_beep_uses'] for r in rs]):5.1f} {np.mean([r['ftr_uses'] for r in rs]):4.1f}"
        )
    n = len(rows)
    tail = f"{n} runs; acceptance mean <= {FORCE_ERROR_MEAN_LIMIT_N} N, max <= {FORCE_ERROR_MAX_LIMIT_N} N"
    if wall_s is not None:
        tail += f"; {wall_s:.1f} s wall"
    lines.append(tail)
    return "\n".join(lines)
