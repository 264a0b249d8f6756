"""``rpe-report RUN_DIR... [--out DIR]``: the paper's table and learning curves from run dirs.

Metric (paper, section Experiments): per run (seed) the mean of the last ``--last`` (10)
evaluations' ``return_mean`` (a 200k run evaluated every 10k from step 0: the evaluations
at 110k-200k; the tables name the steps). Per (env, algo, buffer) group: the mean across
seeds with the half-width of its 95% confidence interval, ``t_{0.975, n-1} * s / sqrt(n)``
(``s`` the sample std, ddof=1; one seed: n/a), and the interquartile mean (IQM) with its
95% stratified-bootstrap interval (rliable's method, ``rpe_core.statistics``: runs
resampled with replacement within the group, seeded, ``--bootstrap-reps`` resamples).
Against the ``--baseline`` buffer (default uniform, in-process, same env and algorithm):
Welch's two-sided p, the difference of means with its Welch 95% CI, Hedges' g, and the
probability of improvement P(buffer > baseline) (ties half; the Mann-Whitney U over n m)
with its bootstrap 95% CI. ``--at-step S`` first cuts every run at step S, to compare runs
of different lengths at one step count. ``--family ENV/ALGO/X:Y[@STEP] ...`` names a
pre-registered family of comparisons (any two in-process buffers, each optionally at its
own cut): Welch's test of each, and Holm-Bonferroni adjusted p-values over the ones that
could be run (family.csv).

Learning curves: each seed's evaluation returns, smoothed, then mean ± std (ddof=0) across
seeds at the steps all seeds share; the raw seed means are drawn as points, and every
seed's raw evaluations as a thin line under them. The
smoothing is a moving mean over a CENTRED window that shrinks near both ends so that it
never reaches past the data: point i averages the evaluations i-k..i+k' with k, k' at most
(w-1)//2 and w//2 and at most the distance to the nearer end, so the first and the last
points are the raw values (a short run ends at its real last evaluation). The window
``w`` is the paper's 10 evaluations for a curve of 100 or more evaluations (a 1M-step run
evaluated every 10k) and shrinks with shorter curves, ``w = min(10, n_evals // 10)``,
(``--window N`` fixes it); the legend states it. PNGs need matplotlib (Agg backend);
without it they are skipped with a message.

Runs made by the ROS stack (``ros2 run rpe_learner_node train``: their config.yaml says
``meta.mode: ros2-stack``) form their own groups, labelled ``<buffer> (stack)``, so a stack column
sits next to the in-process one instead of mixing with it. Each group is compared, by
Welch's t-test on the per-seed scores (scipy, unequal variances), with the in-process
``--baseline`` buffer (default uniform) of its env and algorithm, and a stack group also
with the in-process group of its own buffer (the same-science check): the p-values are in
the "All groups" table and in report.csv (empty when a side has fewer than 2 seeds).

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
from typing import NamedTuple

import numpy as np

from ..training.run_dir import RunDir, is_stack_run, read_config, read_csv
from ..statistics import (BOOTSTRAP_REPS, holm, iqm_ci95, mean_ci95, poi_ci95,  # noqa: F401
                         t_ppf, welch, welch_p)

LAST_N = 10
WINDOW = 10
BASELINE = 'uniform'
IN_PROCESS, STACK = 'in-process', 'stack'
SEED_TRACE = 'seed trace'       # the gid of a seed's line in a curve plot
FAMILY_ALPHA = 0.05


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
            # checkpoints hold copies of config.yaml; dot-directories hold set-aside runs
            if 'checkpoints' in c.parts or any(q.startswith('.') and q not in ('.', '..')
                                               for q in c.relative_to(p).parts):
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
            'returns': returns, 'mode': STACK if is_stack_run(cfg) else IN_PROCESS}


def label(buffer: str, mode: str) -> str:
    """A group's column name: the buffer, marked when the runs came from the ROS stack."""
    return buffer if mode == IN_PROCESS else f'{buffer} ({mode})'


def run_score(run: dict, last_n: int = LAST_N) -> float:
    r = run['returns']
    return float(np.mean(r[-last_n:])) if r.size else float('nan')


def group_runs(runs: list[dict]) -> 'OrderedDict[tuple, list[dict]]':
    groups: OrderedDict = OrderedDict()
    for run in sorted(runs, key=lambda r: (r['env'], r['algo'], r['buffer'], r['mode'],
                                           str(r['seed']))):
        groups.setdefault((run['env'], run['algo'], run['buffer'], run['mode']),
                          []).append(run)
    return groups


