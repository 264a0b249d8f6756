"""``rpe-train`` and the in-process trainer: the public names of ``rpe_core.training``.

The code lives by role in ``rpe_core.training``: ``loop`` (``train_runs``, ``Trainer``,
``train``), ``seed_run`` (``SeedRun``), ``learner`` (``SeedLearner``, ``SingleAgent``),
``cli`` (``build_parser``, ``config_from_args``, ``main``), ``factory``
(``make_components``), ``rng`` (determinism and RNG states), ``stats`` (``StatsWindow``)
and ``offline`` (``train_offline``). ``python -m rpe_core.trainer`` runs rpe-train.
"""
from __future__ import annotations

import sys

from .config import config_from_run_dir, load_config
from .training.cli import add_config_flags, build_parser, config_from_args, flag_overrides, main
from .training.factory import make_components
from .training.learner import SeedLearner, SingleAgent
from .training.loop import LOG_EVERY, RESUMABLE_OVERRIDES, Trainer, train, train_runs
from .training.rng import default_threads, setup_determinism
from .training.seed_run import SeedRun
from .training.stats import TRAIN_STAT_KEYS, StatsWindow

__all__ = ['LOG_EVERY', 'RESUMABLE_OVERRIDES', 'TRAIN_STAT_KEYS', 'SeedLearner', 'SeedRun',
           'SingleAgent', 'StatsWindow', 'Trainer', 'add_config_flags', 'build_parser',
           'config_from_args', 'config_from_run_dir',
           'default_threads', 'flag_overrides', 'load_config', 'main', 'make_components',
           'setup_determinism', 'train', 'train_runs']

if __name__ == '__main__':
    sys.exit(main())
