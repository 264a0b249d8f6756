"""The in-process training loop of ``rpe-train`` (one env, one replay buffer, one TD3/SAC agent).

Loop, per environment step t = 0, 1, ... (``t`` counts the transitions stored before it):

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

Determinism: same seed + config + thread count + device on one machine -> the same eval.csv.
Torch runs with a fixed thread count (``--threads``; default 1, see
``rng.default_threads``; recorded as ``meta.torch_threads`` in config.yaml) and
``torch.use_deterministic_algorithms(True, warn_only=True)``; on CUDA,
``CUBLAS_WORKSPACE_CONFIG`` is set when unset.
"""
from __future__ import annotations

import math
import random
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from .. import __version__
from ..checkpoint import load_checkpoint, save_checkpoint, set_torch_rng_state
from ..config import TrainConfig
from ..envs import (EVAL_SEED_OFFSET, env_spec, evaluate_with_lengths, get_env_rng_state,
                    make_env, set_env_rng_state)
from ..replay.strategies import option_sources
from ..run_dir import KEEP_CHECKPOINTS, LOG_EVERY, STACK_MODE, RunDir, check_new_run
from .factory import make_components
from .rng import generator_state, python_rng_state, set_python_rng_state, setup_determinism
from .stats import StatsWindow

RESUMABLE_OVERRIDES = ('steps',)   # config fields that --resume may change


