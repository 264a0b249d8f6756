"""The contracts the training loop relies on: every strategy declares the capabilities the
loop reads, the single-seed agent meets the learner interface through ``SingleAgent``,
and the seed-batched TD3 hands its strategies ``CriticErrors`` with ``act_dim`` as TD3Agent does."""
from __future__ import annotations

import numpy as np
import torch

from rpe_core.agents import TD3Agent
from rpe_core.agents.batched_td3 import SeedBatchedTD3
from rpe_core.config import BUFFERS, AgentConfig
from rpe_core.replay.api import ReplayStrategy
from rpe_core.replay.strategies import make_strategy
from rpe_core.training.learner import SingleAgent
from test_multiseed import ACT, OBS, _buffer   # a filled buffer of OBS/ACT-sized rows

B = 16


def test_every_strategy_declares_the_capabilities_the_loop_reads():
    for name in BUFFERS:
        s = make_strategy(name, 64)
        assert isinstance(s, ReplayStrategy)
        assert isinstance(s.score_on_insert, bool) and isinstance(s.needs_log_prob, bool)
    assert ReplayStrategy.score_on_insert is False and ReplayStrategy.needs_log_prob is False
    assert make_strategy('rpe', 64).score_on_insert            # Algorithm 1 by default
    assert not make_strategy('rpe', 64, score_on_insert=False).score_on_insert
    assert make_strategy('entropy_rpe', 64).needs_log_prob
    assert not make_strategy('per', 64).needs_log_prob


def test_single_agent_adapter_is_the_agent_itself():
    torch.set_num_threads(1)
    cfg = AgentConfig(hidden=(16, 16), batch_size=B)
    bufs = [_buffer('rpe', 1), _buffer('rpe', 1)]
    a, b = (TD3Agent(OBS, ACT, buf.strategy, cfg, seed=2) for buf in bufs)
    learner = SingleAgent(b)
    ra = a.update(bufs[0].sample(B, np.random.default_rng(3)))
    (rb,) = learner.update([bufs[1].sample(B, np.random.default_rng(3))])
    np.testing.assert_array_equal(ra.priorities, rb.priorities)
    assert ra.stats == rb.stats and learner.updates == a.updates == 1
    obs = np.ones(OBS, np.float32)
    (act,) = learner.act([obs], True, [np.random.default_rng(4)])
    np.testing.assert_array_equal(act, a.act(obs, True, np.random.default_rng(4)))
    data = bufs[0].storage.get(np.arange(5))
    np.testing.assert_array_equal(learner.score([data])[0], a.score(data))


def test_batched_td3_gives_strategies_the_action_dimension():
    torch.set_num_threads(1)
    cfg = AgentConfig(hidden=(16, 16), batch_size=B)
    bufs = [_buffer('rpe', 10 + s) for s in range(2)]
    seen = []
    for buf in bufs:
        compute = buf.strategy.compute_priorities

        def spy(errors, compute=compute):
            seen.append(errors)
            return compute(errors)
        buf.strategy.compute_priorities = spy
    batched = SeedBatchedTD3([TD3Agent(OBS, ACT, buf.strategy, cfg, seed=s)
                              for s, buf in enumerate(bufs)])
    batched.update([buf.sample(B, np.random.default_rng(s)) for s, buf in enumerate(bufs)])
    batched.score([buf.storage.get(np.arange(3)) for buf in bufs])
    assert len(seen) == 4
    assert all(e.act_dim == ACT for e in seen)
    assert all(e.td.shape[0] == 2 for e in seen)
