"""Same science batched: ``rpe-train --seeds`` (one process, the seeds' networks batched)
vs the same seeds run one by one (``rpe-train --seed s``), same config, short runs.

For each algo+buffer combination, seeds ``--seeds`` are trained both ways and compared:

* before learning starts (evaluations at steps < ``--start-steps``) both ways must give
  the same returns exactly: the same initial weights, warm-up actions and evaluation
  episodes (a deterministic check: any difference is a bug, not noise);
* after it, the trajectories part (a batched matmul may round differently, and the runs
  are chaotic), so the curves are compared statistically: the final score (mean of the
  last ``--last`` evaluations per seed) and the area under the curve (mean over all
  evaluations), each by a Welch t-test (batched vs alone). The tolerance comes from the
  statistics: the run passes when every Welch p-value is above ``--alpha`` / (number of
  tests), Bonferroni over all the tests of the run; the table shows the 95% confidence
  interval of the difference of means (Welch), which should hold 0, and a paired t-test
  (the same seed both ways) for information only: while the two ways of a seed are still
  close, its differences are tiny and it flags rounding-sized offsets no one cares about.

    scripts/with-env python bench/seed_batch_science.py [--combos sac+rpe td3+la3p td3+maper]
        [--seeds 0 1 2 3 4] [--env Pendulum-v1] [--steps 4000] [--jobs 2]

The LAST line is one JSON object: value = the smallest Welch p-value, baseline = the Bonferroni
threshold, ratio = value / baseline (> 1: no test tells batched from alone), passed, and
per combination the scores and p-values.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

DEFAULT_COMBOS = ('sac+rpe', 'td3+la3p', 'td3+maper')


def command(algo: str, buffer: str, seeds: list[int], args, out: Path) -> list[str]:
    seed_flag = ['--seed', str(seeds[0])] if len(seeds) == 1 else ['--seeds', *map(str, seeds)]
    return ['--algo', algo, '--buffer', buffer, '--env', args.env,
            '--steps', str(args.steps), '--start-steps', str(args.start_steps),
            '--eval-every', str(args.eval_every), '--eval-episodes', str(args.eval_episodes),
            '--checkpoint-every', '0', *seed_flag, '--threads', '1', '--out', str(out),
            '--no-progress', *(f'--set={kv}' for kv in args.set)]


def train_one(job) -> dict:
    """One job in a worker process, ``rpe-train``'s own ``main`` called in it (``--threads
    1``: no child processes): ('batched', combo) is ``rpe-train --seeds`` of all seeds,
    ('alone', combo) is ``rpe-train --seed s`` for each seed. Returns {seed: curve}."""
    mode, combo, args, root = job
    from rpe_core.cli.train import main
    from rpe_core.training.seeds import seed_dir
    algo, buffer = combo.split('+')
    out = Path(root) / combo / mode
    groups = [args.seeds] if mode == 'batched' else [[s] for s in args.seeds]
    for seeds in groups:
        where = out if mode == 'batched' else seed_dir(out, seeds[0])
        code = main(command(algo, buffer, seeds, args, where))
        if code != 0:
            raise SystemExit(f'seed_batch_science: {combo} {mode} seeds {seeds}: rpe-train '
                             f'exit {code}')
    print(f'done: {combo} {mode}', flush=True)
    return {s: read_curve(seed_dir(out, s)) for s in args.seeds}


def read_curve(run_dir: Path) -> list[tuple[int, float]]:
    with open(run_dir / 'eval.csv', newline='') as fh:
        return [(int(r['step']), float(r['return_mean'])) for r in csv.DictReader(fh)]


def train_all(combos, args, root: Path) -> dict:
    """{(combo, mode): {seed: curve}}, every combination both ways, in ``--jobs`` worker
    processes (the runs are the library's own ``rpe-train`` loops, without a process start
    per run)."""
    jobs = [(mode, combo, args, str(root)) for combo in combos for mode in ('batched', 'alone')]
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:
        return {(combo, mode): curves for (mode, combo, _, _), curves
                in zip(jobs, pool.map(train_one, jobs))}


def welch_ci(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Welch confidence interval of mean(a) - mean(b)."""
    from scipy import stats
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = np.sqrt(va + vb)
    dof = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1)) if se > 0 else 1.0
    h = float(stats.t.ppf(0.5 + level / 2, dof) * se)
    d = float(a.mean() - b.mean())
    return d - h, d + h


