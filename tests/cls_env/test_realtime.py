"""The real-time loop runner: absolute schedule, lateness and miss accounting."""

import time

import numpy as np
import pytest

from cls_env.cli.bench_loop import run_bench_loop
from cls_env.realtime import pin_process, run_realtime, two_cpus


def test_schedule_is_absolute_and_reports_percentiles():
    starts = []
    rep = run_realtime(lambda k: starts.append(time.perf_counter_ns()), 200, 2e-3)
    d = np.diff(np.array(starts)) * 1e-9
    # no drift: 199 periods take 199 x 2 ms within a few periods' jitter
    assert abs((starts[-1] - starts[0]) * 1e-9 - 199 * 2e-3) < 4e-3
    assert np.median(d) == pytest.approx(2e-3, abs=2e-4)
    s = rep.summary()
    assert s["n_periods"] == 200 and set(s["lateness_s"]) == {"p50", "p99", "p99.9", "max"}
    assert rep.lateness_s.shape == (200,) and np.all(rep.work_s >= 0)


def test_overlong_work_counts_as_missed_deadline():
    # every 10th period works 3 ms in a 2 ms period: at least those 10 miss
    rep = run_realtime(lambda k: time.sleep(3e-3) if k % 10 == 0 else None, 100, 2e-3)
    assert rep.missed >= 10
    assert rep.work_s.max() >= 3e-3


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="n_periods"):
        run_realtime(lambda k: None, 0)
    with pytest.raises(ValueError, match="period_s"):
        run_realtime(lambda k: None, 10, 5.0)


def test_bench_loop_runs_on_the_emulator(tmp_path):
    res = run_bench_loop("emulator", seconds=0.5, out=str(tmp_path), json_out=True)
    assert res["n_periods"] == 500 and "missed_fraction" in res
    assert (tmp_path / "bench_loop_emulator.png").stat().st_size > 5000


@pytest.mark.slow
def test_bench_loop_runs_over_udp_with_a_server_process():
    import os

    before = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    res = run_bench_loop("udp", seconds=1.0, json_out=True)
    assert res["link"]["exchanges"] >= 1000
    assert res["link"]["received"] > 0
    if two_cpus() is not None:  # one core each, and this process's mask given back
        assert res["pinned_cpus"] == {"server": two_cpus()[1], "loop": two_cpus()[0]}
        assert os.sched_getaffinity(0) == before


needs_two_cpus = pytest.mark.skipif(two_cpus() is None, reason="needs Linux and two allowed CPUs")


@needs_two_cpus
def test_pin_process_restricts_every_thread_and_restores():
    import os
    import threading

    before = os.sched_getaffinity(0)
    cpu = two_cpus()[1]
    stop = threading.Event()
    t = threading.Thread(target=stop.wait, daemon=True)
    t.start()  # a thread that exists before the pinning
    try:
        assert pin_process(0, cpu)
        for tid in os.listdir(f"/proc/{os.getpid()}/task"):
            assert os.sched_getaffinity(int(tid)) == {cpu}
    finally:
        assert pin_process(0, before)
        stop.set()
        t.join()
    assert os.sched_getaffinity(0) == before


def test_two_cpus_are_distinct_allowed_cpus():
    import os

    pair = two_cpus()
    if pair is None:
        assert not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2
    else:
        assert pair[0] != pair[1] and set(pair) <= os.sched_getaffinity(0)
