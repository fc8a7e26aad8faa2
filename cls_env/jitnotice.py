"""The one-line notice before a cold numba compile, for the Python API.

``gym.make("CLSCollective-v0")`` and the vector env compile their kernels on first use (on
the reference 2-core machine: about 15 s for the single env's make, reset and first step,
about 25 s for the batch kernels of the vector env); numba caches the machine code, so later
processes start at once. Before such a silence one line on stderr says what compiles, once
per process and only when the cache is cold (an index file of a needed kernel is missing:
the check of :mod:`cls_env.cli.progress`, which prints the CLI's own per-command notice and
marks it said here, so a command never prints two).
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

__all__ = ["ENV_KERNELS", "VECTOR_KERNELS", "compile_notice", "mark_said", "silenced"]

#: (package directory relative to the repository, kernel prefix) of the single env's kernels
ENV_KERNELS = (
    ("hardware/emulator", "kernels.emulator_period-"),
    ("cls_env", "period.fused_agent_step-"),
    ("cls_env", "gust.dryden_block-"),
    ("cls_env", "aircraft.heave_step-"),
)
#: the vector env's batch kernels
VECTOR_KERNELS = (("cls_env", "vector.fused_batch_step-"),)

_said: set[str] = set()


def mark_said(what: str) -> None:
    """Record that a notice for ``what`` was printed (by the CLI)."""
    _said.add(what)


@contextmanager
def silenced(what: str):
    """No notice for ``what`` inside the block (one that would be false there); outside it,
    as before."""
    had = what in _said
    _said.add(what)
    try:
        yield
    finally:
        if not had:
            _said.discard(what)


def compile_notice(what: str, seconds: int, kernels, file=None) -> bool:
    """Print ``cls-env: compiling WHAT once (~SECONDS s); later runs start at once`` if one
    of ``kernels`` is not cached and nothing was said for ``what`` yet; return whether it
    was printed."""
    from .cli.progress import _index_files

    if what in _said or os.environ.get("NUMBA_DISABLE_JIT") == "1":
        return False
    _said.add(what)  # checked once per process: a warm cache stays warm (256 envs, one look)
    if all(_index_files(pkg, prefix) for pkg, prefix in kernels):
        return False
    print(f"cls-env: compiling {what} once (~{seconds} s); later runs start at once",
          file=file or sys.stderr, flush=True)  # fmt: skip
    return True
