"""Test helper (not a test): publish EpisodeStats and Transitions from another process.

    python _publisher.py [--rate HZ] [--obs-len N]
"""
import argparse
import sys

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException

from rpe_interfaces.msg import EpisodeStats, Transitions


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--rate', type=float, default=20.0)
    parser.add_argument('--obs-len', type=int, default=6)
    parser.add_argument('--node-name', default='cli_test_publisher')
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node(args.node_name)
    stats_pub = node.create_publisher(EpisodeStats, '/rpe/episode_stats', 10)
    trans_pub = node.create_publisher(Transitions, '/rpe/transitions', 10)
    count = 0

    def tick():
        nonlocal count
        count += 1
        stats = EpisodeStats()
        stats.header.frame_id = 'cli_frame'
        stats.env_id = 'Hopper-v5'
        stats.sim_id = 'sim_cli'
        stats.episode_id = count
        stats.episode_return = 12.5
        stats.length = 321
        stats.env_steps = 1000 + count
        stats.terminated = True
        stats_pub.publish(stats)

        msg = Transitions()
        msg.env_id = 'Hopper-v5'
        msg.sim_id = 'sim_cli'
        msg.obs_dim = 3
        msg.act_dim = 1
        msg.count = 2
        msg.episode_id = [7, 7]
        msg.step_index = [0, 1]
        msg.obs = np.arange(args.obs_len, dtype=np.float32) * 0.5
        msg.action = np.array([0.25, -0.75], dtype=np.float32)
        msg.reward = np.array([1.0, 2.0], dtype=np.float32)
        msg.next_obs = np.arange(6, dtype=np.float32)
        msg.terminated = [0, 1]
        msg.truncated = [0, 0]
        trans_pub.publish(msg)

    node.create_timer(1.0 / args.rate, tick)
    print('publisher ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == '__main__':
    sys.exit(main())
