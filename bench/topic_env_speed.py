"""The ROS topic env's speed: the same MuJoCo pendulum stepped in lockstep through
``--env ros:examples/pendulum_robot/robot.yaml`` (the example robot in its own process,
over DDS) and directly as Gymnasium's InvertedPendulum-v5 (the same XML, frame_skip 2).

    scripts/with-env python bench/topic_env_speed.py [--steps 3000] [--rounds 3]

Both take the same uniform random actions (seeded) and reset at every episode end, so
each rate counts steps and resets alike. The two are run alternately, ``--rounds`` times,
and the medians compared. Last line: one JSON object; ratio = topic env / direct, the
target is >= 0.8.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
ROBOT = REPO / 'examples' / 'pendulum_robot'
TARGET = 0.8


def steps_per_s(env, steps: int, seed: int) -> tuple[float, int]:
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    resets = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        if terminated or truncated:
            env.reset()
            resets += 1
    return steps / (time.perf_counter() - t0), resets


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--steps', type=int, default=3000)
    ap.add_argument('--rounds', type=int, default=3)
    args = ap.parse_args(argv)

    from rpe_core.domains import acquire_domain
    from rpe_core.envs import make_env

    domain, lock = acquire_domain(random.sample(range(1, 101), 100))
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    robot = subprocess.Popen([sys.executable, str(ROBOT / 'pendulum_robot.py'), '--ros-args',
                              '-p', 'mode:=lockstep'], start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        topic = make_env(f'ros:{ROBOT / "robot.yaml"}', seed=0)
        direct = make_env('InvertedPendulum-v5', seed=0)
        steps_per_s(topic, 200, 1)            # connect and warm up
        steps_per_s(direct, 200, 1)
        rates = {'topic_env': [], 'direct': []}
        for r in range(args.rounds):
            for name, env in (('topic_env', topic), ('direct', direct)):
                rate, resets = steps_per_s(env, args.steps, r)
                rates[name].append(rate)
                print(f'round {r}: {name:9s} {rate:9.0f} steps/s ({resets} resets)',
                      flush=True)
        topic.close()
        direct.close()
    finally:
        os.killpg(robot.pid, signal.SIGINT)
        robot.wait(10)
        lock.close()
    topic_rate = float(np.median(rates['topic_env']))
    direct_rate = float(np.median(rates['direct']))
    ratio = topic_rate / direct_rate
    print(json.dumps({'bench': 'topic_env_speed', 'steps': args.steps, 'rounds': args.rounds,
                      'topic_env_steps_per_s': round(topic_rate, 1),
                      'direct_steps_per_s': round(direct_rate, 1), 'ratio': round(ratio, 4),
                      'target': TARGET, 'meets_target': ratio >= TARGET}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
