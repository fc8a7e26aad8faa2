"""``cls-env identify``: identify the CLS feel parameters (paper Table 1, Figures 8-15).

Three sources of data:

* ``cls-env identify FILE``: a recording written earlier (``.npz`` or a CSV directory, see
  :mod:`cls_env.identification.recording`);
* ``cls-env identify --backend emulator|udp [--host H --port P]``: run the experiments on
  a CLS (the in-process emulator, or a CLS2Sim over UDP with the hand injected through the
  force offset) and identify from them;
* ``cls-env identify --synthetic``: the emulator with the paper's four damping settings
  0.033, 0.1, 0.2, 0.3 and the fly-by-wire profile.

``--record FILE`` saves the recording; ``--out DIR`` writes ``identification.json`` and the
plots; ``--json`` prints one JSON object with a ``rows`` list (one row per damping setting).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from hardware.params import PROFILES

from ..identification.experiments import PAPER_DAMPING_SETTINGS
from ..jsonsafe import dumps
from .options import add_cls_set, add_message_id


def _run(args: argparse.Namespace) -> int:
    from cls_env.gearing import Gearing
    from cls_env.identification.experiments import ExperimentConfig, run_experiments
    from cls_env.identification.pipeline import NoiseBounds, identify
    from cls_env.identification.recording import Recording
    from cls_env.identification.report import PLOTS_HINT, format_table, write_json, write_plots

    t0 = time.perf_counter()
    sources = sum([args.file is not None, args.synthetic, args.backend is not None])
    if sources != 1:
        print("cls-env identify: give exactly one of FILE, --synthetic or --backend", file=sys.stderr)
        return 2
    show = not args.json and sys.stderr.isatty()
    from hardware.overrides import apply_overrides, parse_assignments

    try:
        cls_overrides = parse_assignments(args.cls_set)
    except ValueError as exc:
        print(f"cls-env identify: {exc}", file=sys.stderr)
        return 2
    if cls_overrides and (args.file is not None or args.backend == "udp"):
        print("cls-env identify: --cls-set changes the emulated CLS; use it with --synthetic or --backend emulator",
              file=sys.stderr)  # fmt: skip
        return 2
    if args.file is not None:
        try:
            rec = Recording.load(args.file)
        except ValueError as exc:
            print(f"cls-env identify: {exc}", file=sys.stderr)
            return 2
    else:
        profile = PROFILES[args.profile if not args.synthetic else "fly-by-wire"]
        settings = tuple(
            PAPER_DAMPING_SETTINGS if args.synthetic or not args.damping_setting else args.damping_setting
        )
        overrides = {}
        if args.dynamic_duration_s is not None:
            overrides["dynamic_duration_s"] = args.dynamic_duration_s
        try:
            cfg = ExperimentConfig(profile=profile, damping_settings=settings, **overrides)
        except ValueError as exc:
            print(f"cls-env identify: {exc}", file=sys.stderr)
            return 2
        backend_kind = "emulator" if args.synthetic else args.backend
        if backend_kind == "emulator":
            from hardware.emulator import EmulatorBackend
            from hardware.params import EmulatorConfig

            backend = EmulatorBackend(apply_overrides(EmulatorConfig().with_profile(profile), cls_overrides))
            name = "emulator"
            r = backend.config.lever.frp_radius_m
        else:
            from hardware.cls2sim.client import Cls2SimBackend
            from hardware.cls2sim.codec import DEFAULT_DAMPING_IDS
            from hardware.params import LeverParams

            r = LeverParams().frp_radius_m
            backend = Cls2SimBackend(
                args.host, args.port, travel_rad=math.asin(profile.half_travel_m / r),
                damping_ids=DEFAULT_DAMPING_IDS if args.send_damping else None,
                message_id=not args.no_message_id,
            )  # fmt: skip
            name = f"udp {args.host}:{args.port}"
        try:
            rec = run_experiments(
                backend, Gearing.from_geometry(r), cfg, seed=args.seed, kinds=tuple(args.experiments),
                backend_name=name, progress=show,
            )  # fmt: skip
        finally:
            backend.close()
        if args.record:
            p = Path(args.record)
            written = rec.save_csv(p) if p.suffix == "" else rec.save(p)
            if not args.json:
                print(f"recording written to {written}", file=sys.stderr)
    bounds = NoiseBounds(safety=args.bound_safety)
    try:
        result = identify(rec, bounds=bounds, set_membership=not args.no_set_membership, progress=show)
    except ValueError as exc:
        print(f"cls-env identify: {exc}", file=sys.stderr)
        return 2
    result.metadata["wall_s"] = round(time.perf_counter() - t0, 2)
    if cls_overrides:
        result.metadata["cls_overrides"] = cls_overrides
    files: dict[str, str] = {}
    if args.out:
        files["json"] = str(write_json(result, Path(args.out) / "identification.json"))
        try:
            files.update({k: str(v) for k, v in write_plots(result, args.out).items()})
        except ImportError:
            print(f"warning: {PLOTS_HINT}; wrote identification.json without plots", file=sys.stderr)
    if args.json:
        d = result.as_dict()
        d["files"] = files
        print(dumps(d))
    else:
        print(
            f"cls-env identify: {result.metadata.get('backend', 'recording')}, seed {result.metadata.get('seed')}"
        )
        print(format_table(result))
        for r in result.rows:
            if r.status not in ("ok", "not run"):
                print(f"  setting {r.damping_setting:g}: {r.status}: {r.message}")
        print(f"({result.metadata['wall_s']:.1f} s wall)")
        if files:
            print(f"report: {files['json']}")
    bad = [r for r in result.rows if r.status == "empty"]
    return 1 if bad else 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("identify", help="identify damping, friction, mass and stiffness (paper Table 1)")
    p.add_argument("file", nargs="?", help="a recording (.npz or CSV directory) to identify from")
    p.add_argument(
        "--synthetic", action="store_true", help="run the experiments on the emulator, paper settings"
    )
    p.add_argument("--backend", choices=["emulator", "udp"], help="run the experiments on this backend")
    p.add_argument("--host", default="127.0.0.1", help="CLS2Sim address (--backend udp)")
    p.add_argument("--port", type=int, default=15090, help="CLS2Sim UDP port (--backend udp)")
    p.add_argument("--send-damping", action="store_true", help="write damping over UDP (project server IDs)")
    p.add_argument("--profile", choices=sorted(PROFILES), default="fly-by-wire")
    p.add_argument(
        "--damping-setting", type=float, nargs="+", metavar="S", help="damping settings (default: paper's)"
    )
    p.add_argument(
        "--experiments",
        nargs="+",
        default=["calibration", "gravity", "damping", "friction", "dynamic"],
        choices=["calibration", "gravity", "damping", "friction", "dynamic"],
        help="experiments to run",
    )
    p.add_argument("--dynamic-duration-s", type=float, help="length of the dynamic excitation [s]")
    p.add_argument(
        "--bound-safety", type=float, default=1.5, help="factor on the sensor-chain noise bounds E, N"
    )
    p.add_argument("--no-set-membership", action="store_true", help="skip the (slow) set-membership PUIs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--record", help="save the recording (.npz, or a directory for CSV)")
    p.add_argument("--out", help="directory for identification.json and the plots")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    add_cls_set(p)
    add_message_id(p)
    p.set_defaults(func=_run)
