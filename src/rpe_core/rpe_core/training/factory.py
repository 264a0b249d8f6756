"""The components of one run built from its TrainConfig; the one place that picks the
agent class for a config's algorithm."""
from __future__ import annotations

from ..config import TrainConfig


def make_agent(config: TrainConfig, obs_dim: int, act_dim: int, strategy):
    """The single-seed agent of ``config.algo`` (TD3Agent or SACAgent), scoring with
    ``strategy``, seeded with ``config.seed``."""
    from ..agents.base import SACAgent, TD3Agent

    cls = {'td3': TD3Agent, 'sac': SACAgent}[config.algo]
    return cls(obs_dim, act_dim, strategy, config.agent, seed=config.seed)


def make_components(config: TrainConfig, obs_dim: int, act_dim: int):
    """(strategy, buffer, agent) for ``config``; one strategy object plays both halves."""
    from ..replay.buffer import ReplayBuffer
    from ..replay.strategies import make_strategy

    strategy = make_strategy(config.buffer, config.buffer_size, **config.strategy_options())
    buffer = ReplayBuffer(config.buffer_size, obs_dim, act_dim, strategy)
    return strategy, buffer, make_agent(config, obs_dim, act_dim, strategy)
