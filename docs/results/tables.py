"""The per-step, per-seed, Welch and priority tables of docs/results/README.md, from the
study's run directories:

    scripts/with-env python docs/results/tables.py GRID_DIR [STACK_DIR]
"""
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from rpe_core.reports import find_runs, load_run, mean_ci95
from rpe_core.training.run_dir import read_csv

roots = [Path(p) for p in sys.argv[1:]]
if not roots:
    sys.exit(__doc__)
runs = [load_run(p) for p in find_runs([r for r in roots if r.exists()])]
groups = {}
for r in runs:
    groups.setdefault((r['env'], r['buffer'], r['mode']), []).append(r)

STEPS = [0, 15000, 25000, 50000, 75000, 100000]
print('| env | buffer | ' + ' | '.join(f'{s // 1000}k' for s in STEPS) + ' |')
print('| --- | --- | ' + ' | '.join('---' for _ in STEPS) + ' |')
for (env, buf, mode), rs in sorted(groups.items()):
    cells = []
    for s in STEPS:
        v = [float(r['returns'][r['steps'] == s][0]) for r in rs if (r['steps'] == s).any()]
        if not v:
            cells.append('')
            continue
        m, ci, _ = mean_ci95(v)
        cells.append(f'{m:.0f} ± {ci:.0f} ({len(v)})' if ci is not None else f'{m:.0f} (1)')
    name = buf if mode == 'in-process' else f'{buf} ({mode})'
    print(f'| {env} | {name} | ' + ' | '.join(cells) + ' |')

print()
print('Per seed, final score (mean of the evaluations at 90k, 95k, 100k) and area under the curve (mean of all evaluations):')
print('| env | buffer | seed | final | AUC |')
print('| --- | --- | --- | --- | --- |')
for (env, buf, mode), rs in sorted(groups.items()):
    for r in sorted(rs, key=lambda r: r['seed']):
        last = r['returns'][r['steps'] >= 90000]
        final = f'{last.mean():.0f}' if last.size == 3 else ''
        name = buf if mode == 'in-process' else f'{buf} ({mode})'
        print(f"| {env} | {name} | {r['seed']} | {final} | {r['returns'].mean():.0f} |")

print()
print('Welch t-tests against uniform (in-process), per env and buffer:')
for env in sorted({k[0] for k in groups}):
    b = groups.get((env, 'uniform', 'in-process'), [])
    for buf in sorted({k[1] for k in groups if k[0] == env and k[1] != 'uniform'}):
        a = groups.get((env, buf, 'in-process'), [])
        for what, f in (('final (90k-100k)', lambda r: r['returns'][r['steps'] >= 90000].mean()),
                        ('AUC (0-100k)', lambda r: r['returns'].mean())):
            va = [f(r) for r in a if (r['steps'] >= 90000).sum() == 3]
            vb = [f(r) for r in b if (r['steps'] >= 90000).sum() == 3]
            if len(va) >= 2 and len(vb) >= 2:
                t = stats.ttest_ind(va, vb, equal_var=False)
                print(f'- {env} {what}: {buf} {np.mean(va):.0f} vs uniform {np.mean(vb):.0f}, '
                      f't = {t.statistic:.2f}, p = {t.pvalue:.3f} (n = {len(va)}, {len(vb)})')

print()
print('RPE-PER diagnostics (train.csv rows, mean over seeds):')
cols = ['rpe_mean', 'td_abs_mean', 'reward_loss', 'priority_mean', 'priority_max', 'xi2', 'xi3']
print('| env | step | ' + ' | '.join(cols) + ' |')
print('| --- | --- | ' + ' | '.join('---' for _ in cols) + ' |')
for env in sorted({k[0] for k in groups}):
    rs = groups.get((env, 'rpe', 'in-process'), [])
    for step in (15000, 30000, 50000, 100000):
        vals = {c: [] for c in cols}
        for r in rs:
            for row in read_csv(Path(r['path']) / 'train.csv'):
                if int(row['step']) == step:
                    for c in cols:
                        vals[c].append(float(row[c]))
        if vals[cols[0]]:
            print(f'| {env} | {step // 1000}k | ' + ' | '.join(
                f'{np.mean(vals[c]):.4g}' for c in cols) + ' |')
