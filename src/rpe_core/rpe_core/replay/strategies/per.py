"""PER (Schaul et al. 2016) on the twin critics."""
from __future__ import annotations

import numpy as np

from ..api import CriticErrors
from .base import _Proportional, _twin


class PERStrategy(_Proportional):
    """PER (Schaul et al. 2016) on the twin critics: p = (max(|td1|, |td2|) + eps)^0.6.

    eps = 1e-6 is added before the exponent, as in Schaul's p = |delta| + eps, so no
    transition gets priority 0.
    """

    name = 'per'
    alpha = 0.6
    eps = 1e-6

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        td = np.abs(_twin(errors, 'td')).max(axis=0)
        return ((td + self.eps) ** self.alpha).astype(np.float32)
