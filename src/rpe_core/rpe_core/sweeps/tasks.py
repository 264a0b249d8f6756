"""One sweep task: the training command of its runs, where its output goes, and running
it to completion (in a Ray worker)."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from ..children import die_with_parent
from ..domains import acquire_domain
from .runs import Run

LOG = 'sweep.log'


def command(runs, out: Path, steps: int, extra: list[str], stack: bool, state: str,
            threads: int | None = None) -> list[str]:
    """The rpe-train (or stack train) argv for one task: one run, or (``runs`` a list of
    several runs of one group, all new) ``rpe-train --seeds``; ``extra`` is passed
    through, and ``threads`` becomes ``--threads`` unless ``extra`` sets it."""
    runs = [runs] if isinstance(runs, Run) else list(runs)
    run = runs[0]
    base = (['ros2', 'run', 'rpe_learner_node', 'train'] if stack
            else [sys.executable, '-m', 'rpe_core.cli.train'])
    path = str(run.path(out))
    if len(runs) > 1:
        if stack or state == 'resume' or len({r.group for r in runs}) != 1:
            raise ValueError('only new runs of one group train as one --seeds task')
        own = ['--algo', run.algo, '--buffer', run.buffer, '--env', run.env,
               '--seeds', *[str(r.seed) for r in runs], '--steps', str(steps),
               '--out', str(run.group_path(out))]
    elif state == 'resume':
        own = ['--resume', path, '--steps', str(steps)]
    else:
        own = ['--algo', run.algo, '--buffer', run.buffer, '--env', run.env,
               '--seed', str(run.seed), '--steps', str(steps), '--out', path]
    if stack and '--no-record' not in extra:
        own += ['--bag', str(run.path(out) / 'bag')]   # the stack's default is per run name
    if threads is not None and not stack and not _passes(extra, '--threads'):
        own += ['--threads', str(threads)]
    return base + own + list(extra) + ['--no-progress']


def _passes(extra: list[str], flag: str) -> bool:
    return any(a == flag or a.startswith(flag + '=') for a in extra)


def task_log(runs, out: Path) -> Path:
    """Where a task's output goes: the run's sweep.log, or the group's for a --seeds task."""
    runs = [runs] if isinstance(runs, Run) else list(runs)
    if len(runs) == 1:
        return runs[0].path(out) / LOG
    return runs[0].group_path(out) / f'sweep-seeds_{"-".join(str(r.seed) for r in runs)}.log'


def execute(argv: list[str], log_path: str, stack: bool) -> dict:
    """Run one training command to completion; its output is appended to ``log_path``."""
    import socket
    log_path = Path(log_path)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    lock, domain = None, None
    if stack:
        domain, lock = acquire_domain(poll=1.0)
        env['ROS_DOMAIN_ID'] = str(domain)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    t0 = time.time()
    try:
        with open(log_path, 'a') as log:
            log.write(f'\n$ {" ".join(argv)}' + (f'  # ROS_DOMAIN_ID={domain}' if stack else '')
                      + '\n')
            log.flush()
            try:
                rc = subprocess.run(argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                                    preexec_fn=die_with_parent).returncode
            except OSError as exc:      # e.g. ros2 not on PATH
                log.write(f'rpe-sweep: cannot start {argv[0]}: {exc}\n')
                rc = 127
    finally:
        if lock is not None:
            lock.close()
    return {'rc': rc, 'seconds': time.time() - t0, 'host': socket.gethostname(),
            'domain': domain, 'log': str(log_path)}
