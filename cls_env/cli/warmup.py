"""``cls-env warmup``: compile every numba kernel once, for images and CI caches.

numba compiles the kernels on first use and caches the machine code beside the sources
(or under ``NUMBA_CACHE_DIR``); a fresh container or CI runner pays the compile on its first
run (the single env about 12 s, the batch and the qualification rig more). ``warmup`` runs
each part once on a tiny case so that later runs start at once: build it into an image,
or run it before caching ``NUMBA_CACHE_DIR`` in CI (README, "Speed").
"""

from __future__ import annotations

import argparse
import sys
import time

from .options import add_command

#: the parts, in order, with what each compiles
PARTS = {
    "env": "the single env (gym.make, reset, step: emulator, drive model, gearing, aircraft)",
    "host": "the period-by-period host loop (the UDP path, with the emulator)",
    "vector": "the vector env's batch kernels",
    "qualify": "the qualification rig and the reference feel (qualify, tune)",
    "identify": "the emulator's long runs (identify)",
}

WARMUP_EXAMPLES = """
cls-env warmup                       compile everything once (a Docker image's build step)
cls-env warmup --only env vector     only what gym.make and the vector env need
NUMBA_CACHE_DIR=.numba cls-env warmup   fill a cache directory that CI keeps between runs
"""


def _env() -> None:
    import gymnasium as gym

    import cls_env  # noqa: F401

    env = gym.make("CLSCollective-v0")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


def _host() -> None:
    from cls_env.env import CLSCollectiveEnv

    env = CLSCollectiveEnv(fused=False)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


def _vector() -> None:
    from cls_env.vector import CLSCollectiveVectorEnv

    env = CLSCollectiveVectorEnv(2)
    env.reset(seed=0)
    a = env.action_space.sample()
    env.step(a)
    env.step({**a, "grip_force": a["grip_force"].astype(float)})  # the compiled reader's other dtype
    env.close()


def _qualify() -> None:
    from cls_env.qualification import QualificationOptions, qualify_emulator

    qualify_emulator(options=QualificationOptions(damping_settings=(0.1,)))


def _identify() -> None:
    from hardware.backend import Commands
    from hardware.emulator import EmulatorBackend
    from hardware.params import EmulatorConfig

    EmulatorBackend(EmulatorConfig()).run(Commands(), 0.0, n_periods=10)


_RUN = {"env": _env, "host": _host, "vector": _vector, "qualify": _qualify, "identify": _identify}


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "warmup",
        help="compile every numba kernel once (for container images and CI caches)",
        description="Compile the numba kernels once so that later runs start at once: the "
        "single env, the host loop of the UDP path, the vector env, the qualification rig and the "
        "emulator's long runs, each on a tiny case. numba caches the machine code beside the "
        "sources, or under NUMBA_CACHE_DIR when it is set; the cache is keyed by the sources' "
        "content and directory, so it serves every later run of the same checkout.",
        examples=WARMUP_EXAMPLES,
    )
    p.add_argument(
        "--only",
        nargs="+",
        choices=list(PARTS),
        metavar="PART",
        default=list(PARTS),
        help="the parts to compile: " + "; ".join(f"{k}: {v}" for k, v in PARTS.items())
        + " (default: all)",
    )

    def _run(a: argparse.Namespace) -> int:
        t_all = time.perf_counter()
        for name in dict.fromkeys(a.only):  # in the order given, each once
            t0 = time.perf_counter()
            _RUN[name]()
            print(f"  {name:<9s}{time.perf_counter() - t0:6.1f} s  {PARTS[name]}", file=sys.stderr, flush=True)
        print(f"cls-env warmup: done in {time.perf_counter() - t_all:.1f} s; later runs start at once",
              file=sys.stderr)  # fmt: skip
        return 0

    p.set_defaults(func=_run)