class Trainer:
    """State of one training run. ``train()`` is the public entry point."""

    def __init__(self, config: TrainConfig, out_dir, resume: bool = False,
                 progress: bool = True, threads: int | None = None, log_every: int = LOG_EVERY,
                 keep_checkpoints: int = KEEP_CHECKPOINTS):
        config.validate()
        self.config = config
        self.out = Path(out_dir)
        self.progress = progress
        self.log_every = int(log_every)
        self.keep = int(keep_checkpoints)
        setup_determinism(threads)
        self.threads = torch.get_num_threads()

        ckpt = None
        if resume:
            try:
                ckpt = load_checkpoint(self.out)
            except FileNotFoundError:
                warnings.warn(f'--resume: no checkpoint in {self.out}; starting from step 0')
            if ckpt is not None and ckpt.state.get('mode') == STACK_MODE:
                raise ValueError(f'{self.out} is a ROS stack run (its buffer is the replay '
                                 f'node\'s checkpoints/replay.npz); continue it with ros2 run '
                                 f'rpe_learner_node train --resume {self.out}')
        else:
            check_new_run(self.out)

        c = config
        random.seed(c.seed)
        torch.manual_seed(c.seed)
        self.rng = np.random.default_rng(c.seed)
        self.env = make_env(c.env, seed=c.seed)
        self.spec = env_spec(self.env)
        self.eval_env = make_env(c.env, seed=c.seed + EVAL_SEED_OFFSET)
        self.strategy, self.buffer, self.agent = make_components(c, self.spec.obs_dim,
                                                                 self.spec.act_dim)
        self.batch_size = int(c.agent.batch_size)
        self.t = 0
        self.episodes = 0
        self.ep_return = 0.0
        self.ep_len = 0
        self.last_eval_step = -1
        self.last_eval = None
        self.window = StatsWindow()
        self.next_ckpt = c.checkpoint_every if c.checkpoint_every > 0 else None
        self.ckpt_pending = False
        self.last_ckpt_step = -1
        self.resumed_from = None
        self.needs_reset = False     # an episode ended and env.reset() is still due
        obs, _ = self.env.reset(seed=c.seed)
        self.obs = np.asarray(obs, dtype=np.float32)
        wall_offset = self._restore(ckpt) if ckpt is not None else 0.0
        # the run directory is touched only once everything above succeeded
        # resuming without a checkpoint starts over: no logged row survives (-1)
        self.run = RunDir(self.out, resume_step=(ckpt.step if ckpt else -1) if resume else None)
        self.run.set_wall_offset(wall_offset)
        self.run.write_config(self._resolved_config())

    # --- config / checkpoints ------------------------------------------------------------
    def _resolved_config(self) -> dict:
        d = self.config.to_dict()
        # the options this strategy takes, at their effective values
        strat_opts = {name: value for name, (value, _) in option_sources(self.strategy).items()}
        d['meta'] = {
            'rpe_core_version': __version__,
            'torch_version': torch.__version__,
            'numpy_version': np.__version__,
            'env_spec': self.spec.to_dict(),
            'device': str(self.agent.device),
            'torch_threads': self.threads,
            'eval_seed': self.config.seed + EVAL_SEED_OFFSET,
            'log_every': self.log_every,
            'strategy_class': type(self.strategy).__name__,
            'strategy_options': strat_opts,
            'learning_starts': 'after storing transition t >= start_steps with '
                               'buffer.size >= agent.batch_size',
        }
        d['sources'] = self.config.sources()    # every effective choice and its source
        return d

    def _save_checkpoint(self, at_boundary: bool) -> None:
        state = {
            'at_episode_boundary': bool(at_boundary),
            'config': self.config.to_dict(),
            't': self.t, 'episodes': self.episodes,
            'ep_return': self.ep_return, 'ep_len': self.ep_len,
            'obs': None if at_boundary else self.obs.tolist(),
            'rng': generator_state(self.rng),
            'python_rng': python_rng_state(),
            'env_rng': get_env_rng_state(self.env),
            'window': self.window.state(),
            'last_eval_step': self.last_eval_step,
            'last_eval': self.last_eval,
            'next_ckpt': self.next_ckpt, 'ckpt_pending': self.ckpt_pending,
            'wall_time': self.run.wall_time(),
            'buffer_inserts': int(getattr(self.buffer, 'inserts', 0)),
        }
        save_checkpoint(self.out, self.t, self.agent.state_dict(), self.buffer, state,
                        keep=self.keep)
        self.last_ckpt_step = self.t

    def _restore(self, ckpt) -> None:
        s = ckpt.state
        saved = TrainConfig.from_dict(s['config']).to_dict()
        mine = self.config.to_dict()
        for d in (saved, mine):          # the device may change (not bit-exact across devices)
            d['agent'] = {k: v for k, v in d['agent'].items() if k != 'device'}
        diff = sorted(k for k in mine if k not in RESUMABLE_OVERRIDES and mine[k] != saved.get(k))
        if diff:
            raise ValueError(f'cannot resume {self.out}: config differs from the checkpoint in '
                             f'{diff}')
        self.agent.load_state_dict(ckpt.agent_state)
        self.buffer.load(str(ckpt.buffer_path))
        self.rng.bit_generator.state = s['rng']
        set_python_rng_state(s['python_rng'])
        set_torch_rng_state(ckpt.torch_state)
        self.t = int(s['t'])
        self.episodes = int(s['episodes'])
        self.window = StatsWindow(s['window'])
        self.last_eval_step = int(s['last_eval_step'])
        self.last_eval = s['last_eval']
        self.next_ckpt = s['next_ckpt']
        self.ckpt_pending = bool(s['ckpt_pending'])
        self.last_ckpt_step = self.t
        set_env_rng_state(self.env, s['env_rng'])
        if not s['at_episode_boundary']:
            warnings.warn(f'checkpoint at step {self.t} was taken mid-episode; the episode is '
                          f'restarted, so the continuation is not bit-exact')
        obs, _ = self.env.reset()
        self.obs = np.asarray(obs, dtype=np.float32)
        self.ep_return, self.ep_len = 0.0, 0
        self.resumed_from = self.t
        return float(s['wall_time'])

    # --- evaluation / logging ------------------------------------------------------------
    def _policy(self):
        agent, rng = self.agent, np.random.default_rng(0)   # unused by deterministic act

        def fn(obs):
            return agent.act(obs, explore=False, rng=rng)
        return fn

    def evaluate(self) -> dict:
        c = self.config
        with torch.inference_mode():
            returns, lengths = evaluate_with_lengths(self._policy(), c.env, c.seed,
                                                     c.eval_episodes, env=self.eval_env)
        mean, std = float(returns.mean()), float(returns.std())
        row = self.run.log_eval(self.t, mean, std, c.eval_episodes,
                                updates=int(self.agent.updates),
                                return_min=float(returns.min()), return_max=float(returns.max()),
                                episode_returns=returns, episode_lengths=lengths)
        self.last_eval_step = self.t
        self.last_eval = {'step': self.t, 'return_mean': mean, 'return_std': std}
        return row

    def _priority_stats(self) -> dict:
        try:
            ps = self.buffer.priority_stats()
        except Exception:
            return {}
        out = {}
        for src, dst in (('mean', 'priority_mean'), ('max', 'priority_max'),
                         ('priority_mean', 'priority_mean'), ('priority_max', 'priority_max')):
            if isinstance(ps, dict) and src in ps and ps[src] is not None:
                out[dst] = float(ps[src])
        return out

    def _log_train(self, steps_per_s: float, updates_per_s: float) -> None:
        row = {'step': self.t, 'updates': int(self.agent.updates), 'episodes': self.episodes,
               'buffer_size': int(self.buffer.size),
               'steps_per_s': steps_per_s, 'updates_per_s': updates_per_s}
        row.update(self.window.episode_means())
        row.update(self.window.means())
        row.update(self._priority_stats())
        self.run.log_train(row)
        self.window = StatsWindow()

    # --- the loop ------------------------------------------------------------------------
    def _bar(self):
        if not self.progress or not sys.stderr.isatty():
            return None
        try:
            from tqdm import tqdm
        except ImportError:
            return None
        c = self.config
        return tqdm(total=c.steps, initial=self.t, unit='step', dynamic_ncols=True,
                    desc=f'{c.algo}/{c.buffer} {c.env}', smoothing=0.05, mininterval=0.5)

    def _bar_postfix(self, bar) -> None:
        if bar is not None and self.last_eval is not None:
            bar.set_postfix_str(f"eval {self.last_eval['return_mean']:.1f}"
                                f"@{self.last_eval['step']}", refresh=False)

    def train(self, interrupt_at: int | None = None) -> dict:
        """Run until ``config.steps``. ``interrupt_at`` (tests): stop like a kill after that
        many steps, with no final evaluation or checkpoint."""
        c = self.config
        env, buffer, agent, rng = self.env, self.buffer, self.agent, self.rng
        act_dim = self.spec.act_dim
        start_steps, bs, ups = c.start_steps, self.batch_size, c.updates_per_step
        score_on_insert = bool(getattr(self.strategy, 'score_on_insert', False))
        # entropy_rpe: store the behaviour log pi(a|s) (uniform warm-up: -|A| log 2)
        needs_log_prob = bool(getattr(self.strategy, 'needs_log_prob', False))
        warmup_log_prob = -act_dim * math.log(2.0)
        log_prob = None
        eval_every, ckpt_every = c.eval_every, c.checkpoint_every
        bar = self._bar()
        self._bar_postfix(bar)
        bar_pending = 0
        t_win, t_win_step, t_win_upd = time.perf_counter(), self.t, agent.updates
        interrupted = False
        if self.needs_reset and self.t < c.steps:
            o, _ = env.reset()
            self.obs = np.asarray(o, dtype=np.float32)
            self.needs_reset = False
        obs = self.obs
        if self.t == 0 and self.last_eval_step < 0:
            self.evaluate()        # the untrained policy: every curve starts at step 0
            self._bar_postfix(bar)
        try:
            while self.t < c.steps:
                if interrupt_at is not None and self.t >= interrupt_at:
                    interrupted = True
                    break
                t = self.t
                if t < start_steps:
                    action = rng.uniform(-1.0, 1.0, size=act_dim).astype(np.float32)
                    log_prob = warmup_log_prob if needs_log_prob else None
                elif needs_log_prob:
                    action, log_prob = agent.act(obs, explore=True, rng=rng, with_log_prob=True)
                else:
                    action = agent.act(obs, explore=True, rng=rng)
                next_obs, reward, terminated, truncated, _ = env.step(action)
                next_obs = np.asarray(next_obs, dtype=np.float32)
                idx = buffer.add(obs, action, float(reward), next_obs, bool(terminated),
                                 bool(truncated), log_prob=log_prob)
                if score_on_insert and t >= start_steps:
                    # RPE-PER's Algorithm 1: score the new transition with the current
                    # reward head instead of giving it the running max priority.
                    buffer.update_priorities(idx, agent.score(buffer.storage.get(idx)),
                                             buffer.inserts)
                self.ep_return += float(reward)
                self.ep_len += 1
                if t >= start_steps and buffer.size >= bs:
                    for _ in range(ups):
                        batch = buffer.sample(bs, rng)
                        res = agent.update(batch)
                        if res.priorities is not None:
                            buffer.update_priorities(res.indices, res.priorities,
                                                     res.generation)
                        self.window.add(res.stats)
                self.t = t = t + 1
                obs = next_obs
                if t % eval_every == 0:
                    self.evaluate()
                    self._bar_postfix(bar)
                if t % self.log_every == 0:
                    now = time.perf_counter()
                    dt = max(now - t_win, 1e-9)
                    self._log_train((t - t_win_step) / dt, (agent.updates - t_win_upd) / dt)
                    t_win, t_win_step, t_win_upd = now, t, agent.updates
                if ckpt_every > 0 and self.next_ckpt is not None and t >= self.next_ckpt:
                    self.ckpt_pending = True
                    self.next_ckpt = (t // ckpt_every + 1) * ckpt_every
                if terminated or truncated:
                    self.episodes += 1
                    self.window.end_episode(self.ep_return, self.ep_len)
                    self.ep_return, self.ep_len = 0.0, 0
                    if t >= c.steps:
                        # the run ends on an episode boundary: leave the env un-reset so
                        # the final checkpoint is an exact boundary one (extendable)
                        self.needs_reset = True
                    else:
                        if self.ckpt_pending:
                            self._save_checkpoint(at_boundary=True)
                            self.ckpt_pending = False
                        o, _ = env.reset()
                        obs = np.asarray(o, dtype=np.float32)
                self.obs = obs
                if bar is not None:
                    bar_pending += 1
                    if bar_pending >= 100:
                        bar.update(bar_pending)
                        bar_pending = 0
        except KeyboardInterrupt:
            interrupted = True
            print(f'\nrpe-train: interrupted at step {self.t}; `rpe-train --resume {self.out}` '
                  f'continues from the latest checkpoint', file=sys.stderr)
        finally:
            if bar is not None:
                bar.update(bar_pending)
                bar.close()
        if not interrupted:
            if self.last_eval_step != self.t:
                self.evaluate()
            if ckpt_every > 0 and self.last_ckpt_step != self.t:
                self._save_checkpoint(at_boundary=self.needs_reset)
        summary = self.summary(interrupted)
        if not interrupted:
            self.run.write_summary(summary)
        return summary

    def summary(self, interrupted: bool = False) -> dict:
        rows = self.run.eval_rows()
        rets = [r['return_mean'] for r in rows]
        wall = self.run.wall_time()
        return {
            'out_dir': str(self.out), 'algo': self.config.algo, 'buffer': self.config.buffer,
            'env': self.config.env, 'seed': self.config.seed,
            'steps': self.t, 'updates': int(self.agent.updates), 'episodes': self.episodes,
            'evaluations': len(rows),
            'final_return_mean': rets[-1] if rets else None,
            'final_return_std': rows[-1]['return_std'] if rows else None,
            'last10_return_mean': float(np.mean(rets[-10:])) if rets else None,
            'best_return_mean': max(rets) if rets else None,
            'wall_time': wall, 'interrupted': bool(interrupted),
            'resumed_from': self.resumed_from,
        }

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()
        self.run.close()


def train(config: TrainConfig, out_dir, resume: bool = False, progress: bool = True,
          threads: int | None = None, log_every: int = LOG_EVERY, interrupt_at: int | None = None,
          keep_checkpoints: int = 2) -> dict:
    """Train ``config`` into ``out_dir`` (see the module docstring); returns a summary dict."""
    trainer = Trainer(config, out_dir, resume=resume, progress=progress, threads=threads,
                      log_every=log_every, keep_checkpoints=keep_checkpoints)
    try:
        return trainer.train(interrupt_at=interrupt_at)
    finally:
        trainer.close()
