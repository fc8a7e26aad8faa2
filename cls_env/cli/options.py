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
