"""``rpe-train --seeds 0-3``: S independent seeds of one configuration in one process.

Each seed is a full single-seed run -- its own env and eval env, replay buffer, sum tree,
strategy, numpy Generator, torch generator and run directory -- held by an ordinary
``Trainer``; only the networks are shared storage: ``SeedBatchedTD3`` (batched.py) trains
the S agents in lockstep with one batched matmul per layer. The loop below is
``Trainer.train``'s, run for every seed at each step:

    act (one batched actor pass; warm-up and noise from each seed's own Generator)
    -> env.step and store, per seed -> (RPE-PER) score the new transitions in one pass
    -> sample one batch per seed -> ONE batched update -> priorities back, per seed
    -> evaluation / train.csv / checkpoints, per seed, exactly as a single-seed run.

Layout: ``--out OUT`` holds ``OUT/seed_<k>/`` for each seed k, each with the single-seed
layout (config.yaml with ``seed: k``, eval.csv, train.csv, summary.json, checkpoints/). Its
``meta.seed_batch`` lists the seeds trained together. The ``steps_per_s`` of a seed's
train.csv counts that seed's steps, so the process made S times as many seed-steps.

A seed's checkpoint is an ordinary single-seed checkpoint: ``rpe-train --resume OUT/seed_k``
continues that seed on its own (statistically, not bitwise, the same continuation: see
batched.py). Resuming all seeds together is not supported (their checkpoints fall on
different episode ends).
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .children import die_with_parent
from .config import SEED_BATCHED_BUFFERS, TrainConfig
from .run_dir import KEEP_CHECKPOINTS, check_new_run
from .seeds import seed_batchable, seed_dir
from .training.loop import LOG_EVERY, Trainer


def check_seed_batch(config: TrainConfig, seeds, out: Path) -> None:
    """Refuse a seed batch that cannot train (ValueError) or whose run directories hold
    runs already (FileExistsError)."""
    if not seed_batchable(config.algo, config.buffer):
        raise ValueError(f'--seeds trains TD3 with {", ".join(SEED_BATCHED_BUFFERS)}; got '
                         f'{config.algo}/{config.buffer} (run its seeds one by one)')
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
    procs = [subprocess.Popen([sys.executable, '-m', 'rpe_core.trainer', *argv, '--seeds',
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
    """S ``Trainer``s (one per seed) stepped in lockstep around one ``SeedBatchedTD3``."""

    def __init__(self, config: TrainConfig, seeds, out_dir, progress: bool = True,
                 threads: int | None = None, log_every: int = LOG_EVERY,
                 keep_checkpoints: int = KEEP_CHECKPOINTS):
        from .batched import SeedBatchedTD3

        config.validate()
        self.seeds = list(seeds)
        self.out = Path(out_dir)
        check_seed_batch(config, self.seeds, self.out)   # before anything is created
        self.trainers: list[Trainer] = []
        try:
            for s in self.seeds:
                c = TrainConfig.from_dict({**config.to_dict(), 'seed': int(s)})
                self.trainers.append(Trainer(c, seed_dir(self.out, s), progress=progress,
                                             threads=threads, log_every=log_every,
                                             keep_checkpoints=keep_checkpoints))
            self.agent = SeedBatchedTD3([tr.agent for tr in self.trainers])
        except BaseException:
            self.close()
            raise
        self.config = config
        self.log_every = int(log_every)
        for tr in self.trainers:              # config.yaml records the batch
            d = tr._resolved_config()
            d['meta']['seed_batch'] = list(self.seeds)
            tr.run.write_config(d)
        self.t = 0

    def _learning(self, t: int) -> bool:
        c = self.config
        return t >= c.start_steps and all(tr.buffer.size >= tr.batch_size for tr in self.trainers)

    def train(self, interrupt_at: int | None = None) -> list[dict]:
        """Run every seed to ``config.steps``; returns the per-seed summaries."""
        c, trs, agent = self.config, self.trainers, self.agent
        act_dim = trs[0].spec.act_dim
        score_on_insert = bool(getattr(trs[0].strategy, 'score_on_insert', False))
        bs, ups, ckpt_every = trs[0].batch_size, c.updates_per_step, c.checkpoint_every
        rngs = [tr.rng for tr in trs]
        obs = [tr.obs for tr in trs]
        bar = trs[0]._bar() if len(trs) else None
        if bar is not None:
            bar.set_description(f'{c.algo}/{c.buffer} {c.env} seeds {self.seeds}')
        bar_pending = 0
        t_win, t_win_step, t_win_upd = time.perf_counter(), self.t, agent.updates
        interrupted = False
        if self.t == 0 and all(tr.last_eval_step < 0 for tr in trs):
            agent.export_all()     # the untrained policies: every curve starts at step 0
            for tr in trs:
                tr.evaluate()
        try:
            while self.t < c.steps:
                if interrupt_at is not None and self.t >= interrupt_at:
                    interrupted = True
                    break
                t = self.t
                if t < c.start_steps:
                    actions = [r.uniform(-1.0, 1.0, size=act_dim).astype(np.float32)
                               for r in rngs]
                else:
                    actions = agent.act(obs, explore=True, rngs=rngs)
                steps = []
                for k, tr in enumerate(trs):
                    next_obs, reward, terminated, truncated, _ = tr.env.step(actions[k])
                    next_obs = np.asarray(next_obs, dtype=np.float32)
                    idx = tr.buffer.add(obs[k], actions[k], float(reward), next_obs,
                                        bool(terminated), bool(truncated))
                    steps.append((idx, next_obs, terminated, truncated))
                    tr.ep_return += float(reward)
                    tr.ep_len += 1
                if score_on_insert and t >= c.start_steps:
                    # RPE-PER's Algorithm 1: each seed scores its new transition
                    datas = [tr.buffer.storage.get(idx) for tr, (idx, *_) in zip(trs, steps)]
                    for tr, (idx, *_), pri in zip(trs, steps, agent.score(datas)):
                        tr.buffer.update_priorities(idx, pri, tr.buffer.inserts)
                if self._learning(t):
                    for _ in range(ups):
                        batches = [tr.buffer.sample(bs, tr.rng) for tr in trs]
                        for tr, res in zip(trs, agent.update(batches)):
                            if res.priorities is not None:
                                tr.buffer.update_priorities(res.indices, res.priorities,
                                                            res.generation)
                            tr.window.add(res.stats)
                self.t = t = t + 1
                for tr in trs:
                    tr.t = t
                if t % c.eval_every == 0:
                    agent.export_all()
                    for tr in trs:
                        tr.evaluate()
                    trs[0]._bar_postfix(bar)
                if t % self.log_every == 0:
                    now = time.perf_counter()
                    dt = max(now - t_win, 1e-9)
                    for tr in trs:
                        tr._log_train((t - t_win_step) / dt, (agent.updates - t_win_upd) / dt)
                    t_win, t_win_step, t_win_upd = now, t, agent.updates
                for k, (tr, (_, next_obs, terminated, truncated)) in enumerate(zip(trs, steps)):
                    obs[k] = next_obs
                    if ckpt_every > 0 and tr.next_ckpt is not None and t >= tr.next_ckpt:
                        tr.ckpt_pending = True
                        tr.next_ckpt = (t // ckpt_every + 1) * ckpt_every
                    if terminated or truncated:
                        tr.episodes += 1
                        tr.window.end_episode(tr.ep_return, tr.ep_len)
                        tr.ep_return, tr.ep_len = 0.0, 0
                        if t >= c.steps:
                            tr.needs_reset = True
                        else:
                            if tr.ckpt_pending:
                                agent.export(k)
                                tr._save_checkpoint(at_boundary=True)
                                tr.ckpt_pending = False
                            o, _ = tr.env.reset()
                            obs[k] = np.asarray(o, dtype=np.float32)
                    tr.obs = obs[k]
                if bar is not None:
                    bar_pending += 1
                    if bar_pending >= 100:
                        bar.update(bar_pending)
                        bar_pending = 0
        except KeyboardInterrupt:
            interrupted = True
            print(f'\nrpe-train: interrupted at step {self.t}; each seed continues alone with '
                  f'`rpe-train --resume {self.out}/seed_K`', file=sys.stderr)
        finally:
            if bar is not None:
                bar.update(bar_pending)
                bar.close()
        agent.export_all()
        summaries = []
        for tr in trs:
            if not interrupted:
                if tr.last_eval_step != tr.t:
                    tr.evaluate()
                if ckpt_every > 0 and tr.last_ckpt_step != tr.t:
                    tr._save_checkpoint(at_boundary=tr.needs_reset)
            s = tr.summary(interrupted)
            s['seed_batch'] = list(self.seeds)
            if not interrupted:
                tr.run.write_summary(s)
            summaries.append(s)
        return summaries

    def close(self) -> None:
        for tr in self.trainers:
            tr.close()


def train_seeds(config: TrainConfig, seeds, out_dir, progress: bool = True,
                threads: int | None = None, log_every: int = LOG_EVERY,
                interrupt_at: int | None = None, keep_checkpoints: int = KEEP_CHECKPOINTS) -> list[dict]:
    """Train ``config`` for each of ``seeds`` in one process into ``out_dir/seed_<k>``."""
    trainer = MultiSeedTrainer(config, seeds, out_dir, progress=progress, threads=threads,
                               log_every=log_every, keep_checkpoints=keep_checkpoints)
    try:
        return trainer.train(interrupt_at=interrupt_at)
    finally:
        trainer.close()


def main_seeds(config: TrainConfig, seeds, out: Path, progress: bool, threads) -> int:
    """The ``rpe-train --seeds`` entry point (called by trainer.main)."""
    try:
        summaries = train_seeds(config, seeds, out, progress=progress, threads=threads)
    except (FileExistsError, ValueError) as exc:
        print(f'rpe-train: {exc}', file=sys.stderr)
        return 2
    if any(s['interrupted'] for s in summaries):
        return 130
    for s in summaries:
        print(f"rpe-train: {config.algo}/{config.buffer} on {config.env} seed {s['seed']}: "
              f"{s['steps']} steps, {s['updates']} updates, {s['evaluations']} evaluations, "
              f"final return {s['final_return_mean']:.2f}, last-10 mean "
              f"{s['last10_return_mean']:.2f}, {s['wall_time']:.0f} s -> {s['out_dir']}")
    return 0
