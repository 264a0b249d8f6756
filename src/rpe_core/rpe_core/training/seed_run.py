"""One seed's run: its env, replay buffer, RNG, episode, evaluation and checkpoint
bookkeeping, and its run directory. ``loop.train_runs`` steps S >= 1 of them in lockstep.

The phases of one environment step, as the loop calls them:
    ``warmup_action`` (or the learner acts) -> ``store`` -> (learner scores) ->
    ``ready_to_learn`` -> ``sample`` / ``record`` -> ``advance`` -> ``evaluate`` /
    ``log_train`` on their steps -> ``end_step`` (checkpoint at an episode end, reset);
and once at the end ``finish``.
"""
from __future__ import annotations

import random
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from .. import __version__
from .checkpoint import load_checkpoint, save_checkpoint, set_torch_rng_state
from ..config import TrainConfig
from ..disk import DiskError, is_disk_error
from ..provenance import provenance
from ..agents.torchscript import NORMALIZATION_KEY
from ..obs_normalization import observation_stats
from ..envs import (EVAL_SEED_OFFSET, env_options, env_spec, eval_mode,
                    evaluate_with_lengths, get_env_rng_state, has_safety_layer,
                    make_train_and_eval_envs, safety_counters, set_env_rng_state)
from ..replay.strategies import option_sources
from ..transport.collector import AgentPolicy, Collector, EpisodeEnd
from .run_dir import (KEEP_CHECKPOINTS, LOG_EVERY, STACK_MODE, RunDir, check_new_run,
                      safety_totals, train_columns)
from .factory import make_components
from .rng import (available_cores, default_threads, generator_state, python_rng_state,
                  set_python_rng_state, setup_determinism)
from .threads import make_thread_policy
from .stats import StatsWindow

RESUMABLE_OVERRIDES = ('steps',)   # config fields that --resume may change


