"""Same science through the graph: the ROS stack vs rpe-train, same seeds and config.

Runs ``rpe-train`` and ``ros2 run rpe_learner_node train`` (limiter at one update per
step) for each seed on a task that learns quickly, then compares the learning curves:
per evaluation step, the mean over seeds of each mode, and a Welch t-test on the final
score (mean of the last ``--last`` evaluations per seed). "Agree within seed noise" means
the difference of the two modes' means is small against the spread between seeds
(p-value well above 0.05 is expected; the runs are not bit-identical, see docs/graph.md).

    scripts/with-env python bench/same_science.py [--seeds 0 1 2] [--env Pendulum-v1]

The LAST line is one JSON object: value = stack final score, baseline = rpe-train's,
ratio = value / baseline (for negative-reward tasks, compare the difference), p_value.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def run(mode: str, seed: int, args, out: Path) -> list[tuple[int, float]]:
    common = ['--algo', args.algo, '--buffer', args.buffer, '--env', args.env,
              '--steps', str(args.steps), '--start-steps', str(args.start_steps),
              '--eval-every', str(args.eval_every), '--eval-episodes', str(args.eval_episodes),
              '--seed', str(seed), '--out', str(out), '--no-progress']
    if mode == 'rpe-train':
        cmd = ['rpe-train'] + common
    else:
        cmd = ['ros2', 'run', 'rpe_learner_node', 'train', '--no-record'] + common
    from rpe_core.domains import process_domain
    env = dict(os.environ, ROS_DOMAIN_ID=str(process_domain()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    with open(out / 'eval.csv', newline='') as fh:
        return [(int(r['step']), float(r['return_mean'])) for r in csv.DictReader(fh)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--env', default='Pendulum-v1')
    ap.add_argument('--algo', default='td3')
    ap.add_argument('--buffer', default='rpe')
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    ap.add_argument('--steps', type=int, default=6000)
    ap.add_argument('--start-steps', type=int, default=1000)
    ap.add_argument('--eval-every', type=int, default=1000)
    ap.add_argument('--eval-episodes', type=int, default=5)
    ap.add_argument('--last', type=int, default=3, help='evaluations in the final score')
    args = ap.parse_args(argv)
    from scipy import stats

    root = Path(tempfile.mkdtemp(prefix='same_science_'))
    curves = {'rpe-train': {}, 'stack': {}}
    for seed in args.seeds:
        for mode in curves:
            curves[mode][seed] = run(mode, seed, args, root / f'{mode}-{seed}')
            print(f'{mode:10s} seed {seed}: ' + ' '.join(f'{r:8.1f}' for _, r in
                                                         curves[mode][seed]), flush=True)
    steps = [s for s, _ in curves['rpe-train'][args.seeds[0]]]
    print(f'\n{args.algo}+{args.buffer} on {args.env}, seeds {args.seeds}: mean over seeds')
    print(f'{"step":>8s}{"rpe-train":>12s}{"stack":>12s}')
    for i, step in enumerate(steps):
        means = [np.mean([curves[m][s][i][1] for s in args.seeds]) for m in curves]
        print(f'{step:8d}{means[0]:12.1f}{means[1]:12.1f}')
    final = {m: np.array([np.mean([r for _, r in curves[m][s][-args.last:]])
                          for s in args.seeds]) for m in curves}
    t = stats.ttest_ind(final['stack'], final['rpe-train'], equal_var=False)
    for m in curves:
        print(f'final score {m:10s}: {final[m].mean():8.1f} ± {final[m].std(ddof=1):6.1f} '
              f'(std over seeds) {np.round(final[m], 1).tolist()}')
    print(f'Welch t-test stack vs rpe-train: t = {t.statistic:.2f}, p = {t.pvalue:.3f}')
    value, baseline = float(final['stack'].mean()), float(final['rpe-train'].mean())
    print(json.dumps({'bench': 'same_science', 'value': round(value, 1), 'unit': 'return',
                      'baseline': round(baseline, 1), 'ratio': round(value / baseline, 3),
                      'p_value': round(float(t.pvalue), 3), 'seeds': args.seeds,
                      'env': args.env}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
