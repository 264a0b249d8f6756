"""The replay strategies, one module per family (as TorchRL splits its samplers): the paper's uniform, PER, LAP, LA3P, MaPER, RPE-PER, and the
paper's two future-work variants, signed RPE (``signed_rpe``) and entropy RPE (``entropy_rpe``),
and the EMCN critic under uniform sampling (``emcn_uniform``, the ablation).

Each class implements both halves of ``ReplayStrategy`` (see api.py): the sampling half
(priorities in a sum tree, IS weights, roles) and the learning half (priorities from the
critics' errors, the per-sample TD loss). Forms follow the table in the algorithm spec.

Conventions shared by all strategies:

* ``update_priorities`` receives FINAL priorities (already raised to alpha), exactly what
  ``compute_priorities`` returns, so the replay side never needs to know the formula.
* New transitions enter with the running maximum priority (``SumTree.max_value``, starts
  at 1.0) so each is likely to be replayed at least once before it is scored.
* ``td_loss`` maps the twin critics' TD errors (2, B) to per-sample losses (2, B); the
  agents sum over the critics, apply IS weights and average.
* Every default is the paper's where it states one, else the authors' reference code's
  (the source is in each docstring); ``config.PRESETS`` switches to the reference code's.

Modules: ``base`` (losses, uniform, EMCN uniform, the proportional base), ``per``, ``lap`` (LAP, LA3P),
``maper``, ``rpe`` (RPE-PER, signed RPE, entropy RPE), ``factory`` (``make_strategy``).
"""
from .base import (BETA_SCHEDULES, EMCNUniformStrategy, UniformStrategy, lap_loss, mse_loss,
                   pal_loss)
from .factory import KNOWN_OPTIONS, STRATEGY_NAMES, make_strategy, option_sources
from .lap import LA3PStrategy, LAPStrategy
from .maper import MaPERStrategy
from .per import PERStrategy
from .rpe import EntropyRPEStrategy, RPEPERStrategy, SignedRPEStrategy

__all__ = ['BETA_SCHEDULES', 'KNOWN_OPTIONS', 'STRATEGY_NAMES', 'EMCNUniformStrategy',
           'EntropyRPEStrategy',
           'LA3PStrategy', 'LAPStrategy', 'MaPERStrategy', 'PERStrategy', 'RPEPERStrategy',
           'SignedRPEStrategy', 'UniformStrategy', 'lap_loss', 'make_strategy', 'mse_loss',
           'option_sources', 'pal_loss']