def metric_steps(run: dict, last_n: int = LAST_N) -> tuple[int, int] | None:
    """(first, last) step of the evaluations a run's score averages."""
    s = run['steps'][-last_n:]
    return (int(s[0]), int(s[-1])) if s.size else None


def summarise(groups, last_n: int = LAST_N, baseline: str = BASELINE,
              reps: int = BOOTSTRAP_REPS) -> list[dict]:
    out = []
    for (env, algo, buf, mode), runs in groups.items():
        name = f'{env} {algo}/{label(buf, mode)}'
        seeds = [r['seed'] for r in runs]
        dup = sorted({str(x) for x in seeds if seeds.count(x) > 1})
        if dup:
            print(f'rpe-report: warning: {name} has several runs '
                  f'with seed(s) {", ".join(dup)}; each counts as one sample',
                  file=sys.stderr)
        scored = [r for r in runs if r['returns'].size]
        windows = sorted({metric_steps(r, last_n) for r in scored})
        if len(windows) > 1:
            print(f'rpe-report: warning: {name}: its runs\' last {last_n} evaluations span '
                  f'different steps ({", ".join(f"{a}-{b}" for a, b in windows)})',
                  file=sys.stderr)
        scores = [run_score(r, last_n) for r in scored]
        mean, ci, std = mean_ci95(scores)
        iqm, iqm_lo, iqm_hi = iqm_ci95(scores, reps) if scores else (math.nan, None, None)
        out.append({'env': env, 'algo': algo, 'buffer': buf, 'mode': mode,
                    'label': label(buf, mode), 'n_seeds': len(scores),
                    'mean': mean, 'ci95': ci, 'std': std,
                    'iqm': iqm, 'iqm_lo': iqm_lo, 'iqm_hi': iqm_hi,
                    'seeds': [r['seed'] for r in scored],
                    'scores': scores,
                    'metric_from': min((w[0] for w in windows), default=None),
                    'metric_to': max((w[1] for w in windows), default=None),
                    'last_step': int(max((r['steps'][-1] for r in runs if r['steps'].size),
                                         default=0)),
                    'evals': min((int(r['returns'].size) for r in runs), default=0)})
    scores_of = {(r['env'], r['algo'], r['buffer'], r['mode']): r['scores'] for r in out}
    for r in out:
        base = scores_of.get((r['env'], r['algo'], baseline, IN_PROCESS))
        own = (r['buffer'], r['mode']) == (baseline, IN_PROCESS)
        test = welch(r['scores'], base) if base is not None and not own else None
        r['p_vs_baseline'] = test.p if test else None
        for key in ('diff', 'diff_lo', 'diff_hi', 'hedges_g'):
            r[key] = getattr(test, key) if test else None
        poi = poi_ci95(r['scores'], base, reps) if test and r['scores'] and base \
            else (None, None, None)
        r['poi'], r['poi_lo'], r['poi_hi'] = poi
        same = scores_of.get((r['env'], r['algo'], r['buffer'], IN_PROCESS))
        r['p_vs_in_process'] = None if same is None or r['mode'] == IN_PROCESS \
            else welch_p(r['scores'], same)
    return out


class Comparison(NamedTuple):
    """One test of a pre-registered family: in-process ``buffer`` against ``versus`` on
    (env, algo), each run cut at ``at_step`` (None: the report's own cut)."""
    env: str
    algo: str
    buffer: str
    versus: str
    at_step: int | None = None

    @property
    def name(self) -> str:
        at = f' at {self.at_step}' if self.at_step is not None else ''
        return f'{self.env} {self.algo}: {self.buffer} vs {self.versus}{at}'


def parse_comparison(text: str) -> Comparison:
    """``ENV/ALGO/BUFFER:VERSUS[@STEP]``, e.g. ``Hopper-v4/td3/rpe:uniform`` or
    ``HalfCheetah-v4/td3/rpe:uniform@300000`` (an env id may itself hold '/')."""
    spec, at, step = text.partition('@')
    parts = spec.rsplit('/', 2)
    pair = parts[-1].split(':')
    if len(parts) != 3 or len(pair) != 2 or not all(parts[:2] + pair) \
            or (at and not step.isdigit()):
        raise ValueError(f'{text!r}: a comparison is ENV/ALGO/BUFFER:BUFFER[@STEP], '
                         f'e.g. HalfCheetah-v4/td3/rpe:uniform')
    return Comparison(parts[0], parts[1], pair[0], pair[1], int(step) if at else None)


