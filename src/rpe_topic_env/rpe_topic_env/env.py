"""A robot YAML as a Gymnasium environment (``rpe-train --env ros:robot.yaml``)."""
from __future__ import annotations

import numpy as np

from .config import load_robot_config
from .errors import TopicError
from .robot import TopicRobot


def make_topic_env(path, **overrides):
    """The TopicEnv of the robot YAML ``path`` (``--env ros:path``)."""
    import gymnasium as gym

    config = load_robot_config(path, overrides)

    class TopicEnv(gym.Env):
        """One robot over its topics: Box observations, Box actions in the robot's units."""

        metadata = {'render_modes': []}
        single_instance = True          # one robot: evaluation shares this instance
        # Declared for rpe_core.envs (warmup_action_bounds): warm-up actions are drawn
        # within the safety layer's band, in the robot's units.
        warmup_action_bounds = (config.safety.warmup_band(config.action_low,
                                                          config.action_high))

        def __init__(self):
            self.config = config
            self.env_id = f'ros:{path}'
            self.max_episode_steps = config.max_episode_steps
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (config.obs_dim,),
                                                    dtype=np.float32)
            self.action_space = gym.spaces.Box(config.action_low.astype(np.float32),
                                               config.action_high.astype(np.float32),
                                               dtype=np.float32)
            self.robot = None              # connected at the first reset
            self._closed_counters = None       # the counts of a closed robot
            self._steps = 0

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if self.robot is None:
                self.robot = TopicRobot(config)
                self.robot.on_hold = self.on_hold
            self._steps = 0
            return self.robot.reset().astype(np.float32), {}

        def step(self, action):
            if self.robot is None:
                raise TopicError('step before reset')
            robot = self.robot
            next_obs, reward, terminated = robot.step(action)
            self._steps += 1
            # a pause (enable, e-stop) cuts the episode: the policy chose its action
            # before it, and the robot moved under the safe action meanwhile
            truncated = robot.held or (config.max_episode_steps is not None and
                                       self._steps >= config.max_episode_steps)
            info = {}
            if robot.last_changed:   # the transition stores what the robot was sent
                info['applied_action'] = robot.last_sent.astype(np.float32)
            if robot.held:
                info['safety_hold'] = True
            if robot.limit_violation:
                info['observation_limits'] = robot.limit_violation
            return next_obs.astype(np.float32), reward, terminated, truncated, info

        def safety_counters(self) -> dict:
            """The robot's safety counts (zeros before it is connected)."""
            if self.robot is None:
                if self._closed_counters is not None:
                    return dict(self._closed_counters)
                return dict.fromkeys(('safety_holds', 'estops', 'limit_terminations',
                                      'delta_clamps'), 0)
            return self.robot.safety_counters()

        on_hold = None      # on_hold(why), about once a second while a step is held

        def set_hold_callback(self, callback) -> None:
            """Declared for rpe_core.envs.set_hold_callback: ``callback(why)`` is called
            about once a second while a step waits for enable or the e-stop."""
            self.on_hold = callback
            if self.robot is not None:
                self.robot.on_hold = callback

        def stop_holding(self) -> None:
            """Declared for rpe_core.envs.stop_holding: no safety hold waits any more."""
            if self.robot is not None:
                self.robot.stop_holding()

        def close(self):
            if self.robot is not None:
                self._closed_counters = self.robot.safety_counters()
                self.robot.close()
                self.robot = None

    return TopicEnv()
