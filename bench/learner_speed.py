"""Learner-loop speed: environment steps/s of rpe-train vs Stable-Baselines3, side by side.

Both loops: HalfCheetah-v5, one gradient update per env step (SB3: train_freq=1,
gradient_steps=1), batch 256, actor and critic 256x256, Adam 3e-4, the same number of
random warm-up steps (ours ``start_steps`` == SB3 ``learning_starts``), the same torch
thread count. The clock runs over ``--measure`` steps after ``--warmup`` + ``--settle``
steps (the settle steps already learn, so allocators/caches are warm). Ours: TD3 with the
RPE-PER buffer (EMCN critic: it also predicts reward and next state, i.e. more work than
SB3's plain critic) and, with ``--sac``, SAC + RPE-PER vs SB3 SAC.

Prints a table; the LAST line is one JSON object:
  {"bench": "learner_speed", "value": ours_td3_steps_per_s, "unit": "steps/s",
   "baseline": sb3_td3_steps_per_s, "ratio": value / baseline, ...}

    PYTHONPATH=src/rpe_core python bench/learner_speed.py [--sac] [--device cpu]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'src' / 'rpe_core'))


def ours(algo: str, buffer: str, env_id: str, warmup: int, settle: int, measure: int,
         device: str, threads: int, seed: int) -> dict:
    from rpe_core.config import AgentConfig, TrainConfig
    from rpe_core.trainer import Trainer

    total = warmup + settle + measure
    cfg = TrainConfig(algo=algo, buffer=buffer, env=env_id, steps=total + 1, seed=seed,
                      start_steps=warmup, eval_every=10 * total, eval_episodes=1,
                      buffer_size=max(total, 10_000), checkpoint_every=0,
                      agent=AgentConfig(batch_size=256, device=device))
    out = Path(tempfile.mkdtemp(prefix='rpe_bench_'))
    try:
        tr = Trainer(cfg, out / 'run', progress=False, threads=threads)
        try:
            tr.train(interrupt_at=warmup + settle)
            u0 = tr.agent.updates
            t0 = time.perf_counter()
            tr.train(interrupt_at=total)
            dt = time.perf_counter() - t0
            updates = tr.agent.updates - u0
        finally:
            tr.close()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return {'steps_per_s': measure / dt, 'updates_per_s': updates / dt, 'seconds': dt}


def sb3(algo: str, env_id: str, warmup: int, settle: int, measure: int, device: str,
        threads: int, seed: int) -> dict:
    import gymnasium as gym
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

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
            if self.num_timesteps == warmup + settle:
                self.t0 = time.perf_counter()
            elif self.num_timesteps == total:
                self.t1 = time.perf_counter()
            return True

    clock = Clock()
    model.learn(total_timesteps=total, callback=clock, progress_bar=False)
    env.close()
    dt = clock.t1 - clock.t0
    return {'steps_per_s': measure / dt, 'updates_per_s': measure / dt, 'seconds': dt}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--env', default='HalfCheetah-v5')
    ap.add_argument('--warmup', type=int, default=1000, help='random steps (both)')
    ap.add_argument('--settle', type=int, default=500, help='learning steps before the clock')
    ap.add_argument('--measure', type=int, default=3000)
    ap.add_argument('--device', default='cpu')
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--sac', action='store_true', help='also SAC + RPE-PER vs SB3 SAC')
    ap.add_argument('--buffer', default='rpe')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--repeat', type=int, default=1, help='alternate ours/SB3 this many times '
                    'and report the medians (use on a noisy, shared machine)')
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    kw = dict(env_id=args.env, warmup=args.warmup, settle=args.settle, measure=args.measure,
              device=args.device, threads=args.threads, seed=args.seed)
    rows = []
    algos = ['td3'] + (['sac'] if args.sac else [])
    for algo in algos:
        os_, bs_ = [], []
        for _ in range(max(1, args.repeat)):
            os_.append(ours(algo, args.buffer, **kw))
            bs_.append(sb3(algo, **kw))
        o = {'steps_per_s': float(np.median([x['steps_per_s'] for x in os_])),
             'all': [round(x['steps_per_s'], 1) for x in os_]}
        b = {'steps_per_s': float(np.median([x['steps_per_s'] for x in bs_])),
             'all': [round(x['steps_per_s'], 1) for x in bs_]}
        rows.append((algo, o, b))
    print(f'learner loop on {args.env}, {args.measure} measured steps after {args.warmup} '
          f'random + {args.settle} learning steps; device {args.device}, torch threads '
          f'{args.threads}, torch {torch.__version__}')
    print(f"| algo | ours ({args.buffer}) steps/s | SB3 steps/s | ratio | runs (ours / SB3) |")
    print('| --- | --- | --- | --- | --- |')
    for algo, o, b in rows:
        print(f"| {algo} | {o['steps_per_s']:.1f} | {b['steps_per_s']:.1f} | "
              f"{o['steps_per_s'] / b['steps_per_s']:.2f}x | {o['all']} / {b['all']} |")
    algo, o, b = rows[0]
    result = {'bench': 'learner_speed', 'value': round(o['steps_per_s'], 2), 'unit': 'steps/s',
              'baseline': round(b['steps_per_s'], 2),
              'ratio': round(o['steps_per_s'] / b['steps_per_s'], 3),
              'env': args.env, 'device': args.device, 'threads': args.threads,
              'buffer': args.buffer, 'repeat': args.repeat}
    for algo, o, b in rows[1:]:
        result[f'{algo}_value'] = round(o['steps_per_s'], 2)
        result[f'{algo}_baseline'] = round(b['steps_per_s'], 2)
        result[f'{algo}_ratio'] = round(o['steps_per_s'] / b['steps_per_s'], 3)
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