def family_tests(groups, family: list[Comparison], last_n: int = LAST_N,
                 at_step: int | None = None, alpha: float = FAMILY_ALPHA) -> list[dict]:
    """Welch's test of each comparison of ``family`` on the uncut ``groups``, with Holm's
    adjusted p over the comparisons that could be run (both sides with >= 2 seeds). A
    comparison with its own ``at_step`` counts only the runs evaluated at that step (a
    run not yet extended to it is left out, not scored at its shorter end)."""
    rows = []
    for c in family:
        cut = c.at_step if c.at_step is not None else at_step
        sides = []
        for buf in (c.buffer, c.versus):
            runs = groups.get((c.env, c.algo, buf, IN_PROCESS), [])
            if c.at_step is not None:       # its own cut: only runs that reached it
                runs = [r for r in runs if np.any(r['steps'] == c.at_step)]
            runs = [r for r in (runs if cut is None else [cut_at(r, cut) for r in runs])
                    if r['returns'].size]
            sides.append(([run_score(r, last_n) for r in runs],
                          {metric_steps(r, last_n) for r in runs}))
        (x, steps_x), (y, steps_y) = sides
        rows.append({'comparison': c, 'n': len(x), 'n_versus': len(y),
                     'steps': sorted(steps_x | steps_y), **welch(x, y)._asdict()})
    done = [r for r in rows if r['p'] is not None]
    adjusted = dict(zip(map(id, done), holm([r['p'] for r in done])))
    for r in rows:
        r['p_holm'] = adjusted.get(id(r))
        r['rejected'] = None if r['p_holm'] is None else r['p_holm'] <= alpha
    return rows


# --- output -----------------------------------------------------------------------------

def _cell(row) -> str:
    if not math.isfinite(row['mean']):
        return 'n/a'
    if row['ci95'] is None:
        return f"{row['mean']:.1f} ± n/a"
    return f"{row['mean']:.1f} ± {row['ci95']:.1f}"


def _p(value) -> str:
    return 'n/a' if value is None else f'{value:.3f}'


def _num(value, fmt: str = '.1f') -> str:
    return 'n/a' if value is None or not math.isfinite(value) else format(value, fmt)


def _interval(point, lo, hi, fmt: str = '.1f') -> str:
    """'point [lo, hi]', or the point alone with 'n/a' for a missing interval."""
    if lo is None or hi is None:
        return f'{_num(point, fmt)} [n/a]'
    return f'{_num(point, fmt)} [{_num(lo, fmt)}, {_num(hi, fmt)}]'


def _steps(r) -> str:
    return 'n/a' if r['metric_from'] is None else f"{r['metric_from']}-{r['metric_to']}"


