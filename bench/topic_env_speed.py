"""The ROS topic env's speed, through the stack's sim node: the same MuJoCo pendulum
stepped in lockstep by ``ros2 run rpe_sim_node sim``

- ``topic_env``: with ``env:=ros:examples/pendulum_robot/robot.yaml``, the example robot in
  its own process answering each action over DDS;
- ``builtin``: with ``env:=InvertedPendulum-v5`` (the same XML and frame_skip 2), MuJoCo
  inside the sim node;

each feeding a replay node (the sample-to-insert limiter off: no learner runs, so the sim
steps as fast as it can), every step delivered as in a training run.

    scripts/with-env python bench/topic_env_speed.py [--steps 3000] [--rounds 3]

Both act uniformly at random (the whole run is warm-up) and reset at every episode end
(the task ends an episode when the pole falls, as InvertedPendulum-v5 does), so each rate
counts steps and resets alike. The rate is read from the sim's ``sim/stats`` between its
first report past ``--skip`` steps and its last before ``--steps`` (start-up excluded).
The two run alternately, ``--rounds`` times, each in its own namespace, and the medians
are compared. Last line: one JSON object; ratio = topic env / built-in, the target is
>= 0.8.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import random
import subprocess
import sys
import time

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
ROBOT = REPO / 'examples' / 'pendulum_robot'
TARGET = 0.8
sys.path.insert(0, str(REPO / 'bench'))
from stack_speed import _stop  # noqa: E402  (SIGINT the process group, then SIGKILL)

VARIANTS = {'topic_env': f'ros:{ROBOT / "robot.yaml"}', 'builtin': 'InvertedPendulum-v5'}


def _start(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.STDOUT)


def sim_rate(node, executor, name: str, steps: int, skip: int, ns: str,
             timeout: float = 600.0) -> tuple[float, int]:
    """(env-steps/s of the sim node between skip and steps, episodes) for one variant."""
    from rpe_interfaces.msg import SimStats
    from rpe_graph import graph

    reports = []
    sub = node.create_subscription(SimStats, f'{ns}/{graph.SIM_STATS}',
                                   lambda m: reports.append((time.monotonic(), m)),
                                   graph.STATS_QOS)
    ros = ['--ros-args', '-r', f'__ns:={ns}']
    procs = [_start(['ros2', 'run', 'rpe_replay_node', 'replay', *ros, '-p', 'buffer:=uniform',
                     '-p', 'updates_per_step:=0.0', '-p', f'buffer_size:={steps}'])]
    if name == 'topic_env':
        procs.append(_start([sys.executable, str(ROBOT / 'pendulum_robot.py'), '--ros-args',
                             '-p', 'mode:=lockstep']))
    procs.append(_start(['ros2', 'run', 'rpe_sim_node', 'sim', *ros, '-p',
                         f'env:={VARIANTS[name]}', '-p', f'steps:={steps}', '-p',
                         f'start_steps:={steps}', '-p', 'eval_every:=0', '-p',
                         'stats_period:=0.25']))
    try:
        deadline = time.monotonic() + timeout
        while not reports or reports[-1][1].env_steps < steps:
            if time.monotonic() > deadline or procs[-1].poll() is not None:
                raise SystemExit(f'{name}: the sim did not finish ({len(reports)} reports)')
            executor.spin_once(timeout_sec=0.1)
    finally:
        for p in reversed(procs):
            _stop(p)
        node.destroy_subscription(sub)
    inside = [(t, m) for t, m in reports if skip <= m.env_steps < steps]
    if len(inside) < 2:
        raise SystemExit(f'{name}: too few sim/stats reports in the window; raise --steps')
    (t0, a), (t1, b) = inside[0], inside[-1]
    return (b.env_steps - a.env_steps) / (t1 - t0), int(reports[-1][1].episodes)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--steps', type=int, default=3000)
    ap.add_argument('--skip', type=int, default=300, help='steps before the window opens')
    ap.add_argument('--rounds', type=int, default=3)
    args = ap.parse_args(argv)

    from rpe_core.domains import acquire_domain

    domain, lock = acquire_domain(random.sample(range(1, 101), 100))
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init()
    node = rclpy.create_node('topic_env_speed')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    rates = {name: [] for name in VARIANTS}
    try:
        for r in range(args.rounds):
            for name in VARIANTS:
                rate, episodes = sim_rate(node, executor, name, args.steps, args.skip,
                                          f'/topic_env_speed_{r}_{name}')
                rates[name].append(rate)
                print(f'round {r}: {name:9s} {rate:8.1f} env-steps/s through the sim node '
                      f'({episodes} episodes)', flush=True)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        lock.close()
    topic_rate = float(np.median(rates['topic_env']))
    builtin_rate = float(np.median(rates['builtin']))
    ratio = topic_rate / builtin_rate
    print(json.dumps({'bench': 'topic_env_speed', 'through': 'sim node, lockstep',
                      'steps': args.steps, 'rounds': args.rounds,
                      'topic_env_steps_per_s': round(topic_rate, 1),
                      'builtin_sim_steps_per_s': round(builtin_rate, 1),
                      'ratio': round(ratio, 4), 'target': TARGET,
                      'meets_target': ratio >= TARGET}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
