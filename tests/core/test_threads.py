"""rpe-train's torch thread count: 1 by default, fixed and recorded; --seeds spreads over the
cores as processes."""
from __future__ import annotations

import os

import torch
import yaml

from rpe_core.config import AgentConfig, TrainConfig
from rpe_core.training.loop import Trainer
from rpe_core.training.rng import default_threads, setup_determinism

TINY = dict(env='Pendulum-v1', steps=50, start_steps=50, eval_every=50, eval_episodes=1,
            buffer_size=100, checkpoint_every=0, agent=AgentConfig(batch_size=16))


def test_default_threads_is_omp_num_threads_else_one(monkeypatch):
    from rpe_core.training.rng import available_cores

    monkeypatch.setenv('OMP_NUM_THREADS', '3')
    assert default_threads() == 3
    monkeypatch.delenv('OMP_NUM_THREADS')
    assert default_threads() == 1
    monkeypatch.setenv('OMP_NUM_THREADS', 'garbage')        # ignored, like a missing value
    assert default_threads() == 1
    assert available_cores() == len(os.sched_getaffinity(0))


def test_trainer_uses_the_default_and_records_the_thread_count(tmp_path, monkeypatch):
    before = torch.get_num_threads()
    try:
        monkeypatch.delenv('OMP_NUM_THREADS', raising=False)
        torch.set_num_threads(2)
        tr = Trainer(TrainConfig(**TINY), tmp_path / 'a', progress=False)
        tr.close()
        meta = yaml.safe_load((tmp_path / 'a' / 'config.yaml').read_text())['meta']
        assert meta['torch_threads'] == default_threads() == torch.get_num_threads() == 1
        tr = Trainer(TrainConfig(**TINY), tmp_path / 'b', progress=False, threads=2)
        tr.close()
        meta = yaml.safe_load((tmp_path / 'b' / 'config.yaml').read_text())['meta']
        assert meta['torch_threads'] == 2 == torch.get_num_threads()
        setup_determinism(0)               # 0 means the default too
        assert torch.get_num_threads() == default_threads()
    finally:
        torch.set_num_threads(before)
