"""Stack speed: the ROS 2 graph vs rpe-train vs Stable-Baselines3 TD3, in one run.

1. The stack (``ros2 run rpe_learner_node train``: sim, replay, learner processes over
   Fast DDS, rate limiter at one update per env step), TD3 + RPE-PER on HalfCheetah-v5:
   env-steps/s and updates/s over the steady-state window, read from the graph
   (replay/flow and learner/stats) by this script.
2. ``rpe-train`` in-process with the same config (bench/learner_speed.py's loop).
3. Stable-Baselines3 TD3 with the same sizes (bench/learner_speed.py).
4. The replay service alone: SampleBatch batches/s of 256 to a client keeping
   ``--in-flight`` requests outstanding (rate limiter off, buffer preloaded).
5. The MAC's cost: the stack again with ``train --no-key`` (nodes sign and check
   nothing); ``mac_ratio`` = keyed env-steps/s / unkeyed. ``--mac-only`` runs just this
   comparison, as unkeyed, keyed, keyed, unkeyed (so a drift of the machine's load
   cancels), and prints its own JSON line.

Run inside the environment (localhost DDS, its own ROS_DOMAIN_ID):

    scripts/with-env python bench/stack_speed.py

The LAST line is one JSON object: value = stack env-steps/s, baseline = SB3 TD3's,
ratio = value / baseline, plus vs_rpe_train and service_batches_per_s.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
NAMESPACE = '/rpe/stack_bench'
sys.path.insert(0, str(REPO / 'bench'))


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def stack(env_id: str, warmup: int, settle: int, measure: int, threads: int, seed: int,
          in_flight: int, keyed: bool = True) -> dict:
    """Steady-state rates of the whole graph, measured from outside it."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rpe_interfaces.msg import ReplayStats, TrainingStats
    from rpe_graph import graph

    total = warmup + settle + measure
    out = Path(tempfile.mkdtemp(prefix='rpe_stack_bench_')) / 'run'
    cmd = ['ros2', 'run', 'rpe_learner_node', 'train', '--algo', 'td3', '--buffer', 'rpe',
           '--env', env_id, '--steps', str(total + 2000), '--start-steps', str(warmup),
           '--eval-every', str(10 * total), '--seed', str(seed), '--out', str(out),
           '--no-record', '--no-progress', '--threads', str(threads),
           '--requests-in-flight', str(in_flight), '--buffer-size', str(max(total * 2, 10_000)),
           '--namespace', NAMESPACE] + ([] if keyed else ['--no-key'])
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    rclpy.init()
    node = rclpy.create_node('stack_bench', namespace=NAMESPACE)   # the run's topics
    state = {'inserts': 0, 'updates': 0}
    # replay/stats (2 Hz), not the high-rate replay/flow: this observer must not take
    # the CPU it is measuring.
    node.create_subscription(ReplayStats, graph.REPLAY_STATS,
                             lambda m: state.__setitem__('inserts', m.inserts), graph.STATS_QOS)
    node.create_subscription(TrainingStats, graph.LEARNER_STATS,
                             lambda m: state.__setitem__('updates', m.updates), graph.STATS_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def wait_steps(n, timeout):
        deadline = time.monotonic() + timeout
        while state['inserts'] < n:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f'stack did not reach {n} steps (at {state["inserts"]}); '
                                   f'see {out}/logs')
            executor.spin_once(timeout_sec=0.1)
        return time.perf_counter(), state['inserts'], state['updates']

    try:
        t0, s0, u0 = wait_steps(warmup + settle, 900)
        t1, s1, u1 = wait_steps(warmup + settle + measure, 900)
    finally:
        _stop(proc)
        node.destroy_node()
        rclpy.try_shutdown()
    dt = t1 - t0
    # learner/stats arrive once a second: updates over the window from the replay's count
    # would be exact, but the ratio is held at 1 by the limiter, so steps ~ updates.
    return {'steps_per_s': (s1 - s0) / dt, 'updates_per_s': (u1 - u0) / dt, 'seconds': dt,
            'logs': str(out / 'logs')}


