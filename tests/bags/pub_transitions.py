"""Publish deterministic rpe_interfaces/Transitions (and optionally PriorityUpdate) from a
separate process, for recorder tests and bench/bag_io.py.

    python tests/bags/pub_transitions.py --count 500 --k 4 --rate 200 --topic /transitions

Message i holds transitions ``make_arrays(seed, i, k, obs_dim, act_dim)``; tests rebuild
them to compare what was recorded. Waits for ``--wait-subs`` matched subscriptions first.
Prints one line ``published N`` when done.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def make_arrays(seed: int, i: int, k: int, obs_dim: int, act_dim: int):
    rng = np.random.default_rng([seed, i])
    obs = rng.standard_normal((k, obs_dim)).astype(np.float32)
    return dict(obs=obs, action=rng.uniform(-1, 1, (k, act_dim)).astype(np.float32),
                reward=rng.standard_normal(k).astype(np.float32),
                next_obs=(obs + np.float32(0.5)).astype(np.float32),
                terminated=(rng.random(k) < 0.05).astype(np.uint8),
                truncated=np.zeros(k, np.uint8))


def make_msg(seed, i, k, obs_dim, act_dim, env_id='Hopper-v5', sim_id='pub'):
    from rpe_interfaces.msg import Transitions
    a = make_arrays(seed, i, k, obs_dim, act_dim)
    m = Transitions()
    m.env_id, m.sim_id = env_id, sim_id
    m.obs_dim, m.act_dim, m.count = obs_dim, act_dim, k
    m.policy_version = 0
    m.episode_id = np.full(k, i, np.uint64)
    m.step_index = np.arange(k, dtype=np.uint32)
    m.obs = a['obs'].ravel()
    m.action = a['action'].ravel()
    m.reward = a['reward']
    m.next_obs = a['next_obs'].ravel()
    m.terminated = a['terminated'].tolist()
    m.truncated = a['truncated'].tolist()
    return m


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument('--count', type=int, default=100)
    ap.add_argument('--k', type=int, default=1)
    ap.add_argument('--rate', type=float, default=0.0, help='messages/s (0 = as fast as possible)')
    ap.add_argument('--topic', default='transitions')
    ap.add_argument('--ns', default='', help='node namespace (relative topics go under it)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--obs-dim', type=int, default=11)
    ap.add_argument('--act-dim', type=int, default=3)
    ap.add_argument('--env-id', default='Hopper-v5')
    ap.add_argument('--priorities', action='store_true',
                    help='also publish a PriorityUpdate per message (index i*k.., p=i+1)')
    ap.add_argument('--wait-subs', type=int, default=1)
    ap.add_argument('--linger', type=float, default=1.0)
    args = ap.parse_args(argv)

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rpe_interfaces.msg import PriorityUpdate, Transitions

    rclpy.init()
    node = rclpy.create_node('pub_transitions', namespace=args.ns or None)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                     reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Transitions, args.topic, qos)
    ppub = node.create_publisher(PriorityUpdate, 'priority_updates', qos) \
        if args.priorities else None
    data = [serialize_message(make_msg(args.seed, i, args.k, args.obs_dim, args.act_dim,
                                       args.env_id)) for i in range(args.count)]
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < args.wait_subs or (
            ppub is not None and ppub.get_subscription_count() < args.wait_subs):
        if time.monotonic() > deadline:
            print('no subscriber', flush=True)
            return 1
        time.sleep(0.05)
    time.sleep(0.5)
    t0 = time.monotonic()
    for i, d in enumerate(data):
        pub.publish(d)
        if ppub is not None:
            pu = PriorityUpdate(strategy='per', generation=(i + 1) * args.k)
            pu.indices = np.arange(i * args.k, (i + 1) * args.k, dtype=np.int64)
            pu.priorities = np.full(args.k, i + 1, np.float32)
            ppub.publish(pu)
        if args.rate > 0:
            wait = t0 + (i + 1) / args.rate - time.monotonic()
            if wait > 0:
                time.sleep(wait)
    dt = time.monotonic() - t0
    print(f'published {len(data)} in {dt:.3f}s', flush=True)
    time.sleep(args.linger)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
