"""``cls-env fly``: fly one ADS-33E task with a synthetic pilot and report fidelity.

Composition root (ARCHITECTURE §2): wires a :class:`pilots.base.FlightSetup`, a pilot from
:mod:`pilots.flight`, the env and :mod:`cls_env.fidelity`; holds no logic of its own.
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from ..gust import LIGHT_TURBULENCE_SIGMA_W_MPS
from .options import add_cls_set, add_message_id

TASKS = ("hover", "vertical", "pirouette", "circuit")
PILOT_CHOICES = ("ocm", "tracker", "release", "sweep", "retrim", "none")


def run_fly(
    task: str = "hover",
    pilot: str = "ocm",
    *,
    profile: str = "fly-by-wire",
    damping_setting: float = 0.1,
    friction_N: float = 1.0,
    gust_intensity: float = LIGHT_TURBULENCE_SIGMA_W_MPS,
    ftr_held: bool = False,
    backend: str = "emulator",
    host: str = "127.0.0.1",
    port: int | None = None,
    seed: int = 0,
    out: str | None = None,
    json_out: bool = False,
    print_result: bool = True,
    message_id: bool = True,
    spec: Any = None,
    identified: Any = None,
    cls_set: list[str] | None = None,
) -> dict[str, Any]:
    """Fly one run; return (and print) its summary.

    Parameters
    ----------
    task : str
        ``hover``, ``vertical``, ``pirouette`` or ``circuit``.
    pilot : str
        ``ocm``, ``tracker``, ``release``, ``sweep``, ``retrim`` or ``none`` (scripted pilots fly
        the test-stand hover, :func:`pilots.flight.fly_setup_for`).
    ftr_held : bool
        Pirouette flown with FTR held (the paper's second case).
    backend, host, port : str, str, int
        ``emulator`` (in process) or ``udp`` (a CLS2Sim at host:port).
    out : str, optional
        Directory for ``<task>_<pilot>_seed<N>_signals.csv`` and PNG plots.
    json_out : bool
        Print one JSON object instead of the human summary.
    spec : str or FeelSpec, optional
        The feel spec (a JSON/TOML file, ``cls-env spec``); default: the paper's nominal feel
        of the profile with ``friction_N``.
    identified : str, optional
        ``cls-env identify --json`` output: adds rendering fidelity.
    cls_set : list of str, optional
        ``PATH=VALUE`` overrides of the emulated CLS (faults), :mod:`hardware.overrides`.

    Returns
    -------
    dict
        ``task, pilot, profile, seed``, the verdicts of
        :meth:`cls_env.fidelity.RunMetrics.as_json` (``force_error_mean_N``,
        ``force_error_max_N``, ``force_error_status``, ``rendering_fidelity``,
        ``vibration_*``, ``force_source``), ``performance``, ``duration_s`` and more.
    """
    from hardware.overrides import parse_assignments
    from pilots.base import FlightSetup
    from pilots.flight import fly, fly_setup_for

    from ..env import _load_identified, _load_spec
    from ..fidelity import finite_or_none

    if task not in TASKS:
        raise ValueError(f"task must be one of {list(TASKS)}, got {task!r}")
    if pilot not in PILOT_CHOICES:
        raise ValueError(f"pilot must be one of {list(PILOT_CHOICES)}, got {pilot!r}")
    if ftr_held and task != "pirouette":
        raise ValueError("--ftr-held applies to the pirouette only")
    opts: dict[str, Any] = {"variant": "ftr_held"} if ftr_held else {}
    backend_options: dict[str, Any] = {}
    if backend == "udp":
        backend_options["host"] = host
        backend_options["message_id"] = bool(message_id)
        if port is not None:
            backend_options["port"] = int(port)
    elif backend != "emulator":
        raise ValueError(f"backend must be 'emulator' or 'udp', got {backend!r}")
    overrides = parse_assignments(cls_set)
    if overrides and backend != "emulator":
        raise ValueError("--cls-set changes the emulated CLS; it needs --backend emulator")
    from hardware.params import get_profile

    feel_spec = _load_spec(spec, get_profile(profile), friction_N)
    ident, ident_src = _load_identified(identified)
    setup = FlightSetup(
        task=task,
        task_options=opts,
        profile=profile,
        damping_setting=damping_setting,
        friction_N=friction_N,
        gust_intensity=gust_intensity,
        backend=backend,
        backend_options=backend_options,
        cls_overrides=overrides,
        feel_spec=feel_spec,
        identified=ident,
    )
    flown = fly_setup_for(pilot, setup)
    result = fly(flown, pilot, seed, keep_recording=out is not None)
    m = result.metrics
    summary: dict[str, Any] = {
        "task": flown.task,
        "requested_task": task,
        "variant": flown.variant,
        "pilot": pilot,
        "profile": profile,
        "damping_setting": damping_setting,
        "backend": backend,
        "seed": seed,
        **m.as_json(),
        "breakout_time_s": m.force_error.breakout_time_s,
        "engaged_s": m.force_error.engaged_s,
        "spec": {**feel_spec.to_dict(), "file": str(spec) if isinstance(spec, str) else None},
        "identified": ident_src or None,
        "cls_overrides": overrides,
        "passed": m.passed,
        "performance": m.performance,
        "standards": {
            q: {"value": r.value, "unit": r.unit, "grade": r.grade.name.lower()}
            for q, r in (m.score.standards.items() if m.score else [])
        },
        "workload": {k: v for k, v in m.workload.__dict__.items()},
        "terminated": result.terminated,
        "termination_reason": result.termination_reason,
        "duration_s": m.duration_s,
        "wall_s": result.wall_s,
    }
    if out is not None:
        summary["files"] = _write_outputs(result, flown, out)
    summary = finite_or_none(summary)
    if print_result:
        print(json.dumps(summary, default=_jsonable, allow_nan=False) if json_out else _human(summary))
    return summary


def _jsonable(v: Any) -> Any:
    try:
        return float(v)
    except (TypeError, ValueError):
        return str(v)


def _write_outputs(result: Any, setup: Any, out: str) -> list[str]:
    import numpy as np

    os.makedirs(out, exist_ok=True)
    rec = result.recording
    prefix = f"{setup.task}_{result.pilot}_seed{result.seed}"
    csv_path = os.path.join(out, f"{prefix}_signals.csv")
    names = list(rec)
    np.savetxt(
        csv_path,
        np.column_stack([rec[n] for n in names]),
        delimiter=",",
        header=",".join(names),
        comments="",
        fmt="%.9g",
    )
    files = [csv_path]
    try:
        from cls_env.fidelity import force_comparison, identified_feel
        from cls_env.plots import save_run_plots

        spec = setup.spec
        kw = {
            "damping_setting": setup.damping_setting,
            "force_source": result.metrics.force_error.force_source,
        }
        comparison = force_comparison(rec, spec, gravity_table=result.gravity_table, **kw)
        rendering = None
        if setup.identified is not None:
            feel, table, _ = identified_feel(
                setup.identified, spec, setup.damping_setting, setup.friction_N / 0.1
            )
            rendering = force_comparison(rec, feel, gravity_table=table, **kw)
        files += save_run_plots(
            rec,
            setup.make_task(),
            out,
            prefix,
            result.metrics.force_error.breakout_time_s,
            spec.detent_half_width_m,
            comparison=comparison,
            rendering=rendering,
        )
    except ModuleNotFoundError as exc:
        print(f"plots skipped: {exc}")
    return files


def _n(v: Any, fmt: str = ".3f", unit: str = "") -> str:
    return "n/a" if v is None else f"{v:{fmt}}{unit}"


_SOURCES = {
    "grip": "the synthetic pilot's own force at the grip (an instrumented grip)",
    "injected": "the pilot's force injected over CLS2Sim (realised by the force offset)",
    "load_cell": "the hinge load cell minus the estimated weight (no grip sensor)",
}


def _verdict_line(label: str, fe: dict[str, Any]) -> str:
    return (
        f"  {label}: mean {_n(fe['force_error_mean_N'], '.3f', ' N')} (limit {fe['mean_limit_N']:g}), "
        f"max {_n(fe['force_error_max_N'], '.3f', ' N')} (limit {fe['max_limit_N']:g}"
        + (f", at t = {fe['max_time_s']:.1f} s" if fe.get("max_time_s") is not None else "")
        + f"): {fe['force_error_status'].upper()}"
    )


def _human(s: dict[str, Any]) -> str:
    fe = s["force_error"]
    spec = s["spec"]
    lines = [
        f"cls-env fly: {s['requested_task']} ({s['variant']}) with the {s['pilot']} pilot, {s['profile']}, "
        f"damping setting {s['damping_setting']:g}, {s['backend']}, seed {s['seed']}",
        f"  flown: {s['task']} for {s['duration_s']:.1f} s"
        + (f", terminated: {s['termination_reason']}" if s["terminated"] else ""),
        f"  unit under test: {s['backend']}"
        + (
            ", overrides " + ", ".join(f"{k}={v}" for k, v in s["cls_overrides"].items())
            if s["cls_overrides"]
            else ""
        ),
        f"  feel spec ({spec['file'] or 'nominal'}): preload {spec['preload_N']:g} N, gradient {spec['gradient_N_per_mm']:g} N/mm, "
        f"damping {spec['damping_Ns_per_mm_at_setting_1']:g} N s/mm / setting, mass {spec['mass_kg']:g} kg, "
        f"friction {spec['friction_N']:g} N, weight {spec['weight']}",
        f"  pilot force from {_SOURCES.get(s['force_source'], s['force_source'])}",
        f"  comparison from the breakout (t = {_n(fe['breakout_time_s'], '.2f', ' s')}), "
        f"{fe['engaged_s']:.1f} s beyond the detent or released, mean over {fe['mean_s']:.1f} s of motion",
        _verdict_line("spec conformance   ", fe),
    ]
    rf = s.get("rendering_fidelity")
    if rf is not None:
        lines.append(_verdict_line("rendering fidelity ", rf))
        lines.append(f"    (against {s['identified']}: {rf['note']})")
    else:
        lines.append(
            "  rendering fidelity : not judged (give --identified FILE from cls-env identify --json)"
        )
    lines.append(
        f"  vibration 5-50 Hz  : {_n(s['vibration_rms_mps2'], '.4f', ' m/s^2')} rms "
        f"({_n(s['vibration_rms_N'], '.2f', ' N')}; limit {_n(s['vibration_limit_mps2'], '.3f', ' m/s^2')}): "
        f"{s['vibration_status'].upper()}"
    )
    lines.append(
        f"  measurement lag    : {s['measurement_lag_ms']:.0f} ms after the grip force (limit "
        f"{s['measurement_lag_limit_ms']:.0f} ms, Part 60 transport delay): {s['measurement_lag_status'].upper()}"
    )
    lines.append(f"  verdict: {'PASS' if s['passed'] else 'FAIL'}")
    lines.append(f"  performance: {s['performance']}")
    for q, r in s["standards"].items():
        lines.append(f"    {q:10s} {r['value']:8.2f} {r['unit']:3s} {r['grade']}")
    w = s["workload"]
    lines.append(
        f"  workload: grip rms {w['grip_force_rms_N']:.2f} N, grip rate rms {w['grip_force_rate_rms_N_per_s']:.1f} N/s, "
        f"lever rate rms {w['lever_rate_rms_mps'] * 1e3:.1f} mm/s, trim beeps {w['trim_beep_uses']}, FTR {w['ftr_uses']}, "
        f"outside desired {w['time_outside_desired_s']:.1f} s"
    )
    for f in s.get("files", []):
        lines.append(f"  wrote {f}")
    lines.append(f"  {s['wall_s']:.1f} s wall")
    return "\n".join(lines)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fly", help="fly an ADS-33E task with a synthetic pilot; force-feel fidelity and performance"
    )
    p.add_argument("--task", choices=TASKS, default="hover")
    p.add_argument("--pilot", choices=PILOT_CHOICES, default="ocm")
    p.add_argument("--profile", default="fly-by-wire", choices=["fly-by-wire", "nextgen", "classic"])
    p.add_argument("--damping-setting", type=float, default=0.1)
    p.add_argument("--friction", type=float, default=1.0, help="dynamic friction at the FRP [N]")
    p.add_argument(
        "--gust",
        type=float,
        default=LIGHT_TURBULENCE_SIGMA_W_MPS,
        help="rms vertical gust [m/s] (default: MIL-F-8785C light turbulence, 0.772)",
    )
    p.add_argument(
        "--ftr-held", action="store_true", help="pirouette with FTR held (the paper's second case)"
    )
    p.add_argument("--backend", choices=["emulator", "udp"], default="emulator")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="directory for the signals CSV and PNG plots")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--spec", metavar="FILE", default=None,
        help="feel spec (JSON or TOML, see cls-env spec); default: the paper's nominal feel of the profile",
    )  # fmt: skip
    p.add_argument(
        "--identified", metavar="FILE", default=None,
        help="cls-env identify --json output: adds the rendering-fidelity verdict (paper Figure 22)",
    )  # fmt: skip
    add_cls_set(p)
    add_message_id(p)

    def _run(a: argparse.Namespace) -> int:
        try:
            run_fly(
                a.task,
                a.pilot,
                profile=a.profile,
                damping_setting=a.damping_setting,
                friction_N=a.friction,
                gust_intensity=a.gust,
                ftr_held=a.ftr_held,
                backend=a.backend,
                host=a.host,
                port=a.port,
                seed=a.seed,
                out=a.out,
                json_out=a.json,
                spec=a.spec,
                identified=a.identified,
                cls_set=a.cls_set,
                message_id=not a.no_message_id,
            )
        except ValueError as exc:
            p.error(str(exc))
        return 0

    p.set_defaults(func=_run)
