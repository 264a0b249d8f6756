"""Learning curves: each seed's evaluations smoothed over a centred window that never
reaches past the data, mean ± std across seeds, and one PNG per env (matplotlib, Agg)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .runs import label

WINDOW = 10
SEED_TRACE = 'seed trace'       # the gid of a seed's line in a curve plot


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
