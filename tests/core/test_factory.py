"""training.factory: the one place that picks a config's agent class."""
from __future__ import annotations

import pytest

from rpe_core.agents import SACAgent, TD3Agent
from rpe_core.config import AgentConfig, TrainConfig
from rpe_core.replay.strategies import make_strategy
from rpe_core.training.factory import make_agent, make_components


@pytest.mark.parametrize('algo, buffer, cls', [('td3', 'uniform', TD3Agent),
                                               ('sac', 'uniform', SACAgent)])
def test_make_agent_picks_the_class_of_the_algorithm(algo, buffer, cls):
    config = TrainConfig(algo=algo, buffer=buffer, env='Pendulum-v1', seed=3,
                         agent=AgentConfig(hidden=(8, 8)))
    strategy = make_strategy(buffer, 1, **config.strategy_options())
    agent = make_agent(config, 3, 1, strategy)
    assert type(agent) is cls
    _, _, built = make_components(config, 3, 1)
    assert type(built) is cls
    # the same seed gives the same initial actor either way
    for a, b in zip(agent.actor.parameters(), built.actor.parameters()):
        assert a.detach().equal(b.detach())
