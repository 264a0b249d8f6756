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

In real time (a robot stepped at its control rate, slower than the learner can update)
the limiter is what paces the learner: between two robot steps the learner takes the
batches the credit allows, up to ``samples_per_insert`` per stored step (plus the
``error_buffer`` slack), and then waits for the next step; a learner slower than the
robot holds the robot back instead (the sims wait at ``allowed_inserts``).
``describe`` says this in one line, ``holding`` which side is held back now.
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

    def describe(self) -> str:
        """The limiter's rule in one line (for a node's start-up log)."""
        if not self.enabled:
            return (f'sample-to-insert limiter off: the learner samples freely once '
                    f'{self.min_size_to_sample} steps are stored')
        return (f'sample-to-insert limiter: after {self.min_size_to_sample} stored steps, '
                f'{self.samples_per_insert:g} batches per stored step (+-{self.error_buffer:g}):'
                f' learner updates go on between sim or robot steps up to that ratio, then '
                f'wait for the next step; a slower learner holds the sims back')

    def holding(self, inserts: int, batches: int) -> str:
        """Who the limiter holds back now: 'learner' (it waits for steps: a slow sim or a
        robot's control rate), 'sims' (they wait for updates), or '' (neither)."""
        if not self.can_sample(inserts, batches):   # the warm-up too
            return 'learner'
        if inserts >= self.allowed_inserts(batches):
            return 'sims'
        return ''

    def ratio(self, inserts: int, batches: int) -> float:
        """Achieved batches per insert since sampling became possible (NaN before)."""
        learning_inserts = inserts - self.min_size_to_sample
        return batches / learning_inserts if learning_inserts > 0 else float('nan')