class SeedRun:
    """State of one seed's training run (see the module docstring)."""

    def __init__(self, config: TrainConfig, out_dir, resume: bool = False,
                 progress: bool = True, threads: int | None = None, log_every: int = LOG_EVERY,
                 keep_checkpoints: int = KEEP_CHECKPOINTS, seed_batch: list | None = None):
        config.validate()
        self.config = config
        self.out = Path(out_dir)
        self.progress = progress
        self.log_every = int(log_every)
        self.keep = int(keep_checkpoints)
        # the seeds trained together with this one (rpe-train --seeds), None: alone
        self.seed_batch = None if seed_batch is None else list(seed_batch)
        # --threads N pins torch's thread count; unset, it adapts (threads.py), one policy
        # per process: the loop uses the first run's
        self.thread_policy = make_thread_policy(
            default_threads() if threads is None else threads, available_cores())
        setup_determinism(self.thread_policy.threads)
        self.threads = 'auto' if self.thread_policy.use.mode == 'auto' else torch.get_num_threads()
        self.thread_use = None       # summary.json's ``threads``, once the loop has run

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
        # One robot (a ros: env) is evaluated on itself; the training episode it was in is
        # then over and a new one starts (after_evaluation).
        self.env, self.eval_env, self.shared_eval_env = make_train_and_eval_envs(
            c.env, c.seed, normalize_observation=c.normalize_observation, **env_options(c))
        # the running observation statistics (normalize_observation), or None
        self.obs_stats = observation_stats(self.env)
        self.spec = env_spec(self.env)
        self.strategy, self.buffer, self.agent = make_components(c, self.spec.obs_dim,
                                                                 self.spec.act_dim)
        self.batch_size = int(c.agent.batch_size)
        # entropy_rpe stores log pi(a|s); the warm-up's is the collector's (its band)
        self.stores_log_prob = bool(self.strategy.needs_log_prob)
        self.t = 0
        self.episodes = 0            # episodes ended and counted in the stats window
        self.last_eval_step = -1
        self.last_eval = None
        self.window = StatsWindow()
        self.next_ckpt = c.checkpoint_every if c.checkpoint_every > 0 else None
        self.ckpt_pending = False
        self.last_ckpt_step = -1
        self.resumed_from = None
        # The env's stepping and episodes: the core collector (resets the env with the
        # seed now, and after an episode's end at the start of the next step). The loop
        # acts for it (one learner for every seed), from this seed's Generator.
        policy = AgentPolicy(self.agent, with_log_prob=self.strategy.needs_log_prob)
        self.collector = Collector(self.env, policy, seed=c.seed, start_steps=c.start_steps,
                                   rng=self.rng)
        self.ended: EpisodeEnd | None = None   # the episode the last step ended, if any
        wall_offset = self._restore(ckpt) if ckpt is not None else 0.0
        # the run directory is touched only once everything above succeeded
        # resuming without a checkpoint starts over: no logged row survives (-1)
        # an env with a safety layer (a ros: robot) logs its counters in train.csv too,
        # counting on from the last row a resumed run kept (its env starts them at 0)
        self.safety_envs = [e for e in (self.env, self.eval_env) if has_safety_layer(e)]
        if self.shared_eval_env:
            self.safety_envs = self.safety_envs[:1]
        self.run = RunDir(self.out, resume_step=(ckpt.step if ckpt else -1) if resume else None,
                          train_columns=train_columns(bool(self.safety_envs)))
        self.safety_before = safety_totals(self.run.train_rows())
        self.run.set_wall_offset(wall_offset)
        self.run.write_config(self.resolved_config())

    # --- config / checkpoints ------------------------------------------------------------
    def resolved_config(self) -> dict:
        d = self.config.to_dict()
        # the options this strategy takes, at their effective values
        strat_opts = {name: value for name, (value, _) in option_sources(self.strategy).items()}
        d['meta'] = {
            'rpe_core_version': __version__,
            'torch_version': torch.__version__,
            'numpy_version': np.__version__,
            'env_spec': self.spec.to_dict(),
            'device': str(self.agent.device),
            'precision': self.agent.precision,        # agent.precision resolved (auto)
            'torch_threads': self.threads,
            'eval_seed': self.config.seed + EVAL_SEED_OFFSET,
            'log_every': self.log_every,
            'strategy_class': type(self.strategy).__name__,
            'strategy_options': strat_opts,
            'learning_starts': 'after storing transition t >= start_steps with '
                               'buffer.size >= agent.batch_size',
        }
        if self.seed_batch is not None:
            d['meta']['seed_batch'] = list(self.seed_batch)
        d['meta']['provenance'] = provenance(self.threads, self.seed_batch)
        d['sources'] = self.config.sources()    # every effective choice and its source
        return d

    def save_checkpoint(self, at_boundary: bool) -> None:
        """Checkpoint this seed (its agent must hold the learner's current state)."""
        state = {
            'at_episode_boundary': bool(at_boundary),
            'config': self.config.to_dict(),
            't': self.t, 'episodes': self.episodes,
            'ep_return': self.collector.ep_return, 'ep_len': self.collector.ep_len,
            'obs': None if at_boundary else self.collector.obs.tolist(),
            'rng': generator_state(self.rng),
            'python_rng': python_rng_state(),
            'env_rng': get_env_rng_state(self.env),
            'window': self.window.state(),
            'last_eval_step': self.last_eval_step,
            'last_eval': self.last_eval,
            'next_ckpt': self.next_ckpt, 'ckpt_pending': self.ckpt_pending,
            'wall_time': self.run.wall_time(),
            'buffer_inserts': int(self.buffer.inserts),
        }
        if self.obs_stats is not None:   # exact, to resume; and the form exports read
            state['observation_stats'] = self.obs_stats.state()
            state[NORMALIZATION_KEY] = self.obs_stats.export()
        save_checkpoint(self.out, self.t, self.agent.state_dict(), self.buffer, state,
                        keep=self.keep)
        self.last_ckpt_step = self.t

    def _restore(self, ckpt) -> float:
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
        if self.obs_stats is not None:
            self.obs_stats.load_state(s['observation_stats'])
        if not s['at_episode_boundary']:
            warnings.warn(f'checkpoint at step {self.t} was taken mid-episode; the episode is '
                          f'restarted, so the continuation is not bit-exact')
        self.collector.steps = self.t
        self.collector.begin_episode()
        self.resumed_from = self.t
        return float(s['wall_time'])

    # --- evaluation / logging ------------------------------------------------------------
    def _policy(self):
        agent, rng = self.agent, np.random.default_rng(0)   # unused by deterministic act

        def fn(obs):
            return agent.act(obs, explore=False, rng=rng)
        return fn

    def evaluate(self) -> dict:
        """Evaluate this seed's agent (it must hold the learner's current state)."""
        c = self.config
        with torch.inference_mode(), self._frozen_observation_stats():
            returns, lengths = evaluate_with_lengths(self._policy(), c.env, c.seed,
                                                     c.eval_episodes, env=self.eval_env)
        mean, std = float(returns.mean()), float(returns.std())
        row = self.run.log_eval(self.t, mean, std, c.eval_episodes,
                                updates=int(self.agent.updates),
                                return_min=float(returns.min()), return_max=float(returns.max()),
                                episode_returns=returns, episode_lengths=lengths,
                                eval_mode=eval_mode(self.shared_eval_env))
        self.last_eval_step = self.t
        self.last_eval = {'step': self.t, 'return_mean': mean, 'return_std': std}
        self.after_evaluation()
        return row

    def _frozen_observation_stats(self):
        from contextlib import nullcontext
        return nullcontext() if self.obs_stats is None else self.obs_stats.frozen()

    def after_evaluation(self) -> None:
        """A shared eval env (one robot) moved: the training episode it was in ends here
        (its transitions stay as stored; none spans the evaluation) and a new one starts.
        An episode that ended with the last step is left to ``end_step``."""
        if not self.shared_eval_env or self.ended is not None or self.t >= self.config.steps:
            return
        end = self.collector.cut_episode()
        if end is not None:
            self.episodes += 1
            self.window.end_episode(end.episode_return, end.length)

    def priority_stats(self) -> dict:
        ps = self.buffer.priority_stats()
        return {'priority_mean': ps['mean'], 'priority_max': ps['max']}

    def safety_totals(self) -> dict[str, int]:
        """The env's safety counters since the run began ({} without a safety layer)."""
        totals = {}
        for env in self.safety_envs:
            for key, count in safety_counters(env).items():
                totals[key] = totals.get(key, self.safety_before[key]) + count
        return totals

    def log_train(self, steps_per_s: float, updates_per_s: float) -> None:
        row = {'step': self.t, 'updates': int(self.agent.updates), 'episodes': self.episodes,
               'buffer_size': int(self.buffer.size),
               'steps_per_s': steps_per_s, 'updates_per_s': updates_per_s}
        row.update(self.window.episode_means())
        row.update(self.window.means())
        row.update(self.priority_stats())
        row.update(self.safety_totals())
        self.run.log_train(row)
        self.window = StatsWindow()

    # --- the phases of one step ----------------------------------------------------------
    @property
    def obs(self) -> np.ndarray:
        """The observation the next step acts on (the env is reset first after an
        episode's end)."""
        return self.collector.observation()

    @property
    def needs_reset(self) -> bool:
        """An episode ended and the env's reset is still due (an exact boundary)."""
        return self.collector.needs_reset

    def warmup_action(self) -> tuple[np.ndarray, float | None]:
        """A uniform random action in the env's warm-up band (all of [-1, 1]^A unless a
        robot declares one) from this seed's Generator (the collector's warm-up), and its log-prob (None unless the strategy stores them)."""
        action, log_prob = self.collector.act()   # within the env's warm-up band
        return action, (log_prob if self.stores_log_prob else None)

    def store(self, action, log_prob=None) -> int:
        """Step the env with ``action`` and store the transition; returns its buffer slot."""
        step, self.ended = self.collector.step(
            action, float('nan') if log_prob is None else log_prob)
        return self.buffer.add(step.obs, step.action, step.reward, step.next_obs, step.terminated,
                               step.truncated, log_prob=log_prob)

    def ready_to_learn(self) -> bool:
        """Learning starts with transition t >= start_steps once a batch can be sampled."""
        return self.t >= self.config.start_steps and self.buffer.size >= self.batch_size

    def sample(self):
        return self.buffer.sample(self.batch_size, self.rng)

    def record(self, result) -> None:
        """An update's result: the new priorities back into the buffer, its stats kept."""
        if result.priorities is not None:
            self.buffer.update_priorities(result.indices, result.priorities, result.generation)
        self.window.add(result.stats)

    def advance(self) -> int:
        self.t += 1
        return self.t

    def end_step(self, export) -> None:
        """After step t: mark a checkpoint due, and at an episode's end checkpoint (calling
        ``export()`` first, so the agent holds the learner's state) and reset the env."""
        t, ckpt_every = self.t, self.config.checkpoint_every
        if ckpt_every > 0 and self.next_ckpt is not None and t >= self.next_ckpt:
            self.ckpt_pending = True
            self.next_ckpt = (t // ckpt_every + 1) * ckpt_every
        end, self.ended = self.ended, None
        if end is None:
            return
        self.episodes += 1
        self.window.end_episode(end.episode_return, end.length)
        if t >= self.config.steps:
            # the run ends on an episode boundary: the env stays un-reset so the final
            # checkpoint is an exact boundary one (extendable)
            return
        if self.ckpt_pending:
            export()
            self.save_checkpoint(at_boundary=True)
            self.ckpt_pending = False

    def finish(self, interrupted: bool) -> dict:
        """The final evaluation and checkpoint (unless interrupted) and the summary."""
        if not interrupted:
            if self.last_eval_step != self.t:
                self.evaluate()
            if self.config.checkpoint_every > 0 and self.last_ckpt_step != self.t:
                self.save_checkpoint(at_boundary=self.needs_reset)
        summary = self.summary(interrupted)
        if not interrupted:
            self.run.write_summary(summary)
        return summary

    def write_failure_summary(self, error: str) -> bool:
        """summary.json for a run stopped by ``error`` (one line, as ``train``'s
        ``error``), where the disk still allows it; False, said on stderr, when it does
        not."""
        try:
            self.run.write_summary({**self.summary(interrupted=True), 'error': error})
        except OSError as exc:
            if not is_disk_error(exc):
                raise
            print(f'rpe-train: summary.json not written either: {DiskError.of(exc).line()}',
                  file=sys.stderr)
            return False
        return True

    def summary(self, interrupted: bool = False) -> dict:
        rows = self.run.eval_rows()
        rets = [r['return_mean'] for r in rows]
        wall = self.run.wall_time()
        s = {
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
        if self.safety_envs:         # a ros: robot's safety layer, as train.csv's columns
            s['safety'] = self.safety_totals()
        if self.seed_batch is not None:
            s['seed_batch'] = list(self.seed_batch)
        s['provenance'] = provenance(self.threads, self.seed_batch)
        if self.thread_use is not None:
            s['threads'] = self.thread_use
        return s

    def close(self) -> None:
        self.env.close()
        if not self.shared_eval_env:
            self.eval_env.close()
        self.run.close()
