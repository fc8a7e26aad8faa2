"""The batch's in-kernel noise and gust draws keep a row reproducing a single env.

The kernel draws each row's gusts per step and its sensor noise in the backend's blocks,
ahead by a lead that differs by row (``cls_env.vector`` module doc); a reset without a seed
then draws the same initial state as a single env. Tolerances are the vector env's (tests/cls_env/test_vector.py):
position within 2 encoder counts, height within 1 mm; the first observation after a reset
is the same bit for bit. A full block of ``LANES`` rows runs the vectorised lane kernel.
"""

import gymnasium as gym
import numpy as np
import pytest

import cls_env  # noqa: F401
from cls_env.vector import CLSCollectiveVectorEnv
from hardware.emulator import LANES


def _actions(n_envs, rng, bias=None):
    grip = rng.uniform(-0.15, 0.15, (n_envs, 1))
    if bias is not None:
        grip += np.asarray(bias, dtype=float)[:, None]
    return {
        "grip_force": grip.astype(np.float32),
        "ftr": np.zeros(n_envs, int),
        "ptr": np.zeros(n_envs, int),
        "trim": rng.integers(0, 3, n_envs),
    }


def _assert_streams(vec, i, single):
    """Row ``i``'s random streams are its single twin's: the env generator (gusts, and the
    next reset's draws) in the same state, and the row's unused sensor noise beginning
    with the twin backend's unused block (the row may hold more: it draws ahead)."""
    e = single.unwrapped
    assert vec.envs[i].np_random.bit_generator.state == e.np_random.bit_generator.state
    be = e.backend
    m = be._noise_a.size - be._noise_i
    st = vec.streams
    p0, end = int(st.pos[i]), int(st.end[i])
    assert end - p0 >= m
    np.testing.assert_array_equal(st.noise_accel[i, p0 : p0 + m], be._noise_a[be._noise_i :])
    np.testing.assert_array_equal(st.noise_force[i, p0 : p0 + m], be._noise_f[be._noise_i :])


def _compare(vec, singles, steps, rng, bias=None):
    """Step the rows and their single twins with the same actions (the twins reset by hand
    where the rows autoreset); the numbers agree within the lane kernel's rounding (position
    2 encoder counts, height 1 mm, reward 1e-3), the ends exactly, the streams to the bit.
    Returns the number of autoresets."""
    done = [False] * len(singles)
    resets = 0
    for _ in range(steps):
        a = _actions(len(singles), rng, bias)
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(a)
        for i, e in enumerate(singles):
            if done[i]:  # NEXT_STEP: this step reset the row
                o, _ = e.reset()
                r, t, u, why = 0.0, False, False, None
                resets += 1
                np.testing.assert_array_equal(o, obs_v[i])  # a reset's observation, to the bit
            else:
                o, r, t, u, info = e.step({key: val[i] for key, val in a.items()})
                why = info["termination_reason"]
            assert abs(o[0] - obs_v[i, 0]) <= 20e-6
            assert abs(o[8] - obs_v[i, 8]) <= 1e-3
            assert r == pytest.approx(rew_v[i], abs=1e-3)
            assert (t, u, why) == (term_v[i], trunc_v[i], info_v["termination_reason"][i])
            done[i] = t or u
            _assert_streams(vec, i, e)
    return resets


def test_rows_reproduce_single_envs_across_blocks_and_unseeded_resets():
    n = 3
    vec = CLSCollectiveVectorEnv(n, gust_intensity=0.5)
    singles = [gym.make("CLSCollective-v0", gust_intensity=0.5) for _ in range(n)]
    vec.reset(seed=[5, 6, 7])
    for i, e in enumerate(singles):
        e.reset(seed=5 + i)
    rng = np.random.default_rng(1)
    steps = 2 * vec.envs[0].backend.noise_block_periods // vec.envs[0].n_sub + 10
    _compare(vec, singles, steps, rng)  # crosses every row's first two noise blocks
    # unseeded reset mid-block: each env's generator continues from where a single env's is
    obs_v, _ = vec.reset()
    obs_s = np.stack([e.reset()[0] for e in singles])
    np.testing.assert_array_equal(obs_v, obs_s)
    _compare(vec, singles, 30, rng)
    # a seeded reset after stepping: new generators for every row
    obs_v, _ = vec.reset(seed=[40, 41, 42])
    obs_s = np.stack([e.reset(seed=40 + i)[0] for i, e in enumerate(singles)])
    np.testing.assert_array_equal(obs_v, obs_s)
    _compare(vec, singles, 150, rng)
    vec.close()


