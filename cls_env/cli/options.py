"""Options that several subcommands share."""

from __future__ import annotations

import argparse

CLS_SET_HELP = (
    "override a field of the emulated CLS by its dotted path, a fault or a mistuning: e.g. "
    "feel.reference_mass_kg=70, profile.preload_N=4.8, lever.backlash_mm=3, faults.latency_ms=120, "
    "faults.force_gain=1.15, faults.torque_disturbance_Nm=0.75; repeatable. Never changes the feel spec"
)


def add_cls_set(p: argparse.ArgumentParser) -> None:
    """``--cls-set PATH=VALUE`` (repeatable), parsed later by :func:`hardware.overrides.parse_assignments`."""
    p.add_argument("--cls-set", metavar="PATH=VALUE", action="append", default=[], help=CLS_SET_HELP)


def add_message_id(p: argparse.ArgumentParser) -> None:
    """``--no-message-id`` (the vendor's default framing) and the old ``--message-id`` (a no-op:
    message ids are on by default). Read the result as ``not args.no_message_id``."""
    p.add_argument(
        "--no-message-id", action="store_true",
        help="CLS2Sim without its Message Identifier option (the vendor's default framing); replies "
        "are then matched by a stricter rule, see the README. Default: message ids on",
    )  # fmt: skip
    p.add_argument(
        "--message-id", action="store_true", help=argparse.SUPPRESS
    )  # the default; kept for old scripts
