"""The watchdog: progress is any of env steps, inserts and updates moving, or a robot held
by its safety layer still saying so (an operator's pause is not a stall). When none has
moved for ``--stall-timeout`` s it says (ERROR) which node waits for what, again every
``--stall-timeout`` s; after ``--stall-exit`` s it gives the reason to stop the run
(exit 3)."""
from __future__ import annotations

import sys
import time

EXIT_STALLED = 3


class Watchdog:
    def __init__(self, stall_timeout: float, stall_exit: float, clock=time.monotonic):
        self.stall_timeout, self.stall_exit, self.clock = stall_timeout, stall_exit, clock
        self.last_progress, self.progress_at, self.reported = None, clock(), 0.0

    def check(self, progress, diagnosis) -> str | None:
        """``progress``: a value that changes whenever the run moves; ``diagnosis()``: who
        waits for what. The reason to stop, once stalled for ``stall_exit`` s."""
        now = self.clock()
        if progress != self.last_progress:
            self.last_progress, self.progress_at, self.reported = progress, now, 0.0
        stalled = now - self.progress_at
        if stalled >= self.stall_timeout and stalled - self.reported >= self.stall_timeout:
            self.reported = stalled
            print(f'\ntrain: ERROR: no progress for {stalled:.0f} s (steps, inserts, '
                  f'updates, safety-hold heartbeats = {progress}): {diagnosis()}',
                  file=sys.stderr)
        if stalled >= self.stall_exit:
            return f'no progress for {stalled:.0f} s; stopping: {diagnosis()}'
        return None
