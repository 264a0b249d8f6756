"""The components of one run built from its TrainConfig."""
from __future__ import annotations

from ..config import TrainConfig


def make_components(config: TrainConfig, obs_dim: int, act_dim: int):
    """(strategy, buffer, agent) for ``config``; one strategy object plays both halves."""
    from ..agents import SACAgent, TD3Agent
    from ..replay.buffer import ReplayBuffer
    from ..replay.strategies import make_strategy

    strategy = make_strategy(config.buffer, config.buffer_size, **config.strategy_options())
    buffer = ReplayBuffer(config.buffer_size, obs_dim, act_dim, strategy)
    cls = TD3Agent if config.algo == 'td3' else SACAgent
    agent = cls(obs_dim, act_dim, strategy, config.agent, seed=config.seed)
    return strategy, buffer, agent
