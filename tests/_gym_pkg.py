"""A third-party Gymnasium package for the tests: importing it registers RpeDictPoint-v0,
a point mass with a Dict observation (as gymnasium-robotics envs have)."""
import gymnasium as gym
import numpy as np


class DictPoint(gym.Env):
    """Move a point towards the origin; ``size`` is its dimension (an env kwarg)."""

    def __init__(self, size: int = 2):
        self.size = size
        box = gym.spaces.Box(-10.0, 10.0, (size,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict({'position': box, 'goal': box})
        self.action_space = gym.spaces.Box(-0.5, 0.5, (size,), dtype=np.float32)

    def _obs(self):
        return {'position': self.x.copy(), 'goal': np.zeros(self.size)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-1, 1, self.size)
        return self._obs(), {}

    def step(self, action):
        self.x = self.x + np.asarray(action, dtype=np.float64)
        return self._obs(), -float(np.linalg.norm(self.x)), False, False, {}


if 'RpeDictPoint-v0' not in gym.registry:
    gym.register('RpeDictPoint-v0', entry_point=DictPoint)