def compare(curves: dict, combo: str, args) -> dict:
    from scipy import stats
    bat, alone = curves[(combo, 'batched')], curves[(combo, 'alone')]
    seeds = args.seeds
    steps = [s for s, _ in alone[seeds[0]]]
    if any([s for s, _ in bat[k]] != steps or [s for s, _ in alone[k]] != steps for k in seeds):
        raise SystemExit(f'seed_batch_science: {combo}: the runs evaluated at different steps')
    before = [i for i, s in enumerate(steps) if s < args.start_steps]
    identical = all(bat[k][i][1] == alone[k][i][1] for k in seeds for i in before)
    out = {'identical_before_learning': identical, 'evaluations_before_learning': len(before)}
    for metric, pick in (('final', lambda c: np.mean([r for _, r in c[-args.last:]])),
                         ('auc', lambda c: np.mean([r for _, r in c]))):
        a = np.array([pick(bat[k]) for k in seeds])
        b = np.array([pick(alone[k]) for k in seeds])
        out[metric] = {'batched': [round(float(x), 2) for x in a],
                       'alone': [round(float(x), 2) for x in b],
                       'welch_p': float(stats.ttest_ind(a, b, equal_var=False).pvalue),
                       'paired_p': float(stats.ttest_rel(a, b).pvalue),
                       'ci95_diff': [round(x, 2) for x in welch_ci(a, b)]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--combos', nargs='+', default=list(DEFAULT_COMBOS), metavar='ALGO+BUFFER')
    ap.add_argument('--env', default='Pendulum-v1')
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2, 3, 4])
    ap.add_argument('--steps', type=int, default=4000)
    ap.add_argument('--start-steps', type=int, default=1000)
    ap.add_argument('--eval-every', type=int, default=500)
    ap.add_argument('--eval-episodes', type=int, default=5)
    ap.add_argument('--last', type=int, default=3, help='evaluations in the final score')
    ap.add_argument('--alpha', type=float, default=0.05, help='family-wise error rate')
    ap.add_argument('--jobs', type=int, default=2, help='rpe-train processes at a time')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help="a config key for every run, as rpe-train's --set")
    args = ap.parse_args(argv)
    if len(args.seeds) < 3:
        ap.error('--seeds: at least 3 (the t-tests need a spread)')

    root = Path(tempfile.mkdtemp(prefix='seed_batch_science_'))
    curves = train_all(args.combos, args, root)
    results = {c: compare(curves, c, args) for c in args.combos}
    n_tests = 2 * len(args.combos)             # final and auc, Welch, per combination
    threshold = args.alpha / n_tests
    print(f'\n{args.env}, {args.steps} steps ({args.start_steps} random), seeds {args.seeds}: '
          f'rpe-train --seeds (batched) vs each seed alone; Bonferroni threshold '
          f'{args.alpha}/{n_tests} = {threshold:.4f}')
    print('| combination | metric | batched mean ± sd | alone mean ± sd | 95% CI of difference '
          '| Welch p | paired p | equal before learning |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    ps = []
    for c, r in results.items():
        for metric in ('final', 'auc'):
            m = r[metric]
            a, b = np.array(m['batched']), np.array(m['alone'])
            ps.append(m['welch_p'])
            print(f'| {c} | {metric} | {a.mean():.1f} ± {a.std(ddof=1):.1f} | '
                  f'{b.mean():.1f} ± {b.std(ddof=1):.1f} | [{m["ci95_diff"][0]:.1f}, '
                  f'{m["ci95_diff"][1]:.1f}] | {m["welch_p"]:.3f} | {m["paired_p"]:.3f} | '
                  f'{r["identical_before_learning"]} ({r["evaluations_before_learning"]} evals) |')
    identical = all(r['identical_before_learning'] for r in results.values())
    p_min = float(np.nanmin(ps))
    passed = bool(identical and p_min > threshold)
    print(f'smallest Welch p = {p_min:.3f} against {threshold:.4f}; evaluations before learning '
          f'identical: {identical}; {"PASS" if passed else "FAIL"}')
    print(json.dumps({'bench': 'seed_batch_science', 'value': round(p_min, 4), 'unit': 'p',
                      'baseline': round(threshold, 4), 'ratio': round(p_min / threshold, 2),
                      'passed': passed, 'env': args.env, 'steps': args.steps,
                      'seeds': args.seeds,
                      'combos': {c: {'identical_before_learning': r['identical_before_learning'],
                                     **{m: {k: (round(v, 4) if isinstance(v, float) else v)
                                            for k, v in r[m].items()}
                                        for m in ('final', 'auc')}}
                                 for c, r in results.items()}}))
    return 0 if passed else 1


if __name__ == '__main__':
    sys.exit(main())
