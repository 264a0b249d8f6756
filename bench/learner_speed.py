"""Learner-loop speed: environment steps/s of rpe-train vs Stable-Baselines3, side by side.

Both loops: HalfCheetah-v5, one gradient update per env step (SB3: train_freq=1,
gradient_steps=1), batch 256, actor and critic 256x256, Adam 3e-4, the same number of
random warm-up steps (ours ``start_steps`` == SB3 ``learning_starts``). The clock runs over
``--measure`` steps after ``--warmup`` + ``--settle`` steps (the settle steps already
learn, so allocators/caches are warm). Ours: TD3 with the RPE-PER buffer (EMCN critic: it
also predicts reward and next state, i.e. more work than SB3's plain critic) and, with
``--sac``, SAC + RPE-PER vs SB3 SAC.

Thread settings (``--threads``, several allowed): ``default`` = each library out of the
box (rpe-train: the adaptive thread count, ``training/threads.py``; SB3: torch's default,
one thread per core; both with OpenMP's default waits), or a number = that many torch
threads for both. ``--hog K`` runs K busy-looping processes beside every run.
``--sb3-passive`` adds SB3 rows with ``OMP_WAIT_POLICY=PASSIVE`` too (equal settings).
``--precision`` adds rows for rpe-train at other ``agent.precision`` values (SB3 stays
fp32). Every run is its own process (so each library gets its own OpenMP settings), one
at a time; each (ours, SB3) set runs back to back, ``--repeat`` times interleaved, and
medians are reported. Besides steps/s (wall clock: on a shared machine, the share of the
CPU the process got) each run reports steps per CPU-second (all its threads' user+system
time), which the machine's other load affects much less.

Each run is its own process, timed twice: inside, over the measured steps, and from
outside as a whole (start-up, imports, warm-up and all: ``process_s`` and its CPU-seconds),
as a user experiences it.

Prints a table; the LAST line is one JSON object (the first row: default threads, the
first precision):
  {"bench": "learner_speed", "value": ours_td3_steps_per_s, "unit": "steps/s",
   "baseline": sb3_td3_steps_per_s, "ratio": value / baseline, "rows": [...], ...}

    scripts/with-env python bench/learner_speed.py [--threads default 1]
        [--precision fp32 bf16] [--repeat 3] [--sac] [--device cpu]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'src' / 'rpe_core'))


def resolve_threads(value) -> int:
    """'default' -> what rpe-train (and torch) use out of the box; else the number."""
    from rpe_core.training.rng import default_threads
    return default_threads() if value in (None, 'default') else int(value)


def ours(algo: str, buffer: str, env_id: str, warmup: int, settle: int, measure: int,
         device: str, threads: int, seed: int, precision: str = 'fp32',
         seeds: list[int] | None = None, learner: str = 'batched') -> dict:
    """rpe-train's loop in this process; with ``seeds``, ``rpe-train --seeds`` (``learner``
    'batched', its default; 'separate': the S seeds' ordinary agents one after the other).
    ``steps_per_s`` counts seed-steps (S env steps per loop step)."""
    import torch
    from rpe_core.config import AgentConfig, TrainConfig
    from rpe_core.training.loop import Trainer

    total = warmup + settle + measure
    cfg = TrainConfig(algo=algo, buffer=buffer, env=env_id, steps=total + 1, seed=seed,
                      start_steps=warmup, eval_every=10 * total, eval_episodes=1,
                      buffer_size=max(total, 10_000), checkpoint_every=0,
                      agent=AgentConfig(batch_size=256, device=device, precision=precision))
    out = Path(tempfile.mkdtemp(prefix='rpe_bench_'))
    try:
        if seeds:
            from rpe_core.training.multiseed import MultiSeedTrainer
            tr = MultiSeedTrainer(cfg, seeds, out / 'run', progress=False, threads=threads,
                                  learner=learner)
        else:
            tr = Trainer(cfg, out / 'run', progress=False, threads=threads)
        try:
            tr.train(interrupt_at=warmup + settle)
            u0 = tr.agent.updates
            t0, t0_abs, c0 = time.perf_counter(), time.time(), time.process_time()
            tr.train(interrupt_at=total)
            dt, t1_abs, cpu = time.perf_counter() - t0, time.time(), time.process_time() - c0
            updates = tr.agent.updates - u0
            tr_use = tr.thread_policy.use.to_dict()
        finally:
            tr.close()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    n = len(seeds) if seeds else 1
    return {'steps_per_s': n * measure / dt, 'updates_per_s': n * updates / dt, 'seconds': dt,
            'steps_per_cpu_s': n * measure / cpu, 'cpu_s': cpu,
            't0': t0_abs, 't1': t1_abs, 'threads': torch.get_num_threads(), 'seeds': n,
            'thread_use': tr_use}


def sb3(algo: str, env_id: str, warmup: int, settle: int, measure: int, device: str,
        threads: int, seed: int) -> dict:
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    if threads is not None:          # None: torch's own default, as SB3 runs out of the box
        torch.set_num_threads(threads)
    total = warmup + settle + measure
    env = gym.make(env_id)
    act_dim = env.action_space.shape[0]
    common = dict(learning_rate=3e-4, buffer_size=max(total, 10_000), learning_starts=warmup,
                  batch_size=256, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1,
                  policy_kwargs=dict(net_arch=[256, 256]), device=device, seed=seed, verbose=0)
    if algo == 'td3':
        model = TD3('MlpPolicy', env, action_noise=NormalActionNoise(np.zeros(act_dim),
                                                                     0.1 * np.ones(act_dim)),
                    policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5, **common)
    else:
        model = SAC('MlpPolicy', env, ent_coef='auto', **common)

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t0 = self.t1 = None

        def _on_step(self) -> bool:
            now = (time.perf_counter(), time.time(), time.process_time())
            if self.num_timesteps == warmup + settle:
                self.t0, self.t0_abs, self.c0 = now
            elif self.num_timesteps == total:
                self.t1, self.t1_abs, self.c1 = now
            return True

    clock = Clock()
    model.learn(total_timesteps=total, callback=clock, progress_bar=False)
    env.close()
    dt = clock.t1 - clock.t0
    cpu = clock.c1 - clock.c0
    return {'steps_per_s': measure / dt, 'updates_per_s': measure / dt, 'seconds': dt,
            'steps_per_cpu_s': measure / cpu, 'cpu_s': cpu, 't0': clock.t0_abs,
            't1': clock.t1_abs, 'threads': torch.get_num_threads(),
            'seeds': 1}


def worker_env(passive: bool = False) -> dict:
    """The environment of a worker process: SB3's without rpe_core's OpenMP default
    (unless ``passive``, or the caller set OMP_WAIT_POLICY itself)."""
    env = dict(os.environ)
    if passive:
        env['OMP_WAIT_POLICY'] = 'PASSIVE'
    return env


def run_workers(cmds, envs=None) -> list[dict]:
    """Start the commands together; each prints one JSON object as its last line. Each
    result gains the whole process's wall time (start-up, imports and warm-up included) as
    ``process_s``, and, with one command, its CPU time (user + system, every thread) as
    ``process_cpu_s``."""
    envs = envs or [None] * len(cmds)
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=e) for c, e in zip(cmds, envs)]
    outs = []
    for p in procs:
        out, err = p.communicate()
        if p.returncode != 0:
            raise RuntimeError(f'worker failed ({p.returncode}): {" ".join(p.args)}\n'
                               f'{err[-2000:]}')
        outs.append(json.loads(out.strip().splitlines()[-1]))
        outs[-1]['process_s'] = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if len(cmds) == 1:
        outs[0]['process_cpu_s'] = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return outs


def _cpu() -> dict:
    from rpe_core.provenance import cpu
    return {**cpu(), 'cores': os.cpu_count(), 'load_avg': list(os.getloadavg())}


def _median(runs, key='steps_per_s') -> float:
    return float(np.median([x[key] for x in runs]))


def _worker(args) -> int:
    kw = dict(env_id=args.env, warmup=args.warmup, settle=args.settle, measure=args.measure,
              device=args.device, seed=args.seed)
    th = args.threads[0]
    if args.worker == 'ours':
        r = ours(args.algo, args.buffer, precision=args.precision[0],
                 threads=resolve_threads(th), **kw)
    else:                            # no rpe_core import here: SB3 gets its own defaults
        r = sb3(args.algo, threads=None if th == 'default' else int(th), **kw)
    print(json.dumps(r))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--env', default='HalfCheetah-v5')
    ap.add_argument('--warmup', type=int, default=1000, help='random steps (both)')
    ap.add_argument('--settle', type=int, default=200, help='learning steps before the clock')
    ap.add_argument('--measure', type=int, default=1000)
    ap.add_argument('--device', default='cpu')
    ap.add_argument('--threads', nargs='+', default=['default', '1'],
                    help="torch threads per row: 'default' (each library out of the box) or N")
    ap.add_argument('--precision', nargs='+', default=['fp32'], choices=['fp32', 'bf16'],
                    help='agent.precision values of our rows')
    ap.add_argument('--sb3-passive', action='store_true',
                    help='also run SB3 with OMP_WAIT_POLICY=PASSIVE (equal OpenMP settings)')
    ap.add_argument('--sac', action='store_true', help='also SAC + RPE-PER vs SB3 SAC')
    ap.add_argument('--buffer', default='rpe')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--repeat', type=int, default=1, help='alternate ours/SB3 this many times '
                    'and report the medians (use on a noisy, shared machine)')
    ap.add_argument('--hog', type=int, default=0, metavar='K',
                    help='run K busy-looping processes beside every run (a loaded machine: '
                         'the adaptive thread count must not collapse below one thread)')
    ap.add_argument('--worker', choices=['ours', 'sb3'], help=argparse.SUPPRESS)
    ap.add_argument('--algo', default='td3', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return _worker(args)

    def cmd(kind, algo, threads, precision='fp32'):
        return [sys.executable, str(Path(__file__).resolve()), '--worker', kind,
                '--algo', algo, '--threads', threads, '--precision', precision,
                '--env', args.env, '--buffer', args.buffer, '--seed', str(args.seed),
                '--warmup', str(args.warmup), '--settle', str(args.settle),
                '--measure', str(args.measure), '--device', args.device]

    sb3_modes = [False] + ([True] if args.sb3_passive else [])
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(args.hog)]
    try:
        rows = _rows(args, cmd, sb3_modes)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    _report(args, rows)
    return 0


def _rows(args, cmd, sb3_modes) -> list[dict]:
    rows = []
    for algo in ['td3'] + (['sac'] if args.sac else []):
        for th in args.threads:
            res = {p: [] for p in args.precision}
            base = {m: [] for m in sb3_modes}
            for _ in range(max(1, args.repeat)):          # interleaved, side by side
                for p in args.precision:
                    res[p] += run_workers([cmd('ours', algo, th, p)])
                for m in sb3_modes:
                    base[m] += run_workers([cmd('sb3', algo, th)], [worker_env(m)])
            ref = base[False]
            for name, runs in ([(f'rpe-train {args.buffer} {p}', res[p]) for p in args.precision]
                               + [('SB3' + (' passive' if m else ''), base[m]) for m in sb3_modes]):
                rows.append({'algo': algo, 'threads': th, 'torch_threads': runs[0]['threads'],
                             'run': name, 'steps_per_s': round(_median(runs), 2),
                             'steps_per_cpu_s': round(_median(runs, 'steps_per_cpu_s'), 2),
                             'ratio': round(_median(runs) / _median(ref), 3),
                             'cpu_ratio': round(_median(runs, 'steps_per_cpu_s')
                                                / _median(ref, 'steps_per_cpu_s'), 3),
                             'process_s': round(_median(runs, 'process_s'), 2),
                             'process_cpu_s': round(_median(runs, 'process_cpu_s'), 2),
                             # whole processes: SB3's time over ours (> 1: ours faster)
                             'process_ratio': round(_median(ref, 'process_s')
                                                    / _median(runs, 'process_s'), 3),
                             'all': [round(x['steps_per_s'], 1) for x in runs],
                             'all_process_s': [round(x['process_s'], 1) for x in runs],
                             'thread_use': runs[0].get('thread_use')})
    return rows


def _report(args, rows) -> None:
    print(f'learner loop on {args.env}, {args.measure} measured steps after {args.warmup} '
          f'random + {args.settle} learning steps; device {args.device}; {args.repeat} '
          f'interleaved repeat(s), medians; ratios against SB3 at the same thread setting'
          + (f'; {args.hog} busy-looping process(es) beside every run' if args.hog else ''))
    print('| algo | threads | run | steps/s | vs SB3 | steps per CPU-s | vs SB3 | whole process s '
          '(CPU-s) | vs SB3 | runs (steps/s) |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |')
    for r in rows:
        print(f"| {r['algo']} | {r['threads']} ({r['torch_threads']}) | {r['run']} | "
              f"{r['steps_per_s']:.1f} | {r['ratio']:.2f}x | {r['steps_per_cpu_s']:.1f} | "
              f"{r['cpu_ratio']:.2f}x | {r['process_s']:.1f} ({r['process_cpu_s']:.1f}) | "
              f"{r['process_ratio']:.2f}x | {r['all']} |")
    r0 = rows[0]
    b0 = next(r for r in rows if r['run'] == 'SB3' and r['threads'] == r0['threads']
              and r['algo'] == r0['algo'])
    result = {'bench': 'learner_speed', 'value': r0['steps_per_s'], 'unit': 'steps/s',
              'baseline': b0['steps_per_s'], 'ratio': r0['ratio'],
              'cpu_ratio': r0['cpu_ratio'], 'threads': r0['threads'],
              'torch_threads': r0['torch_threads'], 'run': r0['run'], 'env': args.env,
              'device': args.device, 'repeat': args.repeat,
              'process_ratio': r0['process_ratio'], 'cpu': _cpu(), 'hog': args.hog,
              'rows': [{k: v for k, v in r.items() if k != 'all'} for r in rows]}
    print(json.dumps(result))


if __name__ == '__main__':
    sys.exit(main())
