"""Determinism and the RNG states a checkpoint carries (numpy, Python, torch threads)."""
from __future__ import annotations

import os
import random

import numpy as np
import torch


def default_threads() -> int:
    """Torch's own default: ``OMP_NUM_THREADS`` when set, else the cores this process may
    run on. Independent of any earlier ``torch.set_num_threads`` in the process."""
    env = os.environ.get('OMP_NUM_THREADS', '').strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:            # not on Linux
        return max(1, os.cpu_count() or 1)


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
