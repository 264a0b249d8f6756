"""A pre-registered family of comparisons: each a Welch test of two in-process buffers,
with Holm's adjusted p-values over the family."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .runs import IN_PROCESS, LAST_N, cut_at, metric_steps, run_score
from .statistics import holm, welch

FAMILY_ALPHA = 0.05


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
