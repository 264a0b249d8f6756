"""``rpe-train --seeds 0-3``: S independent seeds of one configuration in one process.

Each seed is a full single-seed run -- its own env and eval env, replay buffer, sum tree,
strategy, numpy Generator, torch generator and run directory -- held by an ordinary
``SeedRun``; only the networks are shared storage: ``SeedBatchedTD3`` or ``SeedBatchedSAC``
(agents/batched.py) trains the S agents in lockstep with one batched matmul per layer.
Every algorithm and buffer batches. The loop is the single-seed
one (``training.loop.train_runs``), run for every seed at each step:

    act (one batched actor pass; warm-up and noise from each seed's own Generator)
    -> env.step and store, per seed -> (RPE-PER) score the new transitions in one pass
    -> sample one batch per seed -> ONE batched update -> priorities back, per seed
    -> evaluation / train.csv / checkpoints, per seed, exactly as a single-seed run.

Layout: ``--out OUT`` holds ``OUT/seed_<k>/`` for each seed k, each with the single-seed
layout (config.yaml with ``seed: k``, eval.csv, train.csv, summary.json, checkpoints/). Its
``meta.seed_batch`` lists the seeds trained together. The ``steps_per_s`` of a seed's
train.csv counts that seed's steps, so the process made S times as many seed-steps.

A seed's checkpoint is an ordinary single-seed checkpoint: ``rpe-train --resume OUT/seed_k``
continues that seed on its own (the same maths, not bitwise the same continuation: see
agents/batched.py). Resuming all seeds together is not supported (their checkpoints fall on
different episode ends).
"""
from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from ..children import die_with_parent
from ..config import ALGORITHMS, SEED_BATCHED_BUFFERS, TrainConfig
from ..disk import is_disk_error
from .run_dir import KEEP_CHECKPOINTS, check_new_run
from .seeds import seed_batchable, seed_dir
from .learner import seed_learner
from .loop import LOG_EVERY, failure_summaries, train_runs
from .seed_run import SeedRun


def check_seed_batch(config: TrainConfig, seeds, out: Path) -> None:
    """Refuse a seed batch that cannot train (ValueError) or whose run directories hold
    runs already (FileExistsError)."""
    if not seed_batchable(config.algo, config.buffer):
        raise ValueError(f'--seeds trains {", ".join(ALGORITHMS)} with '
                         f'{", ".join(SEED_BATCHED_BUFFERS)}; got {config.algo}/{config.buffer} '
                         f'(run its seeds one by one)')
    for s in seeds:
        d = seed_dir(out, s)
        check_new_run(d, f'choose another --out (or continue that seed alone with --resume {d})')


def seed_groups(seeds: list, n: int) -> list[list]:
    """``seeds`` in ``n`` contiguous groups whose sizes differ by at most one."""
    k, extra = divmod(len(seeds), n)
    groups, i = [], 0
    for g in range(n):
        size = k + (1 if g < extra else 0)
        groups.append(seeds[i:i + size])
        i += size
    return groups


def main_seed_processes(argv: list[str], config: TrainConfig, seeds, out: Path,
                        processes: int) -> int:
    """``rpe-train --seeds`` on several cores: one process per core, each training its group
    of seeds batched on one torch thread (``training.rng.default_threads`` says why). The
    processes write the same ``OUT/seed_<k>/`` directories; each seed's ``meta.seed_batch``
    names its group."""
    try:
        check_seed_batch(config, seeds, out)
    except (FileExistsError, ValueError) as exc:
        print(f'rpe-train: {exc}', file=sys.stderr)
        return 2
    groups = seed_groups(list(seeds), processes)
    print(f'rpe-train: {len(seeds)} seeds on {processes} cores: one process per core, '
          f'seeds {" | ".join(" ".join(map(str, g)) for g in groups)}, 1 thread each; '
          f'progress in each OUT/seed_<k>/train.csv', file=sys.stderr)
    # Later flags win: each child gets its group, one thread, no progress bar.
    procs = [subprocess.Popen([sys.executable, '-m', 'rpe_core.cli.train', *argv, '--seeds',
                               *map(str, g), '--threads', '1', '--no-progress'],
                              preexec_fn=die_with_parent)
             for g in groups]

    def forward(signum, frame):
        for p in procs:
            if p.poll() is None:
                p.send_signal(signum)
    previous = signal.signal(signal.SIGTERM, forward)
    try:
        codes = [p.wait() for p in procs]
    except KeyboardInterrupt:          # the terminal's Ctrl-C reached the children too
        forward(signal.SIGINT, None)
        for p in procs:
            p.wait()
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return next((c for c in codes if c != 0), 0)


class MultiSeedTrainer:
    """S ``SeedRun``s (one per seed) stepped in lockstep around one learner by the one
    training loop (``training.loop.train_runs``): ``learner='batched'`` (the default, what
    ``rpe-train --seeds`` runs) or ``'separate'`` (S ordinary agents, one after the other;
    benchmarks compare the two)."""

    def __init__(self, config: TrainConfig, seeds, out_dir, progress: bool = True,
                 threads: int | None = None, log_every: int = LOG_EVERY,
                 keep_checkpoints: int = KEEP_CHECKPOINTS, learner: str = 'batched'):
        config.validate()
        self.seeds = list(seeds)
        self.out = Path(out_dir)
        check_seed_batch(config, self.seeds, self.out)   # before anything is created
        self.runs: list[SeedRun] = []
        try:
            for s in self.seeds:
                c = TrainConfig.from_dict({**config.to_dict(), 'seed': int(s)})
                self.runs.append(SeedRun(c, seed_dir(self.out, s), progress=progress,
                                         threads=threads, log_every=log_every,
                                         keep_checkpoints=keep_checkpoints,
                                         seed_batch=self.seeds))
            self.agent = seed_learner([r.agent for r in self.runs], learner)
        except BaseException:
            self.close()
            raise
        self.config = config
        self.thread_policy = self.runs[0].thread_policy     # the one the loop uses

    def train(self, interrupt_at: int | None = None) -> list[dict]:
        """Run every seed to ``config.steps``; returns the per-seed summaries."""
        c = self.config
        return train_runs(self.runs, self.agent, interrupt_at=interrupt_at,
                          desc=f'{c.algo}/{c.buffer} {c.env} seeds {self.seeds}',
                          resume_hint=f'each seed continues alone with '
                                      f'`rpe-train --resume {self.out}/seed_K`')

    def close(self) -> None:
        for r in self.runs:
            r.close()


def train_seeds(config: TrainConfig, seeds, out_dir, progress: bool = True,
                threads: int | None = None, log_every: int = LOG_EVERY,
                interrupt_at: int | None = None, keep_checkpoints: int = KEEP_CHECKPOINTS,
                learner: str = 'batched') -> list[dict]:
    """Train ``config`` for each of ``seeds`` in one process into ``out_dir/seed_<k>``."""
    trainer = MultiSeedTrainer(config, seeds, out_dir, progress=progress, threads=threads,
                               log_every=log_every, keep_checkpoints=keep_checkpoints,
                               learner=learner)
    try:
        return trainer.train(interrupt_at=interrupt_at)
    except OSError as exc:       # a full disk: every seed's summary names it
        if not is_disk_error(exc):
            raise
        raise failure_summaries(trainer.runs, exc) from None
    finally:
        trainer.close()
