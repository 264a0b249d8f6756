"""Experiment grids: runs and their states (runs), one task's command and execution
(tasks), the live table and sweep.json (progress), the Ray driver (driver)."""
from .driver import start_ray, sweep
from .progress import STATUS, Progress, write_status
from .runs import (Run, finished_steps, grid, has_checkpoint, run_progress, run_state,
                   set_aside)
from .tasks import LOG, command, execute, task_log

__all__ = ['LOG', 'STATUS', 'Progress', 'Run', 'command', 'execute', 'finished_steps', 'grid',
           'has_checkpoint', 'run_progress', 'run_state', 'set_aside', 'start_ray', 'sweep',
           'task_log', 'write_status']
