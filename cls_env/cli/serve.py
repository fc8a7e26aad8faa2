"""``cls-env serve``: the CLS2Sim emulator server (hardware.cls2sim.server) on UDP or TCP."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    sub.add_parser(
        "serve",
        help="answer the CLS2Sim remote-control protocol with the emulated CLS (UDP, 127.0.0.1:15090; "
        "message ids on, one owner, 0.5 s watchdog)",
        description="Options: --host (::1 for IPv6), --port, --profile, --lockstep, --mode, --transport, "
        "--no-message-id, --watchdog, --cls-set (see serve --help for the ownership, watchdog, range and "
        "status rules).",
    )
    # listed for help only: cls_env.cli.main hands "serve ..." straight to the server's main