def test_rows_that_end_at_different_steps_autoreset_as_single_envs_do():
    """Gusts on and grips biased upwards by row: the rows leave the height band at different
    steps, autoreset (NEXT_STEP) without a seed, and go on reproducing their single twins,
    reset by hand at the same steps; at 50 Hz (20 control periods a step) as well."""
    for agent_hz, steps in ((100, 400), (50, 250)):
        n = 3
        opts = dict(task="hover", gust_intensity=0.5, agent_hz=agent_hz)
        vec = CLSCollectiveVectorEnv(n, **opts)
        singles = [gym.make("CLSCollective-v0", **opts) for _ in range(n)]
        vec.reset(seed=[60, 61, 62])
        for i, e in enumerate(singles):
            e.reset(seed=60 + i)
        resets = _compare(vec, singles, steps, np.random.default_rng(3), bias=[0.5, 0.7, 0.9])
        assert resets >= 3, resets  # every row ended at least once
        vec.close()


def test_a_pickled_vector_env_continues_the_same():
    import copy
    import pickle

    vec = CLSCollectiveVectorEnv(2, gust_intensity=0.5)
    vec.reset(seed=9)
    rng = np.random.default_rng(6)
    for _ in range(30):
        vec.step(_actions(2, rng))
    for twin in (pickle.loads(pickle.dumps(vec)), copy.deepcopy(vec)):
        r = np.random.default_rng(7)
        for _ in range(120):  # across a noise block
            a = _actions(2, r)
            x, y = twin.step(a), vec.step(a)
            for p, q in zip(x[:4], y[:4], strict=True):
                np.testing.assert_array_equal(p, q)
        vec.reset(seed=9)  # the original goes back: both twins start from the same place
        rng = np.random.default_rng(6)
        for _ in range(30):
            vec.step(_actions(2, rng))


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


def test_outcome_from_the_step_grid_equals_the_tasks_functions():
    """The rows' reference height and climb rate come from the task evaluated once on the
    agent-step grid; a row off the grid takes the task's functions. Forcing every step off
    the grid (an empty grid) gives the same observations, rewards and ends to the bit, on
    the vertical manoeuvre (whose reference and climb rate change every step)."""
    opts = dict(task="vertical_manoeuvre", gust_intensity=0.5, reward_options={"climb_rate_weight": 0.5})
    a_vec, b_vec = CLSCollectiveVectorEnv(3, **opts), CLSCollectiveVectorEnv(3, **opts)
    b_vec._grid = b_vec._grid._replace(time_s=np.zeros(0), height_m=np.zeros(0), climb_mps=np.zeros(0))
    a_vec.reset(seed=3)
    b_vec.reset(seed=3)
    rng = np.random.default_rng(4)
    climbing = False
    for _ in range(400):  # into the climb, which starts at 3 s
        act = _actions(3, rng)
        ra, rb = a_vec.step(act), b_vec.step(act)
        for x, y in zip(ra[:4], rb[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        assert list(ra[4]["termination_reason"]) == list(rb[4]["termination_reason"])
        climbing |= bool(np.any(a_vec._out.climb_ref > 0.0))
    assert climbing  # the climb-rate term was live


def test_checked_and_compiled_action_readers_agree():
    """Actions as numpy arrays go through the compiled reader, as lists through the checked
    parser: the same rows step to the same numbers; out-of-range values in arrays still get
    the parser's message and leave the rows as they were."""
    a_vec, b_vec = CLSCollectiveVectorEnv(2), CLSCollectiveVectorEnv(2)
    a_vec.reset(seed=8)
    b_vec.reset(seed=8)
    rng = np.random.default_rng(5)
    for _ in range(20):
        act = _actions(2, rng)
        act["grip_force"][0, 0] = 1.5  # clipped
        listed = {k: v.tolist() for k, v in act.items()}
        ra, rb = a_vec.step(act), b_vec.step(listed)
        np.testing.assert_array_equal(ra[0], rb[0])
        np.testing.assert_array_equal(ra[1], rb[1])
        np.testing.assert_array_equal(ra[4]["action_clipped"], [True, False])
        np.testing.assert_array_equal(rb[4]["action_clipped"], [True, False])
    before = a_vec.sig.copy()
    bad = _actions(2, rng)
    bad["trim"][1] = 3
    with pytest.raises(ValueError, match=r"actions\['trim'\] must be integers in 0..2"):
        a_vec.step(bad)
    bad = _actions(2, rng)
    bad["grip_force"][1, 0] = np.nan
    with pytest.raises(ValueError, match="must be finite"):
        a_vec.step(bad)
    np.testing.assert_array_equal(a_vec.sig, before)
