"""Determinism and the RNG states a checkpoint carries (numpy, Python, torch threads)."""
from __future__ import annotations

import os
import random

import numpy as np
import torch

from .threads import AUTO


def available_cores() -> int:
    """The cores this process may run on (its affinity mask)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:            # not on Linux
        return max(1, os.cpu_count() or 1)


def default_threads() -> int:
    """torch threads of a run without ``--threads``: ``OMP_NUM_THREADS`` when set (pinned),
    else ``threads.AUTO`` (adaptive: one thread or all cores, whichever updates faster;
    ``training/threads.py`` says why no fixed count is right)."""
    env = os.environ.get('OMP_NUM_THREADS', '').strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return AUTO


def setup_determinism(threads: int | None = None) -> None:
    """Deterministic kernels, and torch's thread count pinned to ``threads`` (None or 0:
    ``default_threads()``; adaptive: one, where an adaptive run starts)."""
    os.environ.setdefault('CUBLAS_WORKSPACE_CONFIG', ':4096:8')
    if not threads or threads <= 0:
        threads = default_threads() or 1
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
