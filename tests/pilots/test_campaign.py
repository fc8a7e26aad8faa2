"""Campaign runner: 50 sampled runs with progress and summary, identical on rerun and
through a Dask executor (LocalCluster, 2 worker processes)."""

from __future__ import annotations

import csv
import math

import pytest

from pilots.base import FlightSetup
from pilots.campaign import RunSpec, grid, random_sample, run_campaign

#: short runs: the hover with a 1 s deceleration and a 2 s hold (3 s) for the OCM and the
#: do-nothing pilot, the doublet feel test on the test stand for the scripted one
SHORT = {"hover": {"deceleration_s": 1.0, "hold_s": 2.0}}


def _specs(n: int = 50):
    return random_sample(
        n, seed=11, tasks=("hover",), pilots=("ocm", "none", "doublet"), hand_fraction=0.2, task_options=SHORT
    )


def _same(rows_a, rows_b):
    assert len(rows_a) == len(rows_b)
    for a, b in zip(rows_a, rows_b, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            va, vb = a[k], b[k]
            if isinstance(va, float) and math.isnan(va):
                assert isinstance(vb, float) and math.isnan(vb), k
            else:
                assert va == vb, (a["index"], k, va, vb)


def test_random_sample_is_reproducible_and_within_ranges():
    a, b = _specs(20), _specs(20)
    assert [repr(s) for s in a] == [repr(s) for s in b]
    for s in a:
        assert 50.0 <= s.setup.arm_stiffness_N_per_m <= 1000.0 and 1.0 <= s.setup.arm_mass_kg <= 3.0
        assert 0.05 <= s.setup.damping_setting <= 0.3


def test_grid_expands_the_pirouette_into_both_cases():
    specs = grid(tasks=("hover", "pirouette"), pilots=("ocm", "none"), seeds=range(2))
    assert len(specs) == (1 + 2) * 2 * 2
    assert {s.setup.variant for s in specs if s.setup.task == "pirouette"} == {"against_spring", "ftr_held"}


def test_bad_specs_are_value_errors():
    with pytest.raises(ValueError, match="unknown pilot"):
        RunSpec(FlightSetup(), "ace", 0)
    with pytest.raises(ValueError, match="non-empty"):
        run_campaign([])
    with pytest.raises(ValueError, match="n must be"):
        random_sample(0)


@pytest.mark.slow
def test_campaign_of_50_runs_is_identical_on_rerun_and_through_dask(tmp_path, capsys):
    specs = _specs(50)
    first = run_campaign(specs, max_workers=2, csv_path=tmp_path / "c.csv", progress=True, summary=True)
    out = capsys.readouterr()
    assert "campaign" in out.err and "50/50" in out.err  # tqdm progress bar on stderr
    assert "50 runs" in out.out and "hover" in out.out  # printed summary
    with open(tmp_path / "c.csv") as f:
        assert len(list(csv.DictReader(f))) == 50
    assert [r["index"] for r in first.rows] == list(range(50))
    assert {r["pilot"] for r in first.rows} == {"ocm", "none", "doublet"}
    assert any(r["action_mode"] == "hand" for r in first.rows)

    again = run_campaign(specs, max_workers=2, progress=False, summary=False)
    _same(first.rows, again.rows)

    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with distributed.Client(cluster) as client:
            via_dask = run_campaign(specs, client, progress=False, summary=False)
    _same(first.rows, via_dask.rows)


def test_campaign_runs_judge_against_the_base_spec_and_unit():
    from cls_env.feel_spec import FeelSpec
    from pilots.base import FlightSetup
    from pilots.campaign import grid, run_campaign

    base = FlightSetup(
        feel_spec=FeelSpec.nominal("fly-by-wire"), cls_overrides={"feel.reference_mass_kg": 68.6}
    )
    specs = grid(tasks=("hover",), pilots=("sweep",), seeds=(0,), base=base)
    rows = run_campaign(specs, max_workers=1, progress=False).rows
    assert rows[0]["force_error_status"] == "fail" and rows[0]["force_error_mean_N"] > 2.0
