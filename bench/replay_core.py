"""Replay core micro-benchmark: sample 256 + update 256 priorities from a FULL 1M buffer.

HalfCheetah dimensions (obs 17, act 6). For each strategy two timings (median over many
reps, microseconds):

* ``idx+w+upd``: strategy.sample (indices, IS weights, roles) + buffer.update_priorities
* ``full``:      buffer.sample (the above + gathering the batch from storage) + update

Side by side with cpprb's PrioritizedReplayBuffer doing the same two operations (its
sample always gathers data). The LAST printed line is one JSON object:
{"bench": "replay_core", "value": RPE-PER full us, "unit": "us", "baseline": cpprb us,
 "ratio": baseline / value}.

Usage: PYTHONPATH=src/rpe_core python bench/replay_core.py [--reps N] [--capacity N]
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from rpe_core.replay.buffer import ReplayBuffer
from rpe_core.replay.strategies import STRATEGY_NAMES

OBS_DIM, ACT_DIM, BATCH = 17, 6, 256


def median_us(fn, reps: int) -> float:
    for _ in range(min(50, reps)):     # warm caches and lazy allocations
        fn()
    times = np.empty(reps)
    for i in range(reps):
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def full_buffer(name: str, capacity: int, rng) -> ReplayBuffer:
    buf = ReplayBuffer(capacity, OBS_DIM, ACT_DIM, name)
    buf.add(rng.standard_normal((capacity, OBS_DIM), dtype=np.float32),
            rng.uniform(-1, 1, (capacity, ACT_DIM)).astype(np.float32),
            rng.standard_normal(capacity, dtype=np.float32),
            rng.standard_normal((capacity, OBS_DIM), dtype=np.float32),
            np.zeros(capacity, dtype=bool), np.zeros(capacity, dtype=bool))
    if buf.strategy.prioritised:   # a spread of priorities, not all equal to the max
        buf.update_priorities(np.arange(capacity), rng.uniform(0.1, 2.0, capacity), buf.inserts)
    return buf


def bench_ours(name: str, capacity: int, reps: int, rng) -> tuple[float, float]:
    buf = full_buffer(name, capacity, rng)
    pri = rng.uniform(0.1, 2.0, BATCH)

    def indices_weights_update():
        idx, _, _ = buf.strategy.sample(buf.size, BATCH, BATCH, rng)
        buf.update_priorities(idx[:BATCH], pri, buf.inserts)

    def full():
        batch = buf.sample(BATCH, rng)
        buf.update_priorities(batch.indices[:BATCH], pri, batch.generation)

    result = median_us(indices_weights_update, reps), median_us(full, reps)
    del buf
    return result


def bench_cpprb(capacity: int, reps: int, rng) -> float | None:
    try:
        from cpprb import PrioritizedReplayBuffer
    except ImportError:
        return None
    rb = PrioritizedReplayBuffer(capacity, {'obs': {'shape': OBS_DIM}, 'act': {'shape': ACT_DIM},
                                            'rew': {}, 'next_obs': {'shape': OBS_DIM}, 'done': {}},
                                 alpha=0.7)
    rb.add(obs=rng.standard_normal((capacity, OBS_DIM)), act=rng.uniform(-1, 1, (capacity, ACT_DIM)),
           rew=rng.standard_normal(capacity), next_obs=rng.standard_normal((capacity, OBS_DIM)),
           done=np.zeros(capacity))
    pri = rng.uniform(0.1, 2.0, BATCH)

    def step():
        s = rb.sample(BATCH, beta=0.4)
        rb.update_priorities(s['indexes'], pri)

    return median_us(step, reps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--reps', type=int, default=2000)
    parser.add_argument('--capacity', type=int, default=1_000_000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)

    rows = {}
    order = ['rpe'] + [n for n in STRATEGY_NAMES if n != 'rpe']
    for name in order:
        reps = args.reps if name == 'rpe' else max(200, args.reps // 4)
        rows[name] = bench_ours(name, args.capacity, reps, rng)
    baseline = bench_cpprb(args.capacity, max(200, args.reps // 2), rng)

    print(f'replay core: sample {BATCH} + update {BATCH}, capacity {args.capacity:,}, '
          f'obs {OBS_DIM}, act {ACT_DIM} (median us; load avg {os.getloadavg()[0]:.1f} '
          f'on {os.cpu_count()} cpus)')
    print(f'{"strategy":<10} {"idx+w+upd":>10} {"full":>10}')
    for name, (core, full) in rows.items():
        note = '  (LA3P: 256 critic + 256 actor rows)' if name == 'la3p' else ''
        print(f'{name:<10} {core:>10.1f} {full:>10.1f}{note}')
    print(f'{"cpprb PER":<10} {"":>10} {baseline:>10.1f}' if baseline is not None
          else 'cpprb PER  not importable')
    value = rows['rpe'][1]
    print(json.dumps({'bench': 'replay_core', 'value': round(value, 1), 'unit': 'us',
                      'baseline': None if baseline is None else round(baseline, 1),
                      'ratio': None if baseline is None else round(baseline / value, 2)}))


if __name__ == '__main__':
    main()
