"""MaPER (Oh et al. 2022): model-augmented priorities and critic."""
from __future__ import annotations

import numpy as np

from ..api import CriticErrors
from .base import _Proportional, _twin


class MaPERStrategy(_Proportional):
    """MaPER (Oh et al. 2022) with a model-augmented critic (MaCN).

    p = (mean_k [xi1 td_k^2 + xi2 reward_err_k^2 + xi3 state_err_k] + 1e-6)^0.7: the
    critic's own loss weights xi = ``CriticErrors.xi`` (all 1 if absent) weight the three
    errors, so MaPER scores a transition by the same mix that it trains on. MSE loss; the
    Q target uses the PREDICTED reward. IS weights with beta constant at 0.4 (the RPE-PER
    paper: beta 0.4 "as described in" MaPER); the MaPER authors' code uses 1.0
    (``beta0=1.0``, the reference preset).
    """

    name = 'maper'
    alpha = 0.7
    eps = 1e-6
    default_beta0 = 0.4
    default_beta_schedule = 'constant'
    uses_model_heads = True
    q_target_uses_predicted_reward = True

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        td = _twin(errors, 'td')
        reward_err = _twin(errors, 'reward_err')
        state_err = _twin(errors, 'state_err')
        xi1, xi2, xi3 = errors.xi if errors.xi is not None else (1.0, 1.0, 1.0)
        score = (xi1 * td ** 2 + xi2 * reward_err ** 2 + xi3 * state_err).mean(axis=0)
        return ((score + self.eps) ** self.alpha).astype(np.float32)
