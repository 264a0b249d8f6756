"""``rpe-report RUN_DIR... [--out DIR]``: the paper's table and learning curves from run dirs.

Metric (paper, section Experiments): per run (seed) the mean of the last 10 evaluations'
``return_mean``; per (env, algo, buffer) group the mean across seeds and the half-width of
the 95% confidence interval of that mean, ``t_{0.975, n-1} * s / sqrt(n)`` with ``s`` the
sample std (ddof=1) — Student's t, computed here without scipy. With one seed the CI is
n/a. Learning curves: each seed's evaluation curve smoothed with a trailing sliding
window of 10 evaluations, then mean ± std (ddof=0) across seeds at the steps all seeds
share. PNGs need matplotlib (Agg backend); without it they are skipped with a message.

A RUN_DIR argument is either a run directory (holding config.yaml and eval.csv) or any
directory above run directories (searched recursively).
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import OrderedDict
from pathlib import Path

import numpy as np

from .run_dir import RunDir, read_config, read_csv

LAST_N = 10
WINDOW = 10


# --- Student's t without scipy ----------------------------------------------------------

def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (Lentz's method)."""
    tiny, eps = 1e-300, 1e-15
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 500):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        de = d * c
        h *= de
        if abs(de - 1.0) < eps:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    lbt = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
           + a * math.log(x) + b * math.log(1.0 - x))
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(lbt) * _betacf(a, b, x) / a
    return 1.0 - math.exp(lbt) * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    x = df / (df + t * t)
    tail = 0.5 * _betainc(df / 2.0, 0.5, x)
    return 1.0 - tail if t >= 0 else tail


