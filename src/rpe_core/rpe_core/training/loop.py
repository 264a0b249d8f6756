"""The in-process training loop of ``rpe-train``: S >= 1 seeds, each a ``SeedRun`` (its env,
replay buffer and run directory), stepped in lockstep around one learner (``learner.py``):
one TD3/SAC agent for a single seed, ``SeedBatchedTD3`` or ``SeedBatchedSAC`` for
``rpe-train --seeds``.

Loop, per environment step t = 0, 1, ... (``t`` counts the transitions stored before it),
for every seed:

1. action: uniform random in [-1, 1]^A while ``t < start_steps``, afterwards
   ``agent.act(obs, explore=True, rng)`` (TD3: mu(s) + N(0, 0.1); SAC: a sample of pi).
   Actions are normalised; :mod:`rpe_core.envs` rescales them onto the env's bounds, and
   the buffer stores the normalised action.
2. env step; the transition is stored with ``terminated`` and ``truncated`` kept apart
   (a time-limit end still bootstraps).
3. learning: once ``t >= start_steps`` (i.e. from the first transition collected by the
   policy, as in Fujimoto's TD3 code) and ``buffer.size >= batch_size``,
   ``updates_per_step`` times: sample, ``agent.update``, and the new priorities go back
   with ``buffer.update_priorities(indices, priorities, generation)``.
4. after ``t + 1`` steps: an evaluation when ``(t + 1) % eval_every == 0`` (and once
   before the first step, as TD3's and LA3P's code do, and once at the end; every
   episode's return and length also go to evaluations.npz), a train.csv row every ``log_every`` (1000) steps, and a checkpoint at the first
   episode end at or after each multiple of ``checkpoint_every`` (and at the end).

Exact resume. Checkpoints taken during training are written at EPISODE BOUNDARIES only,
after the episode's last transition and before the next ``env.reset()``. They hold the
agent (networks, optimisers, its own torch generator), the buffer (data + priorities),
the trainer's numpy Generator (random warm-up actions, exploration noise, sampling),
torch's global and Python's RNG states, and the env's ``np_random`` state. Resuming resets
a fresh env, restores its ``np_random`` and resets again, which yields the very start
state the uninterrupted run saw; since evaluation uses its own env re-seeded with
``seed + 100`` at each evaluation, the resumed run reproduces the uninterrupted run's
later eval.csv rows exactly (the timing column ``wall_time`` aside). Mid-episode MuJoCo
states (qpos/qvel are not the full solver state) are not restored: the FINAL checkpoint
of a run that ends mid-episode is marked ``at_episode_boundary: false``; extending such a
run with a larger ``--steps`` starts a fresh episode there and is not bit-exact.
Interrupting (Ctrl-C or a kill) writes nothing: ``--resume`` continues from the latest
checkpoint and the rows logged after it are dropped and recomputed.

Determinism: same seed + config + pinned thread count + device on one machine -> the same
eval.csv. Without ``--threads`` the count is adaptive (``threads.AdaptiveThreads``: one
thread or all cores, whichever updates faster now), which is fast but not bit-reproducible;
``--threads N`` pins it (recorded as ``meta.torch_threads`` in config.yaml, 'auto' when
adaptive; summary.json's ``threads`` says how many updates ran at each count).
``torch.use_deterministic_algorithms(True, warn_only=True)``; on CUDA,
``CUBLAS_WORKSPACE_CONFIG`` is set when unset.
"""
from __future__ import annotations

import sys
import time

from ..config import TrainConfig
from ..disk import DiskError, is_disk_error
from .learner import SeedLearner, SingleAgent
from .seed_run import LOG_EVERY, RESUMABLE_OVERRIDES, SeedRun

__all__ = ['LOG_EVERY', 'RESUMABLE_OVERRIDES', 'SeedRun', 'Trainer', 'train', 'train_runs']


def _bar(runs: list[SeedRun], desc: str):
    r0 = runs[0]
    if not r0.progress or not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=r0.config.steps, initial=r0.t, unit='step', dynamic_ncols=True,
                desc=desc, smoothing=0.05, mininterval=0.5)


def _bar_postfix(bar, run: SeedRun) -> None:
    if bar is not None and run.last_eval is not None:
        bar.set_postfix_str(f"eval {run.last_eval['return_mean']:.1f}"
                            f"@{run.last_eval['step']}", refresh=False)


