"""Determinism and the RNG states a checkpoint carries (numpy, Python, torch threads)."""
from __future__ import annotations

import os
import random

import numpy as np
import torch


def available_cores() -> int:
    """The cores this process may run on (its affinity mask)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:            # not on Linux
        return max(1, os.cpu_count() or 1)


def default_threads() -> int:
    """torch threads of a run: ``OMP_NUM_THREADS`` when set, else 1.

    One thread per process, because a second one mostly waits (HalfCheetah-v5 TD3 update,
    2 cores): 168 updates/s on 1 thread; on 2 threads 215-232 with OpenMP's spinning
    waits but 5.8 while two other processes use the cores, and 101-112 with passive
    waits (144 under that load). One thread is never far from the best and never
    collapses; ``rpe-train --seeds`` uses the other cores with one process per core."""
    env = os.environ.get('OMP_NUM_THREADS', '').strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return 1


def setup_determinism(threads: int | None = None) -> None:
    """Fix torch's thread count (None or 0: ``default_threads()``) and deterministic kernels."""
    os.environ.setdefault('CUBLAS_WORKSPACE_CONFIG', ':4096:8')
    if not threads or threads <= 0:
        threads = default_threads()
    if torch.get_num_threads() != threads:
        torch.set_num_threads(int(threads))
    torch.use_deterministic_algorithms(True, warn_only=True)


def generator_state(gen: np.random.Generator) -> dict:
    """A numpy Generator's state as plain JSON types."""
    return gen.bit_generator.state


def python_rng_state() -> list:
    v, internal, gauss = random.getstate()
    return [v, list(internal), gauss]


def set_python_rng_state(s) -> None:
    random.setstate((s[0], tuple(s[1]), s[2]))
