"""Sample-to-insert rate limiting, after Reverb's ``SampleToInsertRatio``.

The paper does one gradient update per environment step. In a graph of processes the
sims and the learner run at their own speeds, so the replay node enforces the ratio:
after ``min_size_to_sample`` inserts, the *credit*

    credit = samples_per_insert * (inserts - min_size_to_sample) - batches

must stay within [-error_buffer, +error_buffer]. Sampling that would push it below the
lower bound is held back (the learner waits); inserts beyond the upper bound are held
back at the sims (back-pressure through ``allowed_inserts``). The achieved ratio
batches / (inserts - min_size_to_sample) therefore deviates from the target by at most
error_buffer / (inserts - min_size_to_sample), plus what is in flight.
"""
from __future__ import annotations

import math


class SampleToInsertRatio:
    def __init__(self, samples_per_insert: float = 1.0, min_size_to_sample: int = 1,
                 error_buffer: float = 100.0):
        if samples_per_insert < 0:
            raise ValueError(f'samples_per_insert must be >= 0, got {samples_per_insert}')
        if min_size_to_sample < 1:
            raise ValueError(f'min_size_to_sample must be >= 1, got {min_size_to_sample}')
        if samples_per_insert > 0 and error_buffer < max(1.0, samples_per_insert):
            raise ValueError('error_buffer must be >= max(1, samples_per_insert) '
                             f'or nothing could ever be sampled, got {error_buffer}')
        self.samples_per_insert = float(samples_per_insert)
        self.min_size_to_sample = int(min_size_to_sample)
        self.error_buffer = float(error_buffer)

    @property
    def enabled(self) -> bool:
        return self.samples_per_insert > 0

    def credit(self, inserts: int, batches: int) -> float:
        return self.samples_per_insert * (inserts - self.min_size_to_sample) - batches

    def can_sample(self, inserts: int, batches: int) -> bool:
        if inserts < self.min_size_to_sample:
            return False
        if not self.enabled:
            return True
        return self.credit(inserts, batches) - 1.0 >= -self.error_buffer

    def allowed_inserts(self, batches: int) -> int:
        """Total inserts the sims may have made, given the batches served so far."""
        if not self.enabled:
            return 2 ** 63 - 1
        return self.min_size_to_sample + int(
            math.floor((batches + self.error_buffer) / self.samples_per_insert))

    def ratio(self, inserts: int, batches: int) -> float:
        """Achieved batches per insert since sampling became possible (NaN before)."""
        learning_inserts = inserts - self.min_size_to_sample
        return batches / learning_inserts if learning_inserts > 0 else float('nan')