def service(env_id: str, batches: int, in_flight: int, batch_size: int = 256) -> dict:
    """Batches/s of SampleBatch to a pipelined client (rate limiter off)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rpe_core.transport import wire
    from rpe_core.envs import get_env_spec
    from rpe_core.replay.api import ROLE_SCORE
    from rpe_interfaces.msg import Transitions
    from rpe_interfaces.srv import SampleBatch
    from rpe_graph import graph

    spec = get_env_spec(env_id)
    replay = subprocess.Popen(
        ['ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args', '-p', f'env:={env_id}',
         '-p', 'buffer_size:=100000', '-p', 'updates_per_step:=0.0',
         '-p', 'start_steps:=1000'],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node('service_bench')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        pub = node.create_publisher(Transitions, graph.TRANSITIONS, graph.TRANSITIONS_QOS)
        client = node.create_client(SampleBatch, graph.SAMPLE_BATCH)
        if not client.wait_for_service(timeout_sec=60):
            raise RuntimeError('replay service did not come up')
        while pub.get_subscription_count() == 0:
            executor.spin_once(timeout_sec=0.05)
        rng = np.random.default_rng(0)
        k = 1000
        for chunk in range(20):   # 20,000 transitions
            m = Transitions()
            m.env_id, m.sim_id, m.count = env_id, 'bench', k
            m.obs_dim, m.act_dim = spec.obs_dim, spec.act_dim
            m.episode_id = np.zeros(k, np.uint64)
            m.step_index = np.arange(k, dtype=np.uint32)
            m.obs = rng.normal(size=k * spec.obs_dim).astype(np.float32)
            m.next_obs = rng.normal(size=k * spec.obs_dim).astype(np.float32)
            m.action = rng.uniform(-1, 1, size=k * spec.act_dim).astype(np.float32)
            m.reward = rng.normal(size=k).astype(np.float32)
            m.terminated = np.zeros(k, np.uint8)
            m.truncated = np.zeros(k, np.uint8)
            pub.publish(m)
        request = SampleBatch.Request(batch_size=batch_size)

        def ready_ok():   # wait until the buffer is ready
            f = client.call_async(request)
            rclpy.spin_until_future_complete(node, f, executor=executor, timeout_sec=10)
            return f.result() is not None and f.result().status == 0
        deadline = time.monotonic() + 60
        while not ready_ok():
            if time.monotonic() > deadline:
                raise RuntimeError('replay never became ready')
        futures, done, rows = [], 0, 0
        t0 = time.perf_counter()
        while done < batches:
            while len(futures) < in_flight:
                futures.append(client.call_async(request))
            executor.spin_once(timeout_sec=0.01)
            while futures and futures[0].done():
                r = futures.pop(0).result()
                assert r.status == 0, r.message
                batch = wire.read_sample_response(r)   # what a learner does
                # not counted: the rows stored since the last batch, sent for scoring
                rows += int((batch.roles != ROLE_SCORE).sum())
                done += 1
        dt = time.perf_counter() - t0
        assert rows == done * batch_size
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        _stop(replay)
    return {'batches_per_s': done / dt, 'in_flight': in_flight, 'batch_size': batch_size}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--env', default='HalfCheetah-v5')
    ap.add_argument('--warmup', type=int, default=1000)
    ap.add_argument('--settle', type=int, default=500)
    ap.add_argument('--measure', type=int, default=2000)
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--in-flight', type=int, default=4)
    ap.add_argument('--service-batches', type=int, default=2000)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--skip-sb3', action='store_true')
    ap.add_argument('--mac-only', action='store_true',
                    help='only the MAC on/off comparison of the stack (4 runs, ABBA)')
    args = ap.parse_args(argv)
    if 'ROS_DOMAIN_ID' not in os.environ:
        from rpe_core.domains import process_domain
        os.environ['ROS_DOMAIN_ID'] = str(process_domain())
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import learner_speed

    common = dict(env_id=args.env, warmup=args.warmup, settle=args.settle,
                  measure=args.measure, threads=args.threads, seed=args.seed)
    if args.mac_only:
        return mac_comparison(args, common)
    results = {}
    results['service'] = service(args.env, args.service_batches, 8)
    results['stack'] = stack(in_flight=args.in_flight, **common)
    results['stack_no_key'] = stack(in_flight=args.in_flight, keyed=False, **common)
    results['rpe_train'] = learner_speed.ours('td3', 'rpe', device='cpu', **common)
    if not args.skip_sb3:
        results['sb3_td3'] = learner_speed.sb3('td3', device='cpu', **common)

    print(f'HalfCheetah-v5 TD3, batch 256, 256x256, one update per env step, '
          f'{args.threads} torch thread(s), {args.measure} measured steps')
    print(f'{"":24s}{"env-steps/s":>14s}{"updates/s":>12s}')
    for name in ('stack', 'stack_no_key', 'rpe_train', 'sb3_td3'):
        if name in results:
            r = results[name]
            print(f'{name:24s}{r["steps_per_s"]:14.1f}{r.get("updates_per_s", float("nan")):12.1f}')
    print(f'replay service: {results["service"]["batches_per_s"]:.0f} batches/s of 256 '
          f'({results["service"]["in_flight"]} requests in flight)')
    value = results['stack']['steps_per_s']
    baseline = results['sb3_td3']['steps_per_s'] if 'sb3_td3' in results else None
    print(json.dumps({
        'bench': 'stack_speed', 'value': round(value, 1), 'unit': 'steps/s',
        'baseline': round(baseline, 1) if baseline else None,
        'ratio': round(value / baseline, 3) if baseline else None,
        'vs_rpe_train': round(value / results['rpe_train']['steps_per_s'], 3),
        'service_batches_per_s': round(results['service']['batches_per_s'], 1),
        'stack_updates_per_s': round(results['stack']['updates_per_s'], 1),
        'stack_no_key_steps_per_s': round(results['stack_no_key']['steps_per_s'], 1),
        'mac_ratio': round(value / results['stack_no_key']['steps_per_s'], 3),
        'rpe_train_steps_per_s': round(results['rpe_train']['steps_per_s'], 1)}))
    return 0


def mac_comparison(args, common: dict) -> int:
    """The stack unkeyed and keyed, ABBA; the JSON line's ratio = keyed / unkeyed."""
    runs = {True: [], False: []}
    for keyed in (False, True, True, False):
        r = stack(in_flight=args.in_flight, keyed=keyed, **common)
        runs[keyed].append(r['steps_per_s'])
        print(f'{"keyed" if keyed else "unkeyed":10s}{r["steps_per_s"]:10.1f} env-steps/s '
              f'{r["updates_per_s"]:8.1f} updates/s over {r["seconds"]:.0f} s', flush=True)
    on, off = float(np.mean(runs[True])), float(np.mean(runs[False]))
    print(json.dumps({'bench': 'stack_speed_mac', 'env': args.env, 'value': round(on, 1),
                      'unit': 'steps/s', 'baseline': round(off, 1),
                      'ratio': round(on / off, 3),
                      'keyed_runs': [round(v, 1) for v in runs[True]],
                      'unkeyed_runs': [round(v, 1) for v in runs[False]],
                      'measure_steps': args.measure}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
