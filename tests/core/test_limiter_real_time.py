"""The sample-to-insert limiter in real time: a robot stepped at its control rate paces
the learner (updates go on between steps up to the ratio, then wait), and a slow learner
paces the sims; the limiter says which, and its rule, in one line."""
from __future__ import annotations

from rpe_core.replay.rate_limiter import SampleToInsertRatio


def updates_until_held(limiter, inserts, batches):
    """Batches a learner can take, as fast as it likes, before the limiter holds it."""
    n = 0
    while limiter.can_sample(inserts, batches + n):
        n += 1
    return n


def test_between_two_robot_steps_the_learner_takes_the_ratio_then_waits():
    limiter = SampleToInsertRatio(samples_per_insert=2.0, min_size_to_sample=10,
                                  error_buffer=4.0)
    assert limiter.holding(5, 0) == 'learner'                 # the warm-up
    inserts, batches = 10, 0
    first = updates_until_held(limiter, inserts, batches)
    assert first == 4                                          # the slack, error_buffer
    batches += first
    assert limiter.holding(inserts, batches) == 'learner'
    for _ in range(20):                                        # one robot step at a time
        inserts += 1
        assert limiter.holding(inserts, batches) == ''
        n = updates_until_held(limiter, inserts, batches)
        assert n == 2                                          # exactly the ratio per step
        batches += n
        assert limiter.holding(inserts, batches) == 'learner'
    assert limiter.ratio(inserts, batches) == (4 + 2 * 20) / 20


def test_a_stalled_learner_holds_the_sims_and_the_rule_is_said():
    limiter = SampleToInsertRatio(samples_per_insert=2.0, min_size_to_sample=10,
                                  error_buffer=4.0)
    assert limiter.allowed_inserts(0) == 12
    assert limiter.holding(11, 0) == ''
    assert limiter.holding(12, 0) == 'sims'
    line = limiter.describe()
    assert '2 batches per stored step (+-4)' in line and 'between sim or robot steps' in line
    off = SampleToInsertRatio(samples_per_insert=0.0, min_size_to_sample=10)
    assert off.holding(10_000, 10**9) == '' and 'limiter off' in off.describe()
