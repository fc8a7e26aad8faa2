"""Plots of a recorded run (matplotlib, imported lazily; ``pip install "cls-env[plots]"``).

* :func:`plot_force` — the pilot's force at the grip against the feel spec's reference with
  its set-valued band (and the identified reference, if judged), from the breakout on marked
  (paper Figure 22), from :func:`cls_env.fidelity.force_comparison`;
* :func:`plot_lever` — lever position and trim (anchor) position, with the detent;
* :func:`plot_height` — height against the task reference with the desired and adequate
  bands of its height standard;
* :func:`plot_trajectory_3d` — the 3-D flight path (paper Figures 18–21): horizontal path
  from the task's scripted autopilot (:meth:`horizontal_trajectory`) and the flown height;
* :func:`save_run_plots` — all of them as PNG files.

Every function takes the recording (``env.unwrapped.recorded_arrays()``) and returns the
matplotlib ``Figure``; the Agg backend is used when none is selected, so this works headless.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from .tasks import FT_TO_M

__all__ = ["plot_force", "plot_lever", "plot_height", "plot_trajectory_3d", "save_run_plots"]


def _plt():
    try:
        import matplotlib
    except ModuleNotFoundError as exc:  # pragma: no cover - depends on the installation
        raise ModuleNotFoundError(
            'cls_env.plots needs matplotlib; install it with pip install "cls-env[plots]"'
        ) from exc
    if "matplotlib.pyplot" not in __import__("sys").modules:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _get(rec: Mapping[str, np.ndarray], *names: str) -> list[np.ndarray]:
    missing = [n for n in names if n not in rec]
    if missing:
        raise ValueError(f"recording is missing {missing}; record the run with record=True")
    return [np.asarray(rec[n], dtype=float) for n in names]


def plot_force(
    rec: Mapping[str, np.ndarray],
    breakout_time_s: float | None = None,
    title: str = "",
    comparison: Mapping[str, np.ndarray] | None = None,
    rendering: Mapping[str, np.ndarray] | None = None,
):
    """Pilot force vs reference force at the FRP (paper Figure 22).

    ``comparison`` (:func:`cls_env.fidelity.force_comparison` against the spec) gives the
    curves of the verdict; ``rendering`` adds the identified reference. Without them the
    recording's live signals are drawn (the hinge force and the host's configured reference,
    ``reference_force_N``), which is no verdict.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    if comparison is not None:
        t, f, ref, band = (
            np.asarray(comparison[k], float) for k in ("time_s", "pilot_N", "reference_N", "band_N")
        )
        f_label, r_label = "pilot force at the grip (3 Hz filtered)", "feel spec reference"
    else:
        t, f, ref, band = _get(
            rec, "time_s", "force_frp_filtered_N", "reference_force_N", "reference_force_band_N"
        )
        f_label, r_label = "measured hinge force (3 Hz filtered)", "host's reference force feedback"
    ax.fill_between(
        t, ref - band, ref + band, color="tab:red", alpha=0.15, lw=0, label="reference band (set-valued)"
    )
    ax.plot(t, f, color="tab:blue", lw=1.0, label=f_label)
    ax.plot(t, ref, color="tab:red", lw=1.0, label=r_label)
    if rendering is not None:
        ax.plot(
            np.asarray(rendering["time_s"], float), np.asarray(rendering["reference_N"], float),
            color="tab:green", lw=0.8, ls="--", label="identified reference (rendering fidelity)",
        )  # fmt: skip
    if breakout_time_s is not None and np.isfinite(breakout_time_s):
        ax.axvline(breakout_time_s, color="k", ls=":", lw=0.8, label="breakout (comparison starts)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force at the FRP [N]")
    ax.set_title(title or "Pilot force and reference force feedback at the FRP")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def plot_lever(rec: Mapping[str, np.ndarray], detent_half_width_m: float = 0.5e-3, title: str = ""):
    """Lever position and trim (anchor) position [mm]."""
    plt = _plt()
    t, x, tr = _get(rec, "time_s", "position_frp_m", "trim_position_frp_m")
    fig, ax = plt.subplots(figsize=(9, 3.5))
    w = detent_half_width_m * 1e3
    ax.fill_between(t, tr * 1e3 - w, tr * 1e3 + w, color="tab:green", alpha=0.2, lw=0, label="detent")
    ax.plot(t, tr * 1e3, color="tab:green", lw=1.0, label="trim (anchor)")
    ax.plot(t, x * 1e3, color="tab:blue", lw=1.0, label="lever at the FRP")
    if "spring_released" in rec:
        rel = np.asarray(rec["spring_released"], float) > 0.5
        if np.any(rel):
            ax.fill_between(
                t,
                0,
                1,
                where=rel,
                transform=ax.get_xaxis_transform(),
                color="tab:orange",
                alpha=0.12,
                lw=0,
                label="spring released (FTR/PTR)",
            )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [mm]")
    ax.set_title(title or "Lever and anchor")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def plot_height(rec: Mapping[str, np.ndarray], task: Any, title: str = ""):
    """Height against the task's reference and its desired/adequate height bands."""
    plt = _plt()
    t, h = _get(rec, "time_s", "aircraft_height_m")
    ref = np.asarray(task.reference_height_m(t), dtype=float)
    std = task.standard("height")
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.fill_between(
        t,
        ref - std.adequate * FT_TO_M,
        ref + std.adequate * FT_TO_M,
        color="tab:orange",
        alpha=0.15,
        lw=0,
        label=f"adequate ±{std.adequate:g} ft",
    )
    ax.fill_between(
        t,
        ref - std.desired * FT_TO_M,
        ref + std.desired * FT_TO_M,
        color="tab:green",
        alpha=0.25,
        lw=0,
        label=f"desired ±{std.desired:g} ft",
    )
    for lo, hi in task.scored_windows_s():
        ax.axvspan(lo, hi, color="k", alpha=0.04, lw=0)
    ax.plot(t, ref, color="k", lw=0.8, ls="--", label="reference")
    ax.plot(t, h, color="tab:blue", lw=1.0, label="height")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("height [m]")
    ax.set_title(title or f"Height, {task.name} (scored windows shaded)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def plot_trajectory_3d(rec: Mapping[str, np.ndarray], task: Any, title: str = "", every: int = 50):
    """3-D flight path: autopilot's horizontal path and the flown height (Figures 18–21)."""
    plt = _plt()
    t, h = _get(rec, "time_s", "aircraft_height_m")
    t, h = t[::every], h[::every]
    x, y, _ = task.horizontal_trajectory(t)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(np.asarray(y), np.asarray(x), h, color="tab:blue", lw=1.2)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_zlabel("height [m]")
    ax.set_title(title or f"Flight path, {task.name}")
    fig.tight_layout()
    return fig


def save_run_plots(
    rec: Mapping[str, np.ndarray],
    task: Any,
    out_dir: str | os.PathLike[str],
    prefix: str = "run",
    breakout_time_s: float | None = None,
    detent_half_width_m: float = 0.5e-3,
    comparison: Mapping[str, np.ndarray] | None = None,
    rendering: Mapping[str, np.ndarray] | None = None,
) -> list[str]:
    """Write the force, lever, height and (pirouette, circuit) 3-D plots as PNG; return the paths."""
    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    figs = {
        "force": plot_force(rec, breakout_time_s, comparison=comparison, rendering=rendering),
        "lever": plot_lever(rec, detent_half_width_m),
        "height": plot_height(rec, task),
    }
    if task.name in ("pirouette", "circuit"):
        figs["trajectory3d"] = plot_trajectory_3d(rec, task)
    paths = []
    for name, fig in figs.items():
        p = os.path.join(os.fspath(out_dir), f"{prefix}_{name}.png")
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
