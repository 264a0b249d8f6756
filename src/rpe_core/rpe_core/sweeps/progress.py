"""The sweep's view of its grid while it runs: a text table of run states and
``OUT/sweep.json``."""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from .runs import Run, run_progress

STATUS = 'sweep.json'


class Progress:
    """The grid as a text table: rows env algo/buffer, columns seeds."""

    def __init__(self, runs: list[Run], out: Path, steps: int, stream=None):
        self.runs, self.out, self.steps = runs, out, steps
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self.state: dict[Run, str] = {}
        self._last = None

    def table(self) -> str:
        groups = list(dict.fromkeys(r.group for r in self.runs))
        seeds = list(dict.fromkeys(r.seed for r in self.runs))
        cell = {}
        for r in self.runs:
            st = self.state.get(r, 'wait')
            if st == 'running':
                st = f'{100 * run_progress(r.path(self.out), self.steps):3.0f}%'
            cell[(r.group, r.seed)] = st
        w = max(len(g) for g in groups)
        lines = [' ' * w + ' | ' + ' '.join(f'{s:>5}' for s in seeds)]
        for g in groups:
            lines.append(f'{g:<{w}} | ' + ' '.join(f'{cell.get((g, s), ""):>5}' for s in seeds))
        counts = {k: sum(1 for v in self.state.values() if v == k)
                  for k in ('done', 'skip', 'running', 'retry', 'FAIL')}
        lines.append(f'{counts["done"] + counts["skip"]}/{len(self.runs)} finished '
                     f'({counts["skip"]} skipped), {counts["running"]} running, '
                     f'{counts["FAIL"]} failed')
        return '\n'.join(lines)

    def show(self, force: bool = False) -> None:
        """Redraw on a terminal; elsewhere (a log file) print only when a state changed."""
        text = self.table()
        states = ''.join(c for c in text if not (c.isdigit() or c == '%'))
        if self.tty:
            self.stream.write('\x1b[H\x1b[2J' + text + '\n')
        elif force or states != self._last:
            self.stream.write(time.strftime('%H:%M:%S rpe-sweep\n') + text + '\n')
        self.stream.flush()
        self._last = states


def write_status(out: Path, runs, state, attempts, results, steps) -> None:
    doc = {'steps': steps, 'runs': [], 'failures': []}
    for r in runs:
        entry = {**dataclasses.asdict(r), 'dir': str(r.path(out)), 'state': state.get(r),
                 'attempts': attempts.get(r, 0), 'result': results.get(r)}
        doc['runs'].append(entry)
        if state.get(r) == 'FAIL':
            doc['failures'].append(entry)
    tmp = out / (STATUS + '.tmp')
    tmp.write_text(json.dumps(doc, indent=2))
    os.replace(tmp, out / STATUS)
