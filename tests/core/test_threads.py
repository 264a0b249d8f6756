"""rpe-train's torch thread count: adaptive by default (one thread or all cores, whichever
updates faster, falling back to one under load), pinned by --threads and recorded; --seeds
spreads over the cores as processes."""
from __future__ import annotations

import os

import pytest
import torch
import yaml

from rpe_core.config import AgentConfig, TrainConfig
from rpe_core.training.loop import Trainer
from rpe_core.training.rng import default_threads, setup_determinism
from rpe_core.training.threads import AUTO, AdaptiveThreads, FixedThreads, make_thread_policy

TINY = dict(env='Pendulum-v1', steps=50, start_steps=50, eval_every=50, eval_episodes=1,
            buffer_size=100, checkpoint_every=0, agent=AgentConfig(batch_size=16))


def test_default_threads_is_omp_num_threads_else_adaptive(monkeypatch):
    from rpe_core.training.rng import available_cores

    monkeypatch.setenv('OMP_NUM_THREADS', '3')
    assert default_threads() == 3
    monkeypatch.delenv('OMP_NUM_THREADS')
    assert default_threads() == AUTO
    monkeypatch.setenv('OMP_NUM_THREADS', 'garbage')        # ignored, like a missing value
    assert default_threads() == AUTO
    assert available_cores() == len(os.sched_getaffinity(0))


def test_trainer_uses_the_default_and_records_the_thread_count(tmp_path, monkeypatch):
    before = torch.get_num_threads()
    try:
        monkeypatch.delenv('OMP_NUM_THREADS', raising=False)
        torch.set_num_threads(2)
        tr = Trainer(TrainConfig(**TINY), tmp_path / 'a', progress=False)
        tr.close()
        meta = yaml.safe_load((tmp_path / 'a' / 'config.yaml').read_text())['meta']
        # adaptive: recorded as such; it starts on one thread (the first probe's)
        assert meta['torch_threads'] == 'auto' and torch.get_num_threads() == 1
        tr = Trainer(TrainConfig(**TINY), tmp_path / 'b', progress=False, threads=2)
        tr.close()
        meta = yaml.safe_load((tmp_path / 'b' / 'config.yaml').read_text())['meta']
        assert meta['torch_threads'] == 2 == torch.get_num_threads()
        setup_determinism(0)               # 0 means the default too: adaptive starts on one
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


class Machine:
    """A thread count's seconds per update, changed by the test (the machine's load)."""

    def __init__(self, per_update):
        self.per_update = dict(per_update)
        self.threads = None
        self.calls = []

    def set_threads(self, n):
        self.threads = n
        self.calls.append(n)

    def run(self, policy, updates):
        for _ in range(updates):
            policy.updated(self.per_update[policy.threads], 1)


def test_adaptive_keeps_n_threads_when_they_are_faster_and_one_when_not():
    m = Machine({1: 0.010, 2: 0.007})
    p = AdaptiveThreads(2, probe_updates=50, reprobe_updates=1000, settle=2,
                        set_threads=m.set_threads)
    assert p.threads == 1 and m.threads == 1           # the probe starts on one thread
    m.run(p, 60)
    assert p.threads == 2 and m.threads == 2 and p.phase == 'probe'
    m.run(p, 60)
    assert p.phase == 'run' and p.threads == 2
    assert p.use.last_probe == pytest.approx({1: 0.010, 2: 0.007})
    m.run(p, 500)
    assert p.threads == 2 and p.use.fallbacks == 0
    # within the margin (5%) one thread is kept: it never collapses
    m = Machine({1: 0.010, 2: 0.0097})
    p = AdaptiveThreads(2, probe_updates=50, settle=2, set_threads=m.set_threads)
    m.run(p, 200)
    assert p.phase == 'run' and p.threads == 1


def test_adaptive_falls_back_to_one_thread_as_soon_as_load_makes_n_slower():
    m = Machine({1: 0.010, 2: 0.007})
    p = AdaptiveThreads(2, probe_updates=50, reprobe_updates=10_000, settle=2,
                        watch_updates=20, set_threads=m.set_threads)
    m.run(p, 120)
    assert p.threads == 2
    m.per_update = {1: 0.020, 2: 0.200}                # a hog: spinning threads collapse
    m.run(p, 25)                                       # one watch window (+ the settle)
    assert p.threads == 1 and p.use.fallbacks == 1
    # each later probe of 2 threads stops once it has used one thread's probe time
    for _ in range(3):
        while p.phase != 'probe':
            m.run(p, 1)
        before = p.use.updates_at[2]
        while p.phase == 'probe':
            m.run(p, 1)
        assert p.threads == 1
        assert p.use.updates_at[2] - before <= 2 + 50 * 0.020 / 0.200 + 1
    assert p.use.probes == 4
    # the load goes: the next probe takes 2 threads again
    m.per_update = {1: 0.010, 2: 0.007}
    m.run(p, 10_000)
    assert p.threads == 2 and p.use.probes == 5


def test_pinned_threads_never_change_and_one_core_never_probes():
    m = Machine({1: 0.01, 3: 0.001})
    p = make_thread_policy(3, 8)
    assert isinstance(p, FixedThreads) and p.threads == 3 and torch.get_num_threads() == 3
    torch.set_num_threads(1)
    p = AdaptiveThreads(1, probe_updates=5, set_threads=m.set_threads)
    m.run(p, 100)
    assert m.calls == [1] and p.use.probes == 0 and p.use.updates_at == {1: 100}
    assert isinstance(make_thread_policy(AUTO, 2), AdaptiveThreads)


def test_after_n_loses_the_next_probe_comes_soon_then_more_rarely():
    m = Machine({1: 0.010, 2: 0.007})
    p = AdaptiveThreads(2, probe_updates=20, reprobe_updates=4000, reprobe_min=500,
                        settle=0, watch_updates=10, set_threads=m.set_threads)
    m.run(p, 40)
    assert p.phase == 'run' and p.threads == 2
    m.per_update = {1: 0.010, 2: 0.100}                # a passing load: N falls back
    m.run(p, 10)
    assert p.threads == 1 and p.use.fallbacks == 1
    probes = []
    for _ in range(8000):
        m.run(p, 1)
        if p.phase == 'probe' and (not probes or probes[-1][1] != p.use.probes):
            probes.append((p.use.updates_at[1] + p.use.updates_at[2], p.use.probes))
    gaps = [b[0] - a[0] for a, b in zip(probes, probes[1:])]
    # waits of 500, 1000, 2000, 4000 (plus each probe's own updates), capped at 4000
    assert [round(g, -2) for g in gaps[:3]] == [1000, 2000, 4000], gaps
    m.per_update = {1: 0.010, 2: 0.007}                # the load went: N wins, waits reset
    m.run(p, 5000)
    assert p.threads == 2
