"""Plots of a recorded run, on a synthetic recording (headless Agg backend)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from cls_env.plots import plot_force, plot_height, plot_lever, plot_trajectory_3d, save_run_plots  # noqa: E402
from cls_env.tasks import make_task  # noqa: E402


def _rec(task, n=4000):
    t = (np.arange(n) + 1) * 1e-3 * task.duration_s * 1000 / n
    f = 10 * np.sin(t)
    return {
        "time_s": t,
        "force_frp_filtered_N": f,
        "reference_force_N": f + 0.1,
        "reference_force_band_N": np.full(n, 0.5),
        "position_frp_m": 0.01 * np.sin(t),
        "trim_position_frp_m": np.zeros(n),
        "spring_released": (t > t[-1] / 2).astype(float),
        "aircraft_height_m": np.asarray(task.reference_height_m(t)) + 0.1,
    }


def test_each_plot_returns_a_figure_with_the_expected_curves():
    task = make_task("pirouette")
    rec = _rec(task)
    fig = plot_force(rec, breakout_time_s=1.0)
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert "host's reference force feedback" in labels and any("measured" in lab for lab in labels)
    cmp = {"time_s": rec["time_s"], "pilot_N": rec["force_frp_filtered_N"], "reference_N": rec["reference_force_N"],
           "band_N": rec["reference_force_band_N"]}  # fmt: skip
    fig = plot_force(rec, 1.0, comparison=cmp, rendering=cmp)
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert "feel spec reference" in labels and "pilot force at the grip (3 Hz filtered)" in labels
    assert "identified reference (rendering fidelity)" in labels
    assert plot_lever(rec).axes and plot_height(rec, task).axes and plot_trajectory_3d(rec, task).axes


def test_save_run_plots_writes_pngs_and_3d_only_for_pirouette_and_circuit(tmp_path):
    paths = save_run_plots(_rec(make_task("circuit")), make_task("circuit"), tmp_path, "c")
    assert len(paths) == 4 and all(p.endswith(".png") for p in paths)
    paths = save_run_plots(_rec(make_task("hover")), make_task("hover"), tmp_path, "h")
    assert len(paths) == 3


def test_missing_signal_is_a_value_error():
    with pytest.raises(ValueError, match="reference_force_N"):
        plot_force({"time_s": np.arange(3.0), "force_frp_filtered_N": np.zeros(3)})
