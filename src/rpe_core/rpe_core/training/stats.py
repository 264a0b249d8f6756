"""The stats window: what one train.csv row averages over its logging interval."""
from __future__ import annotations

import math

import numpy as np

# The agent's update stats that train.csv (and TensorBoard) carry.
TRAIN_STAT_KEYS = ('critic_loss', 'actor_loss', 'q_loss', 'q_mean', 'td_abs_mean', 'rpe_mean',
                   'reward_loss', 'state_loss', 'alpha', 'entropy', 'xi2', 'xi3')


class StatsWindow:
    """NaN-aware running means of the agent's stats over one logging interval, and the
    returns and lengths of the episodes that ended in it. ``state()`` / ``StatsWindow(state)``
    round-trip through a checkpoint."""

    def __init__(self, state: dict | None = None):
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.episode_returns: list[float] = []
        self.episode_lengths: list[int] = []
        if state:
            self.sums = {k: float(v) for k, v in state['sums'].items()}
            self.counts = {k: int(v) for k, v in state['counts'].items()}
            self.episode_returns = [float(x) for x in state['episode_returns']]
            # checkpoints written before lengths were kept have none
            self.episode_lengths = [int(x) for x in state.get('episode_lengths', [])]

    def add(self, stats: dict) -> None:
        for k in TRAIN_STAT_KEYS:
            v = stats.get(k)
            if v is None:
                continue
            v = float(v)
            if math.isfinite(v):
                self.sums[k] = self.sums.get(k, 0.0) + v
                self.counts[k] = self.counts.get(k, 0) + 1

    def end_episode(self, episode_return: float, length: int) -> None:
        self.episode_returns.append(float(episode_return))
        self.episode_lengths.append(int(length))

    def means(self) -> dict:
        return {k: self.sums[k] / self.counts[k] for k in self.sums if self.counts.get(k)}

    def episode_means(self) -> dict:
        """``episode_return`` and ``episode_length``: means over the episodes that ended in
        the window (empty when none did)."""
        out = {}
        if self.episode_returns:
            out['episode_return'] = float(np.mean(self.episode_returns))
        if self.episode_lengths:
            out['episode_length'] = float(np.mean(self.episode_lengths))
        return out

    def state(self) -> dict:
        return {'sums': dict(self.sums), 'counts': dict(self.counts),
                'episode_returns': list(self.episode_returns),
                'episode_lengths': list(self.episode_lengths)}
