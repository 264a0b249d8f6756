"""Bag I/O benchmark: recorder throughput over DDS and bulk loading of transitions.

    scripts/with-env python bench/bag_io.py [--quick]

1. Recorder (rpe_replay_node recorder, its own process) recording Transitions published
   by another process (tests/bags/pub_transitions.py) as fast as it can, for K=1 and K=32
   transitions per message: recorded messages/s and transitions/s (from the bag's receive
   timestamps), plus a sustained run at 10x the stack's transition rate (300/s -> 3000/s,
   K=1, the hardest case) that must lose nothing.
2. load_transitions of 1M transitions from a bag (K=32 and K=1 messages), against the
   30 s target; rosbags' Reader + deserialize_cdr on the K=32 bag for reference.

Last line: one JSON object. value = recorder max transitions/s at K=1; baseline = 3000
(10 x the stack's ~300 transitions/s); ratio = value / baseline (>= 1: keeps up).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
ENV = str(REPO / 'scripts' / 'with-env')
sys.path.insert(0, str(REPO / 'tests' / 'bags'))

from rpe_core import bags  # noqa: E402

STACK_RATE = 300          # transitions/s of the running stack (upper end of ~200-300)


def _env():
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(random.Random(os.getpid() ^ int(time.time())).randint(101, 200)
                               % 101 + 1)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def record(tmp: pathlib.Path, count: int, k: int, rate: float = 0.0) -> dict:
    out = tmp / f'rec_k{k}_r{int(rate)}'
    env = _env()
    ns = f'/bench{os.getpid()}'      # own namespace: no cross-talk with other stacks
    rec = subprocess.Popen([ENV, 'ros2', 'run', 'rpe_replay_node', 'recorder', '--ros-args',
                            '-p', f'output:={out}', '-p', f'topics:=[{ns}/transitions]'],
                           env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        pub = subprocess.run([ENV, 'python', str(REPO / 'tests' / 'bags' / 'pub_transitions.py'),
                              '--count', str(count), '--k', str(k), '--rate', str(rate),
                              '--linger', '2', '--ns', ns], env=env, capture_output=True, text=True,
                             timeout=300)
    finally:
        os.killpg(rec.pid, signal.SIGINT)
        log = rec.communicate(timeout=60)[0]
    pub_line = pub.stdout.strip().splitlines()[-1] if pub.stdout.strip() else pub.stderr
    scan = [bags.scan_mcap(f) for f in bags.bag_files(out)[0]]
    t = np.concatenate([s.log_time for s in scan])
    tcid = {cid for s in scan for cid, ch in s.channels.items() if ch[0] == f'{ns}/transitions'}
    n = int(sum(np.isin(s.channel, list(tcid)).sum() for s in scan))
    span = (t.max() - t.min()) / 1e9 if t.size > 1 else float('nan')
    pub_s = float(pub_line.split(' in ')[1].rstrip('s')) if ' in ' in pub_line else float('nan')
    shutil.rmtree(out, ignore_errors=True)
    return {'k': k, 'published': count, 'recorded': n, 'lost': count - n,
            'record_span_s': round(span, 3), 'msgs_per_s': round(n / span, 1),
            'transitions_per_s': round(n * k / span, 1),
            'publish_msgs_per_s': round(count / pub_s, 1),
            'finalised': 'finalised' in log}


def make_bag(path: pathlib.Path, transitions: int, k: int, distinct: int = 4096) -> float:
    from rclpy.serialization import serialize_message
    from pub_transitions import make_msg
    msgs = [serialize_message(make_msg(0, i, k, 11, 3)) for i in range(distinct)]
    t0 = time.perf_counter()
    w = bags.BagWriter(path)
    w.open()
    c = w.add_topic('/transitions', bags.TRANSITIONS)
    n = transitions // k
    for i in range(n):
        w.write(c, 1_000_000_000 + i * 1000, msgs[i % distinct])
    w.close()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--quick', action='store_true', help='smaller counts (smoke run)')
    args = ap.parse_args(argv)
    scale = 0.1 if args.quick else 1.0
    tmp = pathlib.Path(tempfile.mkdtemp(prefix='bag_io_'))
    res = {}
    try:
        r1 = record(tmp, int(20000 * scale), 1)
        r32 = record(tmp, int(2000 * scale), 32)
        target = 10 * STACK_RATE
        sustained = record(tmp, int(target * 5 * scale), 1, rate=target)
        for name, r in (('k1', r1), ('k32', r32), ('sustained_3000_k1', sustained)):
            print(f'recorder {name}: {r}', flush=True)
        n_load = int(1_000_000 * scale)
        loads = {}
        for k in (32, 1):
            p = tmp / f'load_k{k}'
            wt = make_bag(p, n_load, k)
            size = sum(f.stat().st_size for f in bags.bag_files(p)[0])
            t0 = time.perf_counter()
            data, _, rep = bags.load_transitions(p)
            dt = time.perf_counter() - t0
            assert rep.loaded == (n_load // k) * k and rep.skipped == 0, rep.summary()
            loads[k] = {'seconds': round(dt, 2), 'transitions': rep.loaded,
                        'bag_mb': round(size / 2**20, 1), 'write_s': round(wt, 2)}
            print(f'load K={k}: {loads[k]}', flush=True)
        # rosbags' own reader + deserializer, K=32 bag, for reference
        from rosbags.rosbag2 import Reader
        store = bags.typestore()
        t0 = time.perf_counter()
        obs = []
        with Reader(tmp / 'load_k32') as reader:
            for conn, _ts, raw in reader.messages():
                obs.append(store.deserialize_cdr(raw, conn.msgtype).obs)
        np.concatenate(obs)
        rosbags_s = time.perf_counter() - t0
        print(f'rosbags reader+deserialize K=32: {rosbags_s:.2f}s', flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    value = r1['transitions_per_s']
    out = {'bench': 'bag_io', 'value': value, 'unit': 'transitions/s',
           'baseline': 10 * STACK_RATE, 'ratio': round(value / (10 * STACK_RATE), 2),
           'recorder_k1_msgs_per_s': r1['msgs_per_s'],
           'recorder_k1_transitions_per_s': r1['transitions_per_s'],
           'recorder_k1_lost': r1['lost'],
           'recorder_k32_msgs_per_s': r32['msgs_per_s'],
           'recorder_k32_transitions_per_s': r32['transitions_per_s'],
           'recorder_k32_lost': r32['lost'],
           'sustained_10x_k1_rate': sustained['transitions_per_s'],
           'sustained_10x_k1_lost': sustained['lost'],
           'keeps_up_10x': bool(sustained['lost'] == 0 and r1['transitions_per_s'] >= 3000),
           'load_1M_k32_s': loads[32]['seconds'], 'load_1M_k1_s': loads[1]['seconds'],
           'load_target_s': 30.0,
           'load_ok': bool(max(loads[32]['seconds'], loads[1]['seconds']) <= 30),
           'rosbags_load_1M_k32_s': round(rosbags_s, 2),
           'quick': bool(args.quick)}
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
