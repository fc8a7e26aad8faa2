"""The real-time loop runner: pace the host's control loop at the control rate.

Each period ``k`` starts at ``t0 + k Ts`` on an absolute schedule (no drift): the runner
sleeps until shortly before the start (``time.sleep``, with the kernel's timer slack
reduced to 1 us where Linux allows), then spins on ``time.perf_counter_ns`` to the exact
start, runs the period's work and records, into preallocated arrays, how late the start
was and how long the work took. A period whose work ends after its deadline (the next
period's start) is a missed deadline. Nothing is allocated in the loop.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["RealtimeReport", "run_realtime", "reduce_timer_slack", "pin_process", "two_cpus"]

_PR_SET_TIMERSLACK = 29


def reduce_timer_slack(ns: int = 1000) -> bool:
    """Ask Linux for ``ns`` of timer slack (default 50 us) so short sleeps wake on time."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def two_cpus() -> tuple[int, int] | None:
    """Two distinct CPUs this process may run on (the first and the last it is allowed), or
    None where there are fewer or the OS does not let a process choose (not Linux)."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    return (cpus[0], cpus[-1]) if len(cpus) >= 2 else None


def pin_process(pid: int, cpu: int | set[int]) -> bool:
    """Restrict every thread of process ``pid`` (0: this one) to ``cpu`` (a CPU number or a
    set of them, e.g. the mask to restore); True if done.

    A real-time loop and its peer (the CLS2Sim server) on one core each do not preempt each
    other, and each finds its cache warm. Threads started later inherit the mask of the
    thread that starts them. Linux only (``/proc/<pid>/task``); elsewhere a no-op.
    """
    if not hasattr(os, "sched_setaffinity"):
        return False
    task_dir = f"/proc/{pid or os.getpid()}/task"
    try:
        tids = [int(t) for t in os.listdir(task_dir)]
    except OSError:
        return False
    mask = {cpu} if isinstance(cpu, int) else set(cpu)
    done = False
    for tid in tids:
        try:
            os.sched_setaffinity(tid, mask)
            done = True
        except OSError:  # a thread that has just ended, or not permitted
            pass
    return done


@dataclass(frozen=True)
class RealtimeReport:
    """Lateness of each period's start and its work time, in seconds."""

    period_s: float
    n_periods: int
    lateness_s: np.ndarray
    work_s: np.ndarray
    missed: int
    timer_slack_reduced: bool

    def _pct(self, a: np.ndarray) -> dict[str, float]:
        return {
            "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)),
            "p99.9": float(np.percentile(a, 99.9)),
            "max": float(a.max()),
        }

    def summary(self) -> dict:
        return {
            "period_s": self.period_s,
            "n_periods": self.n_periods,
            "missed_deadlines": self.missed,
            "missed_fraction": self.missed / self.n_periods,
            "lateness_s": self._pct(self.lateness_s),
            "work_s": self._pct(self.work_s),
            "timer_slack_reduced": self.timer_slack_reduced,
        }

    def text(self) -> str:
        s = self.summary()
        lat, wk = s["lateness_s"], s["work_s"]

        def us(d):
            return "  ".join(f"{k} {v * 1e6:8.1f}" for k, v in d.items())

        return (
            f"{self.n_periods} periods of {self.period_s * 1e3:g} ms: {self.missed} missed deadlines "
            f"({100 * s['missed_fraction']:.3f} %)\n"
            f"  start lateness us: {us(lat)}\n"
            f"  work time us:      {us(wk)}"
        )

    def histogram_png(self, path: str) -> None:
        """Histogram of lateness and work time (needs matplotlib: the ``plots`` extra)."""
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise RuntimeError('plots need matplotlib: pip install "cls-env[plots]"') from exc
        fig, ax = plt.subplots(figsize=(7, 4))
        bins = np.linspace(
            0, max(self.period_s, float(self.work_s.max()), float(self.lateness_s.max())) * 1e6, 80
        )
        ax.hist(self.lateness_s * 1e6, bins=bins, alpha=0.6, label="start lateness")
        ax.hist(self.work_s * 1e6, bins=bins, alpha=0.6, label="work time")
        ax.axvline(self.period_s * 1e6, color="k", ls="--", label="deadline")
        ax.set_yscale("log")
        ax.set_xlabel("us")
        ax.set_ylabel("periods")
        ax.set_title(f"real-time loop, {self.missed} of {self.n_periods} deadlines missed")
        ax.legend()
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("lateness_s")
        d.pop("work_s")
        d.update(self.summary())
        return d


def run_realtime(
    work: Callable[[int], object],
    n_periods: int,
    period_s: float = 1e-3,
    *,
    spin_s: float = 150e-6,
    warmup_periods: int = 0,
) -> RealtimeReport:
    """Call ``work(k)`` at ``t0 + k period_s`` for ``k < n_periods`` and report the timing.

    ``warmup_periods`` are run first, unpaced and unrecorded (compilation, caches).
    """
    if not (isinstance(n_periods, int) and n_periods > 0):
        raise ValueError(f"n_periods must be a positive integer, got {n_periods!r}")
    if not (math.isfinite(period_s) and 10e-6 <= period_s <= 1.0):
        raise ValueError(f"period_s must be in [10 us, 1 s], got {period_s!r}")
    if not 0 <= spin_s < period_s:
        raise ValueError(f"spin_s must be in [0, period_s), got {spin_s!r}")
    slack = reduce_timer_slack()
    for k in range(warmup_periods):
        work(-1 - k)
    late = np.empty(n_periods, dtype=np.int64)
    dur = np.empty(n_periods, dtype=np.int64)
    T = int(round(period_s * 1e9))
    spin = int(spin_s * 1e9)
    clock = time.perf_counter_ns
    sleep = time.sleep
    t0 = clock() + T
    missed = 0
    for k in range(n_periods):
        start = t0 + k * T
        now = clock()
        if start - now > spin:
            sleep((start - now - spin) * 1e-9)
        while clock() < start:
            pass
        s = clock()
        work(k)
        e = clock()
        late[k] = s - start
        dur[k] = e - s
        if e > start + T:
            missed += 1
    return RealtimeReport(period_s, n_periods, late * 1e-9, dur * 1e-9, missed, slack)
