"""Bag I/O benchmark: recorder throughput over DDS and bulk loading of transitions.

    scripts/with-env python bench/bag_io.py [--quick]

1. Recorder (rpe_replay_node recorder, its own process) recording Transitions published
   by another process (tests/bags/pub_transitions.py) as fast as it can, for K=1 and K=32
   transitions per message: recorded messages/s and transitions/s (from the bag's receive
   timestamps), plus a sustained run at 10x the stack's transition rate (300/s -> 3000/s,
   K=1, the hardest case) that must lose nothing.
2. load_transitions of 1M transitions from a bag (K=32 and K=1 messages), against the
   30 s target; rosbags' Reader + deserialize_cdr on the K=32 bag for reference.
3. The CDR decoder, side by side at K=1 and K=32 on the same scanned messages: the
   project's numpy decoder (rpe_core.bags.decode) against rosbags' deserialize_cdr, both
   filling the same six arrays (checked equal). The numpy decoder stays only if it is
   faster at both K (``keep_numpy_decoder``).

Last line: one JSON object. value = recorder max transitions/s at K=1; baseline = 3000
(10 x the stack's ~300 transitions/s); ratio = value / baseline (>= 1: keeps up).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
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
from rpe_core.bags.decode import decode_transitions, gather_elems  # noqa: E402
from rpe_core.domains import process_domain  # noqa: E402

STACK_RATE = 300          # transitions/s of the running stack (upper end of ~200-300)


def _env():
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(process_domain())
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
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


FIELDS = ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated')


def decode_numpy(scans, od: int, ad: int) -> dict:
    """Every Transitions message of ``scans`` (all with the same count) with the numpy
    decoder: field positions for all messages at once, then one gather per field."""
    parts = {name: [] for name in FIELDS}
    for s in scans:
        d = decode_transitions(s.buf, s.offset, s.length)
        g = np.nonzero(d['ok'])[0]
        k = int(d['count'][g[0]])
        base, f = d['data'][g], d['fields']
        for name, n, dtype in (('obs', k * od, np.float32), ('action', k * ad, np.float32),
                               ('reward', k, np.float32), ('next_obs', k * od, np.float32),
                               ('terminated', k, np.uint8), ('truncated', k, np.uint8)):
            parts[name].append(gather_elems(s.buf, base + f[name][0][g], n, dtype).reshape(-1))
    return {name: v[0] if len(v) == 1 else np.concatenate(v) for name, v in parts.items()}


def decode_rosbags(scans) -> dict:
    """The same with rosbags' deserializer, message by message (no copy of the bytes)."""
    store = bags.typestore()
    parts = {name: [] for name in FIELDS}
    for s in scans:
        view = memoryview(s.buf)
        for o, n in zip(s.offset.tolist(), s.length.tolist()):
            m = store.deserialize_cdr(view[o:o + n], bags.TRANSITIONS)
            for name in FIELDS:
                parts[name].append(getattr(m, name))
    return {name: np.concatenate(v) for name, v in parts.items()}


def compare_decoders(path: pathlib.Path, k: int, repeats: int = 3) -> dict:
    """Best-of-``repeats`` seconds of both decoders, interleaved, on the same scans."""
    scans = [bags.scan_mcap(f) for f in bags.bag_files(path)[0]]
    best = {'numpy': float('inf'), 'rosbags': float('inf')}
    out = {}
    for _ in range(repeats):
        for name, fn in (('numpy', lambda: decode_numpy(scans, 11, 3)),
                         ('rosbags', lambda: decode_rosbags(scans))):
            t0 = time.perf_counter()
            out[name] = fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    for name in FIELDS:
        assert np.array_equal(out['numpy'][name], out['rosbags'][name]), name
    n = int(out['numpy']['reward'].size)
    return {'k': k, 'transitions': n, 'numpy_s': round(best['numpy'], 3),
            'rosbags_s': round(best['rosbags'], 3),
            'speedup': round(best['rosbags'] / best['numpy'], 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--quick', action='store_true', help='smaller counts (smoke run)')
    args = ap.parse_args(argv)
    scale = 0.1 if args.quick else 1.0
    tmp = pathlib.Path(tempfile.mkdtemp(prefix='bag_io_'))
    try:
        r1 = record(tmp, int(20000 * scale), 1)
        r32 = record(tmp, int(2000 * scale), 32)
        target = 10 * STACK_RATE
        sustained = record(tmp, int(target * 5 * scale), 1, rate=target)
        for name, r in (('k1', r1), ('k32', r32), ('sustained_3000_k1', sustained)):
            print(f'recorder {name}: {r}', flush=True)
        n_load = int(1_000_000 * scale)
        loads, decoders = {}, {}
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
            decoders[k] = compare_decoders(p, k, repeats=1 if k == 1 else 3)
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
        print('\nCDR decode of the same messages (best of runs, seconds; lower is better)')
        print(f'{"K":>3} {"transitions":>12} {"numpy":>9} {"rosbags":>9} {"speedup":>8}')
        for k in (1, 32):
            d = decoders[k]
            print(f'{k:>3} {d["transitions"]:>12} {d["numpy_s"]:>9.3f} {d["rosbags_s"]:>9.3f} '
                  f'{d["speedup"]:>7.1f}x', flush=True)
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
           'decode_numpy_k1_s': decoders[1]['numpy_s'],
           'decode_rosbags_k1_s': decoders[1]['rosbags_s'],
           'decode_numpy_k32_s': decoders[32]['numpy_s'],
           'decode_rosbags_k32_s': decoders[32]['rosbags_s'],
           'decode_speedup_k1': decoders[1]['speedup'],
           'decode_speedup_k32': decoders[32]['speedup'],
           'keep_numpy_decoder': bool(decoders[1]['speedup'] > 1 and decoders[32]['speedup'] > 1),
           'quick': bool(args.quick)}
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