def markdown(summary: list[dict], last_n: int = LAST_N, at_step: int | None = None,
             baseline: str = BASELINE, reps: int = BOOTSTRAP_REPS) -> str:
    cut = f' at or before step {at_step}' if at_step is not None else ''
    lines = ['# rpe-report', '',
             f'Score of a run: the mean of its last {last_n} evaluations{cut} (the paper\'s '
             f'metric; "steps" names the evaluations it averages). Per group: mean ± 95% CI '
             f'across seeds (Student t; one seed: n/a) and the interquartile mean (IQM) '
             f'with its 95% stratified-bootstrap CI (rliable: runs resampled with '
             f'replacement within each group, {reps} resamples, seeded). Against '
             f'{baseline} (in-process, same env and algorithm): the difference of means '
             f'with its Welch 95% CI, Welch\'s two-sided p (not corrected for multiple '
             f'tests; a --family is, in its own table), Hedges\' g, and the '
             f'probability of improvement P(buffer > {baseline}), that a run of the '
             f'buffer scores above a run of {baseline}, ties half, with its 95% bootstrap CI '
             f'(each side\'s runs resampled independently). A stack group is also '
             f'Welch-tested against the in-process group of its buffer.', '']
    for algo in sorted({r['algo'] for r in summary}):
        rows = [r for r in summary if r['algo'] == algo]
        bufs = list(OrderedDict.fromkeys(r['label'] for r in rows))
        envs = list(OrderedDict.fromkeys(r['env'] for r in rows))
        lines += [f'## {algo.upper()}', '',
                  '| env | ' + ' | '.join(bufs) + ' |',
                  '| --- | ' + ' | '.join('---' for _ in bufs) + ' |']
        for env in envs:
            cells = []
            for b in bufs:
                m = [r for r in rows if r['env'] == env and r['label'] == b]
                cells.append(f"{_cell(m[0])} (n={m[0]['n_seeds']})" if m else '')
            lines.append(f'| {env} | ' + ' | '.join(cells) + ' |')
        lines.append('')
    compared = [r for r in summary if r['diff'] is not None or r['poi'] is not None]
    if compared:
        n_base = {(r['env'], r['algo']): r['n_seeds'] for r in summary
                  if (r['buffer'], r['mode']) == (baseline, IN_PROCESS)}
        lines += [f'## Against {baseline}', '',
                  f'| env | algo | buffer | seeds | {baseline} seeds | difference of means '
                  f'[Welch 95% CI] | Welch p | Hedges\' g | P(buffer > {baseline}) '
                  f'[bootstrap 95% CI] |',
                  '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
        for r in compared:
            lines.append(f"| {r['env']} | {r['algo']} | {r['label']} | {r['n_seeds']} | "
                         f"{n_base[(r['env'], r['algo'])]} | "
                         f"{_interval(r['diff'], r['diff_lo'], r['diff_hi'])} | "
                         f"{_p(r['p_vs_baseline'])} | {_num(r['hedges_g'], '.2f')} | "
                         f"{_interval(r['poi'], r['poi_lo'], r['poi_hi'], '.2f')} |")
        lines.append('')
    lines += ['## All groups', '',
              '| env | algo | buffer | seeds | steps | mean | 95% CI | std | '
              'IQM [bootstrap 95% CI] | last step | evals | '
              f'p vs {baseline} | p vs in-process |',
              '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in summary:
        ci = 'n/a' if r['ci95'] is None else f"{r['ci95']:.2f}"
        std = 'n/a' if not math.isfinite(r['std']) else f"{r['std']:.2f}"
        lines.append(f"| {r['env']} | {r['algo']} | {r['label']} | {r['n_seeds']} | "
                     f"{_steps(r)} | {r['mean']:.2f} | {ci} | {std} | "
                     f"{_interval(r['iqm'], r['iqm_lo'], r['iqm_hi'])} | "
                     f"{r['last_step']} | {r['evals']} | "
                     f"{_p(r['p_vs_baseline'])} | {_p(r['p_vs_in_process'])} |")
    return '\n'.join(lines) + '\n'


def family_markdown(rows: list[dict], alpha: float = FAMILY_ALPHA) -> str:
    m = sum(r['p'] is not None for r in rows)
    lines = [f'## Holm-Bonferroni family (family-wise alpha = {alpha})', '',
             f'{m} of {len(rows)} comparisons could be run and form the family (a missing '
             f'group or a side with fewer than 2 seeds: not run, not counted). Welch\'s '
             f'two-sided test of the per-run scores; Holm\'s adjusted p; rejected: adjusted '
             f'p <= {alpha}.', '',
             '| comparison | steps | seeds | difference of means [Welch 95% CI] | '
             'Hedges\' g | Welch p | Holm p | rejected |',
             '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in rows:
        steps = ', '.join(f'{a}-{b}' for a, b in r['steps']) or 'n/a'
        verdict = 'not run' if r['rejected'] is None else 'yes' if r['rejected'] else 'no'
        lines.append(f"| {r['comparison'].name} | {steps} | {r['n']} / {r['n_versus']} | "
                     f"{_interval(r['diff'], r['diff_lo'], r['diff_hi'])} | "
                     f"{_num(r['hedges_g'], '.2f')} | {_p(r['p'])} | {_p(r['p_holm'])} | "
                     f"{verdict} |")
    return '\n'.join(lines) + '\n'


FAMILY_COLUMNS = ('comparison', 'env', 'algo', 'buffer', 'versus', 'at_step', 'n', 'n_versus',
                  'diff', 'diff_lo', 'diff_hi', 'hedges_g', 'p', 'p_holm', 'rejected')


def write_family_csv(rows: list[dict], path: Path) -> None:
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(FAMILY_COLUMNS)
        for r in rows:
            row = dict(r, **r['comparison']._asdict(), comparison=r['comparison'].name)
            w.writerow([_csv_value(row[c]) for c in FAMILY_COLUMNS])


CSV_COLUMNS = ('env', 'algo', 'buffer', 'n_seeds', 'mean', 'ci95', 'std', 'last_step',
               'evals', 'seeds', 'scores', 'mode', 'p_vs_baseline', 'p_vs_in_process',
               'metric_from', 'metric_to', 'iqm', 'iqm_lo', 'iqm_hi', 'diff', 'diff_lo',
               'diff_hi', 'hedges_g', 'poi', 'poi_lo', 'poi_hi')


def _csv_value(value) -> str:
    """A number as repr (exact), a missing or non-finite one as ''."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ''
    return repr(float(value)) if isinstance(value, (float, np.floating)) else str(value)


def write_csv(summary: list[dict], path: Path) -> None:
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in summary:
            row = dict(r, seeds=' '.join(str(s) for s in r['seeds']),
                       scores=' '.join(repr(float(s)) for s in r['scores']))
            w.writerow([_csv_value(row[c]) for c in CSV_COLUMNS])


def auto_window(n_evals: int, paper_window: int = WINDOW) -> int:
    """The paper's window (10) for >= 100 evaluations, proportionally less for fewer."""
    return int(max(1, min(paper_window, n_evals // 10)))


def smooth(values: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Centred moving mean of up to ``window`` points that shrinks near both ends, so the
    first and last points are the raw values (see the module docstring)."""
    v = np.asarray(values, dtype=np.float64)
    n = v.size
    if n == 0 or window <= 1:
        return v.copy()
    c = np.concatenate([[0.0], np.cumsum(v)])
    i = np.arange(n)
    edge = np.minimum(i, n - 1 - i)                 # distance to the nearer end
    lo = i - np.minimum((window - 1) // 2, edge)
    hi = i + np.minimum(window // 2, edge) + 1      # exclusive
    return (c[hi] - c[lo]) / (hi - lo)


def shared_steps(runs: list[dict]) -> np.ndarray:
    common = None
    for r in runs:
        s = set(r['steps'].tolist())
        common = s if common is None else common & s
    return np.array(sorted(common or ()), dtype=np.float64)


def curve(runs: list[dict], window: int = WINDOW):
    """(steps, mean, std) of the smoothed curves at the steps all seeds share."""
    steps = shared_steps(runs)
    if steps.size == 0:
        return steps, steps, steps
    curves = []
    for r in runs:
        keep = np.isin(r['steps'], steps)
        curves.append(smooth(r['returns'][keep], window))
    arr = np.asarray(curves)
    return steps, arr.mean(axis=0), arr.std(axis=0)


def raw_points(runs: list[dict]):
    """(steps, mean across seeds of the raw returns) at the steps all seeds share."""
    steps = shared_steps(runs)
    if steps.size == 0:
        return steps, steps
    arr = np.asarray([r['returns'][np.isin(r['steps'], steps)] for r in runs])
    return steps, arr.mean(axis=0)


def window_label(window: int) -> str:
    return 'raw, no smoothing' if window <= 1 else \
        f'centred mean of {window} evals, shrinking at the ends'


def plot_env(ax, groups, env: str, window: int | None = None) -> None:
    """Draw ``env``'s groups onto ``ax``: smoothed mean ± std band and the raw points."""
    for (e, algo, buf, mode), runs in groups.items():
        if e != env:
            continue
        name = label(buf, mode)
        steps = shared_steps(runs)
        if steps.size == 0:
            print(f'rpe-report: {env} {algo}/{name}: its seeds share no evaluation step; '
                  f'no curve drawn', file=sys.stderr)
            continue
        w = auto_window(steps.size) if window is None else int(window)
        steps, mean, std = curve(runs, w)
        line, = ax.plot(steps, mean, zorder=3,
                        label=f'{algo.upper()} {name} (n={len(runs)}; {window_label(w)})')
        colour = line.get_color()
        ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=colour, zorder=2)
        ps, pm = raw_points(runs)
        ax.plot(ps, pm, linestyle='none', marker='o', markersize=3, alpha=0.6,
                color=colour, zorder=3)
        for r in runs:                  # every seed's raw evaluations, under the mean
            trace, = ax.plot(r['steps'], r['returns'], linewidth=0.6, alpha=0.35,
                             color=colour, zorder=1)
            trace.set_gid(SEED_TRACE)
    ax.set_title(env)
    ax.set_xlabel('environment steps')
    ax.set_ylabel('evaluation return (points: raw mean over seeds; thin lines: each seed)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def plot_curves(groups, out_dir: Path, window: int | None = None) -> list[Path]:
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
        fig, ax = plt.subplots(figsize=(8, 5))
        plot_env(ax, groups, env, window)
        fig.tight_layout()
        path = out_dir / f"curves_{env.replace('/', '_')}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written


def cut_at(run: dict, step: int) -> dict:
    keep = run['steps'] <= step
    return {**run, 'steps': run['steps'][keep], 'returns': run['returns'][keep]}


def report(paths, out_dir=None, last_n: int = LAST_N, plots: bool = True,
           window: int | None = None, at_step: int | None = None,
           baseline: str = BASELINE, reps: int = BOOTSTRAP_REPS,
           family: list[Comparison] | None = None) -> dict:
    uncut = [load_run(p) for p in find_runs(paths)]
    if not uncut:
        raise FileNotFoundError('no run directories (config.yaml + eval.csv) found')
    runs = uncut if at_step is None else [cut_at(r, at_step) for r in uncut]
    groups = group_runs(runs)
    summary = summarise(groups, last_n, baseline, reps)
    md = markdown(summary, last_n, at_step, baseline, reps)
    tests = family_tests(group_runs(uncut), family, last_n, at_step) if family else None
    if tests is not None:
        md += '\n' + family_markdown(tests)
    out = {'summary': summary, 'markdown': md, 'pngs': [], 'family': tests}
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / 'report.md').write_text(md)
        write_csv(summary, out_dir / 'report.csv')
        if tests is not None:
            write_family_csv(tests, out_dir / 'family.csv')
        if plots:
            out['pngs'] = plot_curves(groups, out_dir, window)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='rpe-report', description=__doc__.split('\n')[0])
    ap.add_argument('runs', nargs='+', help='run directories or directories above them')
    ap.add_argument('--out', default='.', help='where report.md, report.csv, PNGs go')
    ap.add_argument('--last', type=int, default=LAST_N,
                    help='evaluations averaged per seed (paper: 10)')
    ap.add_argument('--window', type=int, default=None,
                    help='curve smoothing window in evaluations (default: the paper\'s 10 '
                         'for >= 100 evaluations, n_evals // 10 for fewer)')
    ap.add_argument('--at-step', type=int, default=None,
                    help='use only the evaluations at or before this step')
    ap.add_argument('--baseline', default=BASELINE,
                    help='the in-process buffer every group is Welch-tested against')
    ap.add_argument('--bootstrap-reps', type=int, default=BOOTSTRAP_REPS,
                    help='bootstrap resamples of the IQM and P(improvement) intervals')
    ap.add_argument('--family', nargs='+', metavar='ENV/ALGO/BUFFER:VERSUS[@STEP]',
                    default=None,
                    help='a family of comparisons, Welch-tested with Holm\'s correction at '
                         f'family-wise alpha {FAMILY_ALPHA} (family.csv; @STEP: cut that '
                         'comparison\'s runs at STEP instead of --at-step)')
    ap.add_argument('--no-plots', action='store_true')
    args = ap.parse_args(argv)
    if args.last < 1 or (args.window is not None and args.window < 1) \
            or args.bootstrap_reps < 1:
        print('rpe-report: --last, --window and --bootstrap-reps must be >= 1',
              file=sys.stderr)
        return 2
    try:
        family = [parse_comparison(c) for c in args.family] if args.family else None
    except ValueError as exc:
        print(f'rpe-report: --family: {exc}', file=sys.stderr)
        return 2
    try:
        res = report(args.runs, args.out, args.last, plots=not args.no_plots,
                     window=args.window, at_step=args.at_step, baseline=args.baseline,
                     reps=args.bootstrap_reps, family=family)
    except FileNotFoundError as exc:
        print(f'rpe-report: {exc}', file=sys.stderr)
        return 2
    print(res['markdown'])
    written = ['report.md', 'report.csv'] + (['family.csv'] if family else [])
    print('wrote ' + ', '.join(str(Path(args.out) / f) for f in written)
          + ''.join(f', {p}' for p in res['pngs']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
