"""The pendulum's task, for a robot that publishes no reward: Gymnasium's
InvertedPendulum-v5 (reward 1 for every step the pole stays up; the episode terminates
when the hinge angle leaves [-0.2, 0.2] rad or the state is not finite).

Observation order (robot.yaml): slider position, hinge position, slider velocity, hinge
velocity."""
import numpy as np


def reward(obs, action, next_obs):
    terminated = bool(not np.all(np.isfinite(next_obs)) or abs(next_obs[1]) > 0.2)
    return float(not terminated), terminated
