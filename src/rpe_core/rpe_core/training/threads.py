"""Torch's CPU thread count while a run learns: pinned (``--threads N``) or adaptive.

Why adaptive is the default. One TD3 update on HalfCheetah is a few small GEMMs per
layer; a second thread speeds it up only while both cores are free and OpenMP's idle
thread spins between parallel regions (a sleeping one costs a futex wake per region,
more than it saves). With another process on the cores the same spinning threads wait
on each other at every barrier and the rate collapses (SB3's two spinning threads beside
one busy loop, 2-vCPU AMD EPYC: 23 steps/s against 83 on one thread; docs/benchmarks.md).
No fixed count is right on both an idle and a loaded machine, so the run measures: it
times ``probe_updates`` updates on one thread and on N, keeps the faster (N only if
``margin`` times faster), watches the rate while it runs on N, and falls back to one
thread as soon as N gets slower than the one-thread rate. It probes again
``reprobe_min`` updates after N lost (a probe or a fallback), doubling that wait each
time N loses again up to ``reprobe_updates``, the wait while N keeps winning: a passing
load costs little, a lasting one is probed rarely.

Only the update is timed (sampling, ``agent.update``, the priorities written back):
evaluations, checkpoints and episode resets land in whichever window they fall in and
would make the probe noise. A probe of N threads stops as soon as it has used the time
one thread took for the whole probe, so on a loaded machine a probe costs at most one
probe window of one-thread updates.

A changing thread count changes the order of floating-point sums inside the GEMMs, so an
adaptive run is not bit-reproducible; a run pinned with ``--threads N`` is (same seed,
config, device and machine). Sweeps pin one thread per process.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

AUTO = 0      # the ``threads`` value that means adaptive (``--threads`` unset)


@dataclass
class ThreadUse:
    """What a run did with its threads: summary.json's ``threads``."""
    mode: str                                       # 'auto' or 'fixed'
    max_threads: int
    updates_at: dict = field(default_factory=dict)  # thread count -> updates run at it
    probes: int = 0
    fallbacks: int = 0                              # N -> 1 while running, rate collapsed
    last_probe: dict = field(default_factory=dict)  # thread count -> seconds per update

    def count(self, threads: int, updates: int) -> None:
        self.updates_at[threads] = self.updates_at.get(threads, 0) + updates

    def to_dict(self) -> dict:
        return {'mode': self.mode, 'max_threads': self.max_threads,
                'updates_at': {str(k): v for k, v in sorted(self.updates_at.items())},
                'probes': self.probes, 'fallbacks': self.fallbacks,
                'last_probe_s_per_update': {str(k): round(v, 7) for k, v in
                                            sorted(self.last_probe.items())}}


class FixedThreads:
    """``--threads N``: the count never changes (bit-reproducible runs)."""

    def __init__(self, threads: int, set_threads=torch.set_num_threads):
        self.threads = int(threads)
        set_threads(self.threads)
        self.use = ThreadUse('fixed', self.threads)

    def updated(self, seconds: float, updates: int = 1) -> None:
        self.use.count(self.threads, updates)


class AdaptiveThreads:
    """The adaptive count (see the module docstring). The loop calls ``updated(seconds,
    updates)`` after each step's updates; the count changes only between calls."""

    def __init__(self, max_threads: int, probe_updates: int = 200,
                 reprobe_updates: int = 10_000, reprobe_min: int = 1_000,
                 margin: float = 1.05, settle: int = 5, watch_updates: int = 50,
                 set_threads=torch.set_num_threads):
        self.max_threads = max(1, int(max_threads))
        self.probe_updates, self.reprobe_updates = int(probe_updates), int(reprobe_updates)
        self.reprobe_min = min(int(reprobe_min), self.reprobe_updates)
        self._wait = self.reprobe_updates         # updates until the next probe
        self._losses = 0                          # probes and fallbacks N lost in a row
        self.margin, self.settle, self.watch = float(margin), int(settle), int(watch_updates)
        self._set = set_threads
        self.use = ThreadUse('auto', self.max_threads)
        self.threads = 1
        self._set(1)
        self._one_thread_s = None          # seconds per update on one thread, last probe
        self._start_probe()

    # -- phases: 'probe' (on one thread, then on N) and 'run' ---------------------------
    def _switch(self, n: int) -> None:
        if n != self.threads:
            self.threads = n
            self._set(n)
        self._skip, self._n, self._s = self.settle, 0, 0.0

    def _start_probe(self) -> None:
        self.phase = 'probe'
        self.use.probes += self.max_threads > 1
        self._probed: dict[int, float] = {}
        self._switch(1)

    def _run_on(self, n: int, won: bool) -> None:
        # N lost: look again soon, then more and more rarely while it keeps losing
        self._losses = 0 if won else self._losses + 1
        self._wait = (self.reprobe_updates if won else
                      min(self.reprobe_min << (self._losses - 1), self.reprobe_updates))
        self.phase, self._ran = 'run', 0
        self._switch(n)

    def updated(self, seconds: float, updates: int = 1) -> None:
        self.use.count(self.threads, updates)
        if self.max_threads == 1:
            return
        if self._skip > 0:                 # a new count's first updates warm its threads
            self._skip -= updates
            return
        self._n += updates
        self._s += seconds
        if self.phase == 'probe':
            self._probe_step()
        else:
            self._run_step(updates)

    def _probe_step(self) -> None:
        if self.threads == 1:
            if self._n >= self.probe_updates:
                self._one_thread_s = self._s / self._n
                self._probed[1] = self._one_thread_s
                self._switch(self.max_threads)
            return
        budget = self._one_thread_s * self.probe_updates   # one thread's time for the probe
        if self._n < self.probe_updates and self._s < budget:
            return
        per_update = self._s / self._n
        self._probed[self.threads] = per_update
        self.use.last_probe = dict(self._probed)
        faster = per_update * self.margin < self._one_thread_s
        self._run_on(self.max_threads if faster else 1, won=faster)

    def _run_step(self, updates: int) -> None:
        self._ran += updates
        if self.threads > 1 and self._n >= self.watch:
            if self._s / self._n > self._one_thread_s:     # slower than one thread: load
                self.use.fallbacks += 1
                self._run_on(1, won=False)
                return
            self._n, self._s = 0, 0.0
        if self._ran >= self._wait:
            self._start_probe()


def make_thread_policy(threads: int | None, max_threads: int, **options):
    """``threads`` None or ``AUTO``: adaptive up to ``max_threads``; else pinned there."""
    if not threads:
        return AdaptiveThreads(max_threads, **options)
    return FixedThreads(threads)

