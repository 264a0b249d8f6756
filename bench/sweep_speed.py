"""Sweep speed: S seeds of one config, ``rpe-train --seeds`` vs SB3 TD3 run as S processes.

Ours: seeds 0..S-1 with batched networks (rpe_core.training.multiseed), TD3 + RPE-PER on
HalfCheetah-v5. SB3: the same S seeds as S separate processes started
together and scheduled by the OS over the same cores -- the usual way to run a sweep --
each with torch's default threads (out of the box, here oversubscribing the cores) and
with 1 thread each (the better setting for S processes on few cores). Both sides use the
learner_speed.py loops (same hyperparameters, warm-up, settle and measured steps).

Throughput is seed-steps/s. Ours: S * measured steps / measured time. SB3: the sum of the
S processes' own measured rates (when they overlap imperfectly this overstates SB3, i.e.
favours the baseline). Efficiency is seed-steps per CPU-second (user+system time of all
threads of all processes over the measured window): on a shared machine the wall-clock
rate mostly says how much of the CPU the runs got -- S processes get S shares where one
process gets one -- while the CPU-time rate says how much work each seed-step costs.
Each (ours, SB3) set runs back to back, ``--repeat`` times interleaved; medians reported.
Ours runs as ``rpe-train --seeds`` does out of the box (one process per core, each batching
its share of the seeds on one thread; the JSON's value) and as one process of all S seeds
with ``--threads N`` (default: one per core).

The LAST line is one JSON object: value = ours seed-steps/s (first precision), baseline =
SB3's best (the faster of its thread settings), ratio = value / baseline, rows = all.

    scripts/with-env python bench/sweep_speed.py [--seeds 4] [--repeat 3]
        [--precision fp32 bf16] [--threads default]

``--per-process K ...`` measures instead how the cost of a seed-step depends on the number
of seeds batched in one process (``rpe-sweep --seeds-per-task``), in the study's
configuration by default (``--env HalfCheetah-v4 --buffer rpe``): for each K, one process
of K seeds on one thread, seed-steps per CPU-second (robust to other load on the machine,
unlike seed-steps/s), for each ``--algo`` (td3, sac) and each ``--learner``: ``batched``
(what ``rpe-train --seeds`` runs: the K seeds' networks batched) and ``separate`` (K
ordinary agents in one process, one after the other). The JSON's value is the best K's
seed-steps per CPU-second of the first algo and learner; baseline is its K = 1's; ``best``
names K; ``rows`` holds every algo/learner/K.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import learner_speed as ls  # noqa: E402  (the two loops and the worker helpers)


def _worker_cmd(args, kind: str, threads: str, seed: int, precision: str = 'fp32',
                seeds: int | None = None, algo: str = 'td3', learner: str = 'batched') -> list:
    return [sys.executable, str(Path(__file__).resolve()), '--worker', kind,
            '--algo', algo, '--learner', learner,
            '--worker-seed', str(seed), '--threads', threads, '--precision', precision,
            '--seeds', str(seeds or args.seeds), '--env', args.env, '--buffer', args.buffer,
            '--warmup', str(args.warmup), '--settle', str(args.settle),
            '--measure', str(args.measure), '--device', args.device]


def worker(args) -> int:
    kw = dict(env_id=args.env, warmup=args.warmup, settle=args.settle, measure=args.measure,
              device=args.device)
    if args.worker == 'ours':
        seeds = list(range(args.worker_seed, args.worker_seed + args.seeds))
        r = ls.ours(args.algo[0], args.buffer, seed=0, precision=args.precision, seeds=seeds,
                    threads=ls.resolve_threads(args.threads), learner=args.learner[0], **kw)
    else:                            # no rpe_core import here: SB3 gets its own defaults
        r = ls.sb3('td3', seed=args.worker_seed,
                   threads=None if args.threads == 'default' else int(args.threads), **kw)
    print(json.dumps(r))
    return 0


def per_process(args) -> int:
    """Seed-steps per CPU-second of one single-thread process of K seeds, per algo, learner
    and K, measured ``--repeat`` times interleaved (one process at a time); medians."""
    ks = sorted(set(args.per_process))
    if ks[0] < 1:
        print('sweep_speed: --per-process values must be >= 1', file=sys.stderr)
        return 2
    cases = [(algo, learner, k) for algo in args.algo for learner in args.learner for k in ks
             if k > 1 or learner == args.learner[0]]      # K = 1: one agent either way
    runs = {c: [] for c in cases}
    for _ in range(max(1, args.repeat)):
        for algo, learner, k in cases:
            r = ls.run_workers([_worker_cmd(args, 'ours', '1', 0, args.precision[0], seeds=k,
                                            algo=algo, learner=learner)])[0]
            runs[(algo, learner, k)].append((r['steps_per_s'], k * args.measure / r['cpu_s']))
            print(f'{algo} {learner} K={k}: {r["steps_per_s"]:.1f} seed-steps/s, '
                  f'{k * args.measure / r["cpu_s"]:.1f} per CPU-s', flush=True)
    med = {c: (float(np.median([a for a, _ in v])), float(np.median([b for _, b in v])))
           for c, v in runs.items()}
    first = [c for c in cases if c[0] == args.algo[0] and c[1] == args.learner[0]]
    best = max(first, key=lambda c: med[c][1])
    print(f'{"/".join(a.upper() for a in args.algo)} + {args.buffer} on {args.env}: one process, '
          f'one thread, K seeds; {args.measure} measured steps per seed after {args.warmup} '
          f'random + {args.settle} learning steps; {args.repeat} interleaved repeat(s), medians')
    print('| algo | learner | K seeds per process | seed-steps/s (this process) | '
          'seed-steps per CPU-s | vs K = 1 |')
    print('| --- | --- | --- | --- | --- | --- |')
    for algo, learner, k in cases:
        one = med[(algo, args.learner[0], ks[0])][1]
        print(f'| {algo} | {learner} | {k} | {med[(algo, learner, k)][0]:.1f} | '
              f'{med[(algo, learner, k)][1]:.1f} | {med[(algo, learner, k)][1] / one:.2f}x |')
    base = med[first[0]][1]
    print(json.dumps({'bench': 'sweep_speed_per_process', 'value': round(med[best][1], 2),
                      'unit': 'seed-steps per CPU-s', 'baseline': round(base, 2),
                      'ratio': round(med[best][1] / base, 3), 'best': best[2],
                      'algo': args.algo[0], 'learner': args.learner[0],
                      'env': args.env, 'buffer': args.buffer, 'precision': args.precision[0],
                      'repeat': args.repeat,
                      'rows': {f'{a}/{lrn}/{k}': {'seed_steps_per_s': round(v[0], 2),
                                                  'seed_steps_per_cpu_s': round(v[1], 2)}
                               for (a, lrn, k), v in med.items()}}))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seeds', type=int, default=4, help='S: seeds 0..S-1')
    ap.add_argument('--env', default='HalfCheetah-v5')
    ap.add_argument('--buffer', default='rpe')
    ap.add_argument('--warmup', type=int, default=1000)
    ap.add_argument('--settle', type=int, default=200)
    ap.add_argument('--measure', type=int, default=1000)
    ap.add_argument('--device', default='cpu')
    ap.add_argument('--threads', default='cores',
                    help="ours in one process: 'cores' (one torch thread per core) or N")
    ap.add_argument('--sb3-threads', nargs='+', default=['default', '1'],
                    help="SB3 per-process torch threads: 'default' and/or N")
    ap.add_argument('--precision', nargs='+', default=['fp32'], choices=['fp32', 'bf16'])
    ap.add_argument('--algo', nargs='+', default=['td3'], choices=['td3', 'sac'],
                    help='--per-process: the algorithms measured (the first: the JSON value)')
    ap.add_argument('--learner', nargs='+', default=['batched'], choices=['batched', 'separate'],
                    help='--per-process: the seed learners measured (batched: rpe-train --seeds)')
    ap.add_argument('--repeat', type=int, default=1)
    ap.add_argument('--per-process', type=int, nargs='+', metavar='K',
                    help='measure seed-steps per CPU-second of one process of K seeds for '
                         'each K (no SB3), e.g. 1 2 4 8')
    ap.add_argument('--worker', choices=['ours', 'sb3'], help=argparse.SUPPRESS)
    ap.add_argument('--worker-seed', type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        args.precision = args.precision[0]
        return worker(args)

    if args.per_process:
        return per_process(args)
    # The workers are separate processes, each with its own OpenMP and thread settings.
    S, cores = args.seeds, len(os.sched_getaffinity(0))
    one_process_threads = str(cores) if args.threads == 'cores' else args.threads
    # rpe-train --seeds out of the box: one process per core, each batching its share
    # (rpe_core.training.multiseed.seed_groups: contiguous, sizes differing by at most one)
    P = min(S, cores)
    sizes = [S // P + (1 if i < S % P else 0) for i in range(P)]
    groups = [list(range(sum(sizes[:i]), sum(sizes[:i + 1]))) for i in range(P)]
    runs = {}                                            # name -> [(steps/s, steps/cpu-s)]
    threads_of = {}
    for _ in range(max(1, args.repeat)):                 # interleaved, side by side
        for p in args.precision:
            name = (f'rpe-train --seeds 0-{S - 1} ({args.buffer}, {p}): {len(groups)} '
                    f'process(es) of {"/".join(str(len(g)) for g in groups)} seeds')
            rs = ls.run_workers([_worker_cmd(args, 'ours', '1', g[0], p, seeds=len(g))
                                 for g in groups])
            rate = sum(r['steps_per_s'] for r in rs)
            per_cpu = S * args.measure / sum(r['cpu_s'] for r in rs)
            runs.setdefault(name, []).append((rate, per_cpu))
            threads_of[name] = '1 (1 each)'
            name = f'rpe-train --seeds 0-{S - 1} --threads N ({args.buffer}, {p}): 1 process'
            r = ls.run_workers([_worker_cmd(args, 'ours', one_process_threads, 0, p)])[0]
            runs.setdefault(name, []).append((r['steps_per_s'], r['steps_per_cpu_s']))
            threads_of[name] = f"{one_process_threads} ({r['threads']})"
        for t in args.sb3_threads:
            name = f'SB3 TD3, {S} processes'
            name += '' if t == 'default' else f', {t} thread(s) each'
            rs = ls.run_workers([_worker_cmd(args, 'sb3', t, s) for s in range(S)],
                                [ls.worker_env(False)] * S)
            rate = sum(r['steps_per_s'] for r in rs)
            per_cpu = S * args.measure / sum(r['cpu_s'] for r in rs)
            runs.setdefault(name, []).append((rate, per_cpu))
            threads_of[name] = f"{t} ({rs[0]['threads']} each)"
    med = {n: (float(np.median([a for a, _ in v])), float(np.median([b for _, b in v])))
           for n, v in runs.items()}
    sb3_names = [n for n in med if n.startswith('SB3')]
    best = max(sb3_names, key=lambda n: med[n][0])
    best_cpu = max(sb3_names, key=lambda n: med[n][1])
    print(f'{S} seeds of TD3 on {args.env}, {args.measure} measured steps per seed after '
          f'{args.warmup} random + {args.settle} learning steps; device {args.device}; '
          f'{args.repeat} interleaved repeat(s), medians')
    print('| run | torch threads | seed-steps/s | vs SB3 best | seed-steps per CPU-s | '
          'vs SB3 best | runs (seed-steps/s) |')
    print('| --- | --- | --- | --- | --- | --- | --- |')
    for n, (rate, per_cpu) in med.items():
        print(f'| {n} | {threads_of[n]} | {rate:.1f} | {rate / med[best][0]:.2f}x | '
              f'{per_cpu:.1f} | {per_cpu / med[best_cpu][1]:.2f}x | '
              f'{[round(a, 1) for a, _ in runs[n]]} |')
    n0 = next(n for n in med if n.startswith('rpe-train'))
    result = {'bench': 'sweep_speed', 'value': round(med[n0][0], 2), 'unit': 'seed-steps/s',
              'baseline': round(med[best][0], 2), 'ratio': round(med[n0][0] / med[best][0], 3),
              'cpu_value': round(med[n0][1], 2), 'cpu_baseline': round(med[best_cpu][1], 2),
              'cpu_ratio': round(med[n0][1] / med[best_cpu][1], 3),
              'seeds': S, 'env': args.env, 'buffer': args.buffer, 'device': args.device,
              'precision': args.precision[0], 'repeat': args.repeat,
              'rows': {n: {'seed_steps_per_s': round(a, 2), 'seed_steps_per_cpu_s': round(b, 2),
                           'threads': threads_of[n]} for n, (a, b) in med.items()}}
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