def t_ppf(q: float, df: float) -> float:
    """Quantile of Student's t (bisection on the CDF; |error| < 1e-10)."""
    if not 0.0 < q < 1.0:
        raise ValueError('q must be in (0, 1)')
    if q < 0.5:
        return -t_ppf(1.0 - q, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < q:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < q:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


def mean_ci95(values) -> tuple[float, float | None, float]:
    """(mean, 95% CI half-width or None when n < 2, sample std ddof=1 or nan)."""
    v = np.asarray(values, dtype=np.float64)
    n = v.size
    if n == 0:
        return float('nan'), None, float('nan')
    mean = float(v.mean())
    if n < 2:
        return mean, None, float('nan')
    s = float(v.std(ddof=1))
    return mean, t_ppf(0.975, n - 1) * s / math.sqrt(n), s


# --- loading runs -----------------------------------------------------------------------

def find_runs(paths) -> list[Path]:
    runs, seen = [], set()
    for p in paths:
        p = Path(p)
        if (p / RunDir.CONFIG).is_file():
            cands = [p]
        elif p.is_dir():
            cands = sorted(c.parent for c in p.rglob(RunDir.CONFIG))
        else:
            raise FileNotFoundError(f'{p}: not a run directory')
        for c in cands:
            if 'checkpoints' in c.parts:
                continue
            r = c.resolve()
            if r not in seen and (c / RunDir.EVAL).is_file():
                seen.add(r)
                runs.append(c)
    return runs


def load_run(path: Path) -> dict:
    cfg = read_config(path)
    rows = [r for r in read_csv(path / RunDir.EVAL) if math.isfinite(r.get('return_mean', math.nan))]
    rows.sort(key=lambda r: r['step'])
    steps = np.array([r['step'] for r in rows], dtype=np.float64)
    returns = np.array([r['return_mean'] for r in rows], dtype=np.float64)
    return {'path': path, 'env': str(cfg.get('env')), 'algo': str(cfg.get('algo')),
            'buffer': str(cfg.get('buffer')), 'seed': cfg.get('seed'), 'steps': steps,
            'returns': returns}


def run_score(run: dict, last_n: int = LAST_N) -> float:
    r = run['returns']
    return float(np.mean(r[-last_n:])) if r.size else float('nan')


def group_runs(runs: list[dict]) -> 'OrderedDict[tuple, list[dict]]':
    groups: OrderedDict = OrderedDict()
    for run in sorted(runs, key=lambda r: (r['env'], r['algo'], r['buffer'], str(r['seed']))):
        groups.setdefault((run['env'], run['algo'], run['buffer']), []).append(run)
    return groups


def summarise(groups, last_n: int = LAST_N) -> list[dict]:
    out = []
    for (env, algo, buf), runs in groups.items():
        seeds = [r['seed'] for r in runs]
        dup = sorted({str(x) for x in seeds if seeds.count(x) > 1})
        if dup:
            print(f'rpe-report: warning: {env} {algo}/{buf} has several runs with seed(s) '
                  f'{", ".join(dup)}; each counts as one sample', file=sys.stderr)
        scores = [run_score(r, last_n) for r in runs if r['returns'].size]
        mean, ci, std = mean_ci95(scores)
        out.append({'env': env, 'algo': algo, 'buffer': buf, 'n_seeds': len(scores),
                    'mean': mean, 'ci95': ci, 'std': std,
                    'seeds': [r['seed'] for r in runs if r['returns'].size],
                    'scores': scores,
                    'last_step': int(max((r['steps'][-1] for r in runs if r['steps'].size),
                                         default=0)),
                    'evals': min((int(r['returns'].size) for r in runs), default=0)})
    return out


# --- output -----------------------------------------------------------------------------

def _cell(row) -> str:
    if not math.isfinite(row['mean']):
        return 'n/a'
    if row['ci95'] is None:
        return f"{row['mean']:.1f} ± n/a"
    return f"{row['mean']:.1f} ± {row['ci95']:.1f}"


def markdown(summary: list[dict], last_n: int = LAST_N) -> str:
    lines = [f'# rpe-report', '',
             f'Mean of the last {last_n} evaluations per seed; mean ± 95% CI across seeds '
             f'(Student t). One seed: CI n/a.', '']
    for algo in sorted({r['algo'] for r in summary}):
        rows = [r for r in summary if r['algo'] == algo]
        bufs = list(OrderedDict.fromkeys(r['buffer'] for r in rows))
        envs = list(OrderedDict.fromkeys(r['env'] for r in rows))
        lines += [f'## {algo.upper()}', '',
                  '| env | ' + ' | '.join(bufs) + ' |',
                  '| --- | ' + ' | '.join('---' for _ in bufs) + ' |']
        for env in envs:
            cells = []
            for b in bufs:
                m = [r for r in rows if r['env'] == env and r['buffer'] == b]
                cells.append(f"{_cell(m[0])} (n={m[0]['n_seeds']})" if m else '')
            lines.append(f'| {env} | ' + ' | '.join(cells) + ' |')
        lines.append('')
    lines += ['## All groups', '',
              '| env | algo | buffer | seeds | mean | 95% CI | std | last step | evals |',
              '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in summary:
        ci = 'n/a' if r['ci95'] is None else f"{r['ci95']:.2f}"
        std = 'n/a' if not math.isfinite(r['std']) else f"{r['std']:.2f}"
        lines.append(f"| {r['env']} | {r['algo']} | {r['buffer']} | {r['n_seeds']} | "
                     f"{r['mean']:.2f} | {ci} | {std} | {r['last_step']} | {r['evals']} |")
    return '\n'.join(lines) + '\n'


def write_csv(summary: list[dict], path: Path) -> None:
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['env', 'algo', 'buffer', 'n_seeds', 'mean', 'ci95', 'std', 'last_step',
                    'evals', 'seeds', 'scores'])
        for r in summary:
            w.writerow([r['env'], r['algo'], r['buffer'], r['n_seeds'], repr(r['mean']),
                        '' if r['ci95'] is None else repr(r['ci95']),
                        '' if not math.isfinite(r['std']) else repr(r['std']),
                        r['last_step'], r['evals'], ' '.join(str(s) for s in r['seeds']),
                        ' '.join(repr(float(s)) for s in r['scores'])])


def smooth(values: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Trailing sliding-window mean (the first points average what is available)."""
    v = np.asarray(values, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(v)])
    idx = np.arange(1, v.size + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def curve(runs: list[dict], window: int = WINDOW):
    """(steps, mean, std) of the smoothed curves at the steps all seeds share."""
    common = None
    for r in runs:
        s = set(r['steps'].tolist())
        common = s if common is None else common & s
    steps = np.array(sorted(common or ()), dtype=np.float64)
    if steps.size == 0:
        return steps, steps, steps
    curves = []
    for r in runs:
        sm = smooth(r['returns'], window)
        lookup = dict(zip(r['steps'].tolist(), sm.tolist()))
        curves.append([lookup[s] for s in steps.tolist()])
    arr = np.asarray(curves)
    return steps, arr.mean(axis=0), arr.std(axis=0)


def plot_curves(groups, out_dir: Path, window: int = WINDOW) -> list[Path]:
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:
        print('rpe-report: matplotlib is not installed; skipping learning-curve PNGs '
              '(pip install matplotlib)', file=sys.stderr)
        return []
    written = []
    for env in sorted({k[0] for k in groups}):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for (e, algo, buf), runs in groups.items():
            if e != env:
                continue
            steps, mean, std = curve(runs, window)
            if steps.size == 0:
                print(f'rpe-report: {env} {algo}/{buf}: its seeds share no evaluation step; '
                      f'no curve drawn', file=sys.stderr)
                continue
            line, = ax.plot(steps, mean, label=f'{algo.upper()} {buf} (n={len(runs)})')
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=line.get_color())
        ax.set_title(env)
        ax.set_xlabel('environment steps')
        ax.set_ylabel(f'evaluation return (window {window})')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / f"curves_{env.replace('/', '_')}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written


def report(paths, out_dir=None, last_n: int = LAST_N, plots: bool = True) -> dict:
    runs = [load_run(p) for p in find_runs(paths)]
    if not runs:
        raise FileNotFoundError('no run directories (config.yaml + eval.csv) found')
    groups = group_runs(runs)
    summary = summarise(groups, last_n)
    md = markdown(summary, last_n)
    out = {'summary': summary, 'markdown': md, 'pngs': []}
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / 'report.md').write_text(md)
        write_csv(summary, out_dir / 'report.csv')
        if plots:
            out['pngs'] = plot_curves(groups, out_dir)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='rpe-report', description=__doc__.split('\n')[0])
    ap.add_argument('runs', nargs='+', help='run directories or directories above them')
    ap.add_argument('--out', default='.', help='where report.md, report.csv, PNGs go')
    ap.add_argument('--last', type=int, default=LAST_N,
                    help='evaluations averaged per seed (paper: 10)')
    ap.add_argument('--no-plots', action='store_true')
    args = ap.parse_args(argv)
    try:
        res = report(args.runs, args.out, args.last, plots=not args.no_plots)
    except FileNotFoundError as exc:
        print(f'rpe-report: {exc}', file=sys.stderr)
        return 2
    print(res['markdown'])
    print(f"wrote {Path(args.out) / 'report.md'}, {Path(args.out) / 'report.csv'}"
          + ''.join(f', {p}' for p in res['pngs']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