def train_runs(runs: list[SeedRun], learner: SeedLearner, interrupt_at: int | None = None,
               desc: str | None = None, resume_hint: str = '') -> list[dict]:
    """Step every run to ``config.steps`` in lockstep (see the module docstring); returns the
    per-seed summaries. The runs share one config but their seeds, and one step count.
    ``interrupt_at`` (tests, benchmarks): stop like a kill after that many steps, with no
    final evaluation or checkpoint."""
    r0 = runs[0]
    c = r0.config
    rngs = [r.rng for r in runs]
    start_steps, ups, log_every = c.start_steps, c.updates_per_step, r0.log_every
    score_on_insert = r0.strategy.score_on_insert
    needs_log_prob = r0.strategy.needs_log_prob
    bar = _bar(runs, desc or f'{c.algo}/{c.buffer} {c.env}')
    threads = r0.thread_policy
    _bar_postfix(bar, r0)
    bar_pending = 0
    t = r0.t
    t_win, t_win_step, t_win_upd = time.perf_counter(), t, learner.updates
    interrupted = False
    try:
        if t == 0 and all(r.last_eval_step < 0 for r in runs):
            learner.export_all()   # the untrained policy: every curve starts at step 0
            for r in runs:         # (inside the try: a Ctrl-C here stops cleanly too)
                r.evaluate()
            _bar_postfix(bar, r0)
        while t < c.steps:
            if interrupt_at is not None and t >= interrupt_at:
                interrupted = True
                break
            if t < start_steps:
                actions, log_probs = zip(*(r.warmup_action() for r in runs))
            elif needs_log_prob:
                actions, log_probs = learner.act([r.obs for r in runs], True, rngs,
                                                 with_log_prob=True)
            else:
                actions = learner.act([r.obs for r in runs], True, rngs)
                log_probs = [None] * len(runs)
            idxs = [r.store(a, lp) for r, a, lp in zip(runs, actions, log_probs)]
            if score_on_insert and t >= start_steps:
                # RPE-PER's Algorithm 1: score the new transitions with the current reward
                # head instead of giving them the running max priority.
                datas = [r.buffer.storage.get(i) for r, i in zip(runs, idxs)]
                for r, i, p in zip(runs, idxs, learner.score(datas)):
                    r.buffer.update_priorities(i, p, r.buffer.inserts)
            if all(r.ready_to_learn() for r in runs):
                t_upd = time.perf_counter()
                for _ in range(ups):
                    results = learner.update([r.sample() for r in runs])
                    for r, res in zip(runs, results):
                        r.record(res)
                threads.updated(time.perf_counter() - t_upd, ups)
            t = t + 1
            for r in runs:
                r.advance()
            if t % c.eval_every == 0:
                learner.export_all()
                for r in runs:
                    r.evaluate()
                _bar_postfix(bar, r0)
            if t % log_every == 0:
                now = time.perf_counter()
                dt = max(now - t_win, 1e-9)
                for r in runs:
                    r.log_train((t - t_win_step) / dt, (learner.updates - t_win_upd) / dt)
                t_win, t_win_step, t_win_upd = now, t, learner.updates
            for k, r in enumerate(runs):
                r.end_step(lambda k=k: learner.export(k))
            if bar is not None:
                bar_pending += 1
                if bar_pending >= 100:
                    bar.update(bar_pending)
                    bar_pending = 0
    except KeyboardInterrupt:
        interrupted = True
        print(f'\nrpe-train: interrupted at step {t}; {resume_hint}', file=sys.stderr)
    finally:
        if bar is not None:
            bar.update(bar_pending)
            bar.close()
    learner.export_all()
    for r in runs:
        r.thread_use = threads.use.to_dict()
    return [r.finish(interrupted) for r in runs]


class Trainer(SeedRun):
    """One seed trained alone: a ``SeedRun`` whose ``train()`` runs the loop with its own
    agent as the learner."""

    def train(self, interrupt_at: int | None = None) -> dict:
        """Run until ``config.steps``. ``interrupt_at`` (tests): stop like a kill after that
        many steps, with no final evaluation or checkpoint."""
        hint = f'`rpe-train --resume {self.out}` continues from the latest checkpoint'
        return train_runs([self], SingleAgent(self.agent), interrupt_at=interrupt_at,
                          resume_hint=hint)[0]


def train(config: TrainConfig, out_dir, resume: bool = False, progress: bool = True,
          threads: int | None = None, log_every: int = LOG_EVERY, interrupt_at: int | None = None,
          keep_checkpoints: int = 2) -> dict:
    """Train ``config`` into ``out_dir`` (see the module docstring); returns a summary dict."""
    trainer = Trainer(config, out_dir, resume=resume, progress=progress, threads=threads,
                      log_every=log_every, keep_checkpoints=keep_checkpoints)
    try:
        return trainer.train(interrupt_at=interrupt_at)
    except OSError as exc:       # a full disk: the summary names it, as train's does
        if not is_disk_error(exc):
            raise
        raise failure_summaries([trainer], exc) from None
    finally:
        trainer.close()


def failure_summaries(runs: list[SeedRun], exc: OSError) -> DiskError:
    """The ``DiskError`` for ``exc``, once each run's summary.json names it (where the disk
    still allows: ``SeedRun.write_failure_summary``)."""
    error = DiskError.of(exc)
    for r in runs:
        r.write_failure_summary(error.line())
    return error
