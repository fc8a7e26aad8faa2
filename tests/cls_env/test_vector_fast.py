"""The batch's block-wise noise and gust draws keep a row reproducing a single env.

Rows draw sensor noise and gust for up to ``NOISE_STEPS`` agent steps at a time
(``cls_env.vector`` module doc); a reset without a seed rewinds the row's generator to
where a single env's would be. Tolerances are the vector env's (tests/cls_env/test_vector.py):
position within 2 encoder counts, height within 1 mm; the first observation after a reset
is the same bit for bit. A full block of ``LANES`` rows runs the vectorised lane kernel.
"""

import gymnasium as gym
import numpy as np
import pytest

import cls_env  # noqa: F401
from cls_env.vector import NOISE_STEPS, CLSCollectiveVectorEnv
from hardware.emulator import LANES


def _actions(n_envs, rng):
    return {
        "grip_force": rng.uniform(-0.15, 0.15, (n_envs, 1)).astype(np.float32),
        "ftr": np.zeros(n_envs, int),
        "ptr": np.zeros(n_envs, int),
        "trim": rng.integers(0, 3, n_envs),
    }


def _compare(vec, singles, steps, rng):
    for _ in range(steps):
        a = _actions(len(singles), rng)
        obs_v, rew_v, *_ = vec.step(a)
        for i, e in enumerate(singles):
            o, r, *_ = e.step({key: val[i] for key, val in a.items()})
            assert abs(o[0] - obs_v[i, 0]) <= 20e-6
            assert abs(o[8] - obs_v[i, 8]) <= 1e-3
            assert r == pytest.approx(rew_v[i], abs=1e-3)


def test_rows_reproduce_single_envs_across_blocks_and_unseeded_resets():
    n = 3
    vec = CLSCollectiveVectorEnv(n, gust_intensity=0.5)
    singles = [gym.make("CLSCollective-v0", gust_intensity=0.5) for _ in range(n)]
    vec.reset(seed=[5, 6, 7])
    for i, e in enumerate(singles):
        e.reset(seed=5 + i)
    rng = np.random.default_rng(1)
    _compare(vec, singles, NOISE_STEPS + 10, rng)  # crosses every row's first refill
    # unseeded reset mid-block: each env's generator continues from where a single env's is
    obs_v, _ = vec.reset()
    obs_s = np.stack([e.reset()[0] for e in singles])
    np.testing.assert_array_equal(obs_v, obs_s)
    _compare(vec, singles, 30, rng)
    vec.close()


def test_rows_of_a_full_lane_block_reproduce_single_envs():
    """A block of ``LANES`` rows runs the vectorised lane kernel (and one more row, a block
    of its own); each row still reproduces its single env (which runs the one-emulator
    kernel), within the same tolerances."""
    n = LANES + 1
    vec = CLSCollectiveVectorEnv(n, gust_intensity=0.5)
    singles = [gym.make("CLSCollective-v0", gust_intensity=0.5) for _ in range(n)]
    vec.reset(seed=list(range(20, 20 + n)))
    for i, e in enumerate(singles):
        e.reset(seed=20 + i)
    _compare(vec, singles, 40, np.random.default_rng(2))
    vec.close()
