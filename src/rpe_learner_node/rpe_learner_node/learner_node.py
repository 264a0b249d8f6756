"""``ros2 run rpe_learner_node learner``: TD3/SAC + EMCN training from the replay service.

A thin adapter around ``rpe_core``'s agents:

- keeps ``requests_in_flight`` SampleBatch requests outstanding so that in steady
  state a batch is always waiting when an update finishes (one serial call costs
  ~6-16 ms here, pipelined the service gives ~550 batches/s);
- runs ``agent.update`` on each batch and sends the new priorities of the sampled rows
  on ``priority_updates`` (RPE for RPE-PER, TD errors for PER/LAP/LA3P, model errors
  for MaPER; the replay node discards those of overwritten slots);
- publishes the actor on ``policy`` every ``policy_period`` updates, and
  ``learner/stats`` + ``/diagnostics``;
- checkpoints every ``checkpoint_every`` env steps and on shutdown into ``out`` in
  rpe-train's layout (``OUT/checkpoints/step_<N>/``), and resumes from the latest one
  (``resume:=true``). The learner counts env steps by the replay's inserts: each batch
  carries its ``generation``, the inserts when it was drawn, so a checkpoint is written by
  the first update whose batch was drawn at or after each multiple of ``checkpoint_every``
  and is named by that count (rpe-train: the first episode end at or after it). The buffer
  lives in the replay node, so a learner restart loses no experience.

Parameters: ``rpe_graph.params.LEARNER``; ``config`` (a TrainConfig YAML) gives the
defaults of ``algo``, ``buffer``, ``env``, ``seed``, ``device`` and ``checkpoint_every``,
and those parameters override it.

Pipelining means a batch may be sampled before the priorities of the previous
``requests_in_flight - 1`` batches arrive: the price of never waiting on the service.
"""
from __future__ import annotations

import collections
import math
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
import torch
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rpe_core.transport import wire
from rpe_core.transport.auth import Authenticator
from rpe_core.training.checkpoint import load_checkpoint, non_finite_tensors, save_checkpoint
from rpe_core.config import TrainConfig, load_config
from rpe_core.envs import EnvSpec, env_options, get_env_spec
from rpe_core.replay.api import ROLE_SCORE, SampledBatch
from rpe_core.replay.strategies import make_strategy
from rpe_core.training.factory import make_agent
from rpe_core.training.rng import available_cores
from rpe_core.training.run_dir import KEEP_CHECKPOINTS, STACK_MODE
from rpe_core.training.threads import make_thread_policy
from rpe_interfaces.msg import PolicyParameters, PriorityUpdate, ReplayStats, TrainingStats
from rpe_interfaces.srv import SampleBatch
from rpe_graph import env_spec, graph, params
from rpe_graph.helpers import Waiting, diagnostic_array, diagnostic_status

from .replay_epoch import ReplayEpoch

# The config-backed parameters: parameter name -> key in TrainConfig.to_dict().
CONFIG_KEYS = {'algo': ('algo',), 'buffer': ('buffer',), 'env': ('env',), 'seed': ('seed',),
               'checkpoint_every': ('checkpoint_every',), 'device': ('agent', 'device')}


def load_train_config(path: str, overrides: dict | None = None) -> TrainConfig:
    """``load_config``; an override left unset ('' or None) keeps the file's value."""
    try:
        return load_config(path or None, {k: v for k, v in (overrides or {}).items()
                                          if v not in (None, '')})
    except (OSError, TypeError, ValueError) as exc:
        raise ValueError(f'parameter config: {path or "config"}: {exc}') from None


def recorded_env_spec(path: str, env_id: str):
    """The EnvSpec a run's config.yaml records (``meta.env_spec``, written by ``train`` and
    rpe-train) when it is the spec of ``env_id``; None otherwise. The learner then sizes
    its networks without making the env (a robot's, or one this process cannot build)."""
    if not path:
        return None
    import yaml
    try:
        with open(path, encoding='utf-8') as fh:
            d = (yaml.safe_load(fh) or {}).get('meta', {}).get('env_spec')
    except (OSError, AttributeError, yaml.YAMLError):
        return None
    if not isinstance(d, dict) or d.get('env_id') != env_id:
        return None
    try:
        return EnvSpec.from_dict(d)
    except ValueError as exc:
        raise ValueError(f'parameter config: {path}: meta.env_spec: {exc}') from None


class LearnerNode(Node):
    def __init__(self, **kwargs):
        super().__init__('learner', **kwargs)
        # ``config`` first: the config-backed parameters default to its values.
        file_config = load_train_config(
            params.declare(self, (params.LEARNER_CONFIG,), complete=False)['config'])
        d = file_config.to_dict()
        defaults = {name: (d[k[0]] if len(k) == 1 else d[k[0]][k[1]])
                    for name, k in CONFIG_KEYS.items()}
        p = params.declare(self, params.LEARNER[1:], defaults)
        p['config'] = self.get_parameter('config').value
        self.p = p
        self.config = load_train_config(p['config'], {
            '.'.join(key): p[name] for name, key in CONFIG_KEYS.items()})
        self.thread_policy = make_thread_policy(
            p['threads'], p['max_threads'] or available_cores())
        torch.manual_seed(self.config.seed)
        self.run_id = p['run_id']
        self.auth = Authenticator.from_key_file(p['key_file'], self.run_id,
                                                self.get_fully_qualified_name())
        spec, source = recorded_env_spec(p['config'], self.config.env), 'recorded in config'
        if spec is None:
            # No recorded spec: a sim's announced one, else the env made here.
            try:
                spec, source = env_spec.resolve_spec(
                    self, self.config.env, p['run_id'],
                    lambda: get_env_spec(self.config.env, **env_options(self.config)),
                    p['spec_wait'], p['spec_timeout'], self.auth)
            except ValueError as exc:
                raise ValueError(f'parameter env: {exc}') from None
        self.spec, self.spec_source = spec, source
        # The learner uses the learning half of the strategy only (priorities, losses);
        # its sampling state lives in the replay node.
        self.strategy = make_strategy(self.config.buffer, 1, **self.config.strategy_options())
        self.agent = make_agent(self.config, spec.obs_dim, spec.act_dim, self.strategy)
        self.batch_size = self.config.agent.batch_size
        self.policy_version = 0
        self.backoff_until = 0.0
        self.failed = collections.Counter()
        self.inflight: collections.deque = collections.deque()
        self.window: dict[str, list] = collections.defaultdict(list)
        self._rate_mark = (time.monotonic(), 0)
        self.last_generation = 0     # replay inserts when the last batch was drawn
        self.checkpoint_step = -1    # env steps of the last checkpoint written or loaded
        self.scored_on_insert = 0
        self.waiting = Waiting(self.get_logger(), warn_after=10.0)
        self.out = Path(p['out']) if p['out'] else None
        self.diverged = ''           # why updates stopped ('' = they did not)
        self.restores = 0
        if p['resume'] and self.out is not None:
            self.load_checkpoint()

        self.client = self.create_client(SampleBatch, graph.SAMPLE_BATCH)
        self.priority_pub = self.create_publisher(PriorityUpdate, graph.PRIORITY_UPDATES,
                                                  graph.PRIORITY_QOS)
        self.policy_pub = self.create_publisher(PolicyParameters, graph.POLICY,
                                                graph.LATCHED_QOS)
        self.stats_pub = self.create_publisher(TrainingStats, graph.LEARNER_STATS,
                                               graph.STATS_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, graph.DIAGNOSTICS,
                                              graph.STATS_QOS)
        self.create_timer(p['stats_period'], self.publish_stats)
        # A restarted replay never answers what its previous process was asked: its
        # statistics (a few a second, cheap) say when the process may have changed, its
        # signed flow confirms it (a keyed run).
        self.replay_epoch = ReplayEpoch(self, self.auth, self.on_replay_restart)
        self.create_subscription(ReplayStats, graph.REPLAY_STATS, self.replay_epoch.on_stats,
                                 graph.STATS_QOS)
        self.publish_policy()
        self.get_logger().info(
            f'{self.config.algo} + {self.config.buffer} on {self.config.env} '
            f'(obs {spec.obs_dim}, act {spec.act_dim}: the spec {source}), '
            f'batch {self.batch_size}, '
            f'{p["requests_in_flight"]} requests in flight, resumed at '
            f'{self.agent.updates} updates')

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self) -> None:
        """OUT/checkpoints/step_<N>/ in rpe-train's layout (``rpe_core.training.checkpoint``), N the
        env steps: the replay inserts when the last batch was drawn. The buffer itself is
        the replay node's (OUT/checkpoints/replay.npz), so step_<N>/ holds no buffer.npz."""
        if self.out is None or self.diverged or not self.weights_finite('checkpoint'):
            return   # never checkpoint non-finite weights
        state = {'mode': STACK_MODE, 'config': self.config.to_dict(),
                 'updates': int(self.agent.updates), 'policy_version': self.policy_version}
        save_checkpoint(self.out, self.last_generation, self.agent.state_dict(), None, state,
                        keep=KEEP_CHECKPOINTS)
        self.checkpoint_step = self.last_generation

    def load_checkpoint(self) -> None:
        try:
            ckpt = load_checkpoint(self.out)
        except FileNotFoundError:
            self.get_logger().info(f'no checkpoint in {self.out}: starting fresh')
            return
        self.agent.load_state_dict(ckpt.agent_state)
        self.policy_version = int(ckpt.state.get('policy_version', 0))
        self.last_generation = self.checkpoint_step = ckpt.step
        self.get_logger().info(f'resumed from {ckpt.path}: step {ckpt.step}, '
                               f'{self.agent.updates} updates, policy v{self.policy_version}')

    # ------------------------------------------------------------------ graph I/O
    # ------------------------------------------------------------------ divergence
    def weights_finite(self, before: str) -> bool:
        """True when every weight is finite; else the divergence is handled, False."""
        bad = non_finite_tensors(self.agent.state_dict())
        if bad:
            self.on_divergence(f'non-finite weights before the {before} ({", ".join(bad[:3])})')
        return not bad

    def on_divergence(self, what: str) -> None:
        """Stop updating on a non-finite loss or weight: restore the last good checkpoint
        (on_divergence:=restore, at most max_restores times), else exit with
        graph.EXIT_DIVERGED, publishing and checkpointing nothing more."""
        self.get_logger().error(f'update {self.agent.updates}: {what}: updates stopped')
        if self.p['on_divergence'] == 'restore' and self.out is not None and \
                self.restores < self.p['max_restores']:
            self.restores += 1
            version = self.policy_version
            self.checkpoint_step = -1   # set again by a checkpoint loaded
            try:
                self.load_checkpoint()
            except ValueError as exc:   # no intact checkpoint
                self.get_logger().error(f'no checkpoint to restore: {exc}')
            else:
                if self.checkpoint_step >= 0:
                    self.policy_version = max(version, self.policy_version)   # stays newer
                    self.get_logger().error(
                        f'restored the last good checkpoint (step {self.checkpoint_step}, '
                        f'restore {self.restores} of {self.p["max_restores"]})')
                    return
        self.diverged = what
        raise SystemExit(graph.EXIT_DIVERGED)

    def publish_policy(self) -> None:
        if self.diverged or not self.weights_finite('policy publication'):
            return   # never publish non-finite weights
        self.policy_version += 1
        msg = PolicyParameters()
        msg.header.stamp = self.get_clock().now().to_msg()
        wire.fill_policy(msg, self.agent.policy_parameters(self.policy_version),
                         env_id=self.config.env, updates=self.agent.updates,
                         run_id=self.run_id)
        graph.publish_sealed(self.policy_pub, msg, self.auth)

    def on_replay_restart(self) -> None:
        if self.inflight:
            self.get_logger().warning(f'the replay restarted: {len(self.inflight)} requests '
                                      'to its previous process dropped')
        while self.inflight:
            self.client.remove_pending_request(self.inflight.popleft()[0])
            self.failed['replay_restarted'] += 1

    def request(self) -> None:
        req = SampleBatch.Request()
        req.batch_size = self.batch_size
        req.actor_batch_size = self.batch_size
        future = self.client.call_async(self.auth.sign(req))
        future.request = req   # its answer must be bound to it (a keyed run)
        self.inflight.append((future, time.monotonic()))

    def train_on(self, response) -> None:
        try:
            batch = wire.read_sample_response(response)
        except ValueError as exc:
            self.failed[getattr(exc, 'reason', 'invalid')] += 1
            self.get_logger().warning(f'bad batch ignored: {exc}', throttle_duration_sec=2.0)
            return
        batch, to_score = split_rows_to_score(batch)
        t0 = time.perf_counter()
        result = self.agent.update(batch)
        self.thread_policy.updated(time.perf_counter() - t0)
        poison = self.p['debug_poison_update']
        if poison and self.agent.updates == poison:
            with torch.no_grad():
                next(self.agent.actor.parameters()).fill_(float('nan'))
        # NaN marks a statistic not computed in this update (TD3's delayed actor), so: the
        # critic's loss (every update) must be finite, and no statistic may be infinite.
        # A non-finite gradient shows in the next loss or in the weights, which are
        # checked before every publication and checkpoint.
        stats = {k: float(v) for k, v in result.stats.items()}
        bad = sorted(k for k, v in stats.items() if math.isinf(v) or
                     (k == 'critic_loss' and not math.isfinite(v)))
        if bad:
            self.on_divergence(f'non-finite {", ".join(f"{k}={stats[k]}" for k in bad)}')
            return
        self.last_generation = batch.generation
        indices, priorities = result.indices, result.priorities
        if to_score is not None:
            # Algorithm 1: the rows stored since the last batch, scored with the critic's
            # reward head (the replay has no critic).
            scores = self.agent.score(to_score.data)
            self.scored_on_insert += len(scores)
            if priorities is None:
                indices, priorities = to_score.indices, scores
            else:
                indices = np.concatenate([indices, to_score.indices])
                priorities = np.concatenate([priorities, scores])
        if priorities is not None:
            msg = PriorityUpdate()
            msg.header.stamp = self.get_clock().now().to_msg()
            wire.fill_priority_update(msg, strategy=self.config.buffer,
                                      generation=result.generation, indices=indices,
                                      priorities=priorities, run_id=self.run_id)
            graph.publish_sealed(self.priority_pub, msg, self.auth)
        for key, value in result.stats.items():
            self.window[key].append(float(value))
        if self.agent.updates % self.p['policy_period'] == 0:
            self.publish_policy()
        every = self.p['checkpoint_every']   # env steps, as in rpe-train
        if every and batch.generation // every > max(self.checkpoint_step, 0) // every:
            self.save_checkpoint()

    def publish_stats(self) -> None:
        now = time.monotonic()
        t0, u0 = self._rate_mark
        self._rate_mark = (now, self.agent.updates)

        def mean(key):
            values = [v for v in self.window.get(key, []) if math.isfinite(v)]
            return float(np.mean(values)) if values else float('nan')

        msg = TrainingStats()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.algorithm, msg.strategy = self.config.algo, self.config.buffer
        msg.updates = self.agent.updates
        msg.env_steps = self.last_generation   # replay inserts when the last batch was drawn
        msg.policy_version = self.policy_version
        msg.critic_loss, msg.actor_loss = mean('critic_loss'), mean('actor_loss')
        msg.q_loss, msg.reward_loss = mean('q_loss'), mean('reward_loss')
        msg.state_loss, msg.q_mean = mean('state_loss'), mean('q_mean')
        msg.rpe_mean, msg.td_abs_mean = mean('rpe_mean'), mean('td_abs_mean')
        msg.xi2, msg.xi3 = mean('xi2'), mean('xi3')
        msg.entropy_alpha = mean('alpha')
        msg.updates_per_s = (self.agent.updates - u0) / max(now - t0, 1e-6)
        msg.requests_in_flight = len(self.inflight)
        msg.failed_requests = sum(self.failed.values())
        msg.waiting_for = self.waiting.what
        msg.unauthenticated_messages = self.auth.unauthenticated
        self.window.clear()
        self.stats_pub.publish(msg)

        values = {'updates': msg.updates, 'updates_per_s': f'{msg.updates_per_s:.1f}',
                  'policy_version': msg.policy_version, 'critic_loss': msg.critic_loss,
                  'scored_on_insert': self.scored_on_insert,
                  # torch threads now, and how the adaptive count has spent the updates
                  'threads': self.thread_policy.threads,
                  'threads_mode': self.thread_policy.use.mode,
                  'updates_at_threads': self.thread_policy.use.to_dict()['updates_at']}
        values.update({f'failed[{k}]': v for k, v in sorted(self.failed.items())})
        status = diagnostic_status(f'{self.get_name()}: learner', self.get_fully_qualified_name(),
                                   DiagnosticStatus.OK,
                                   'training' if msg.updates_per_s > 0 else
                                   f'waiting for {self.waiting.what or "batches"}', values)
        self.diag_pub.publish(diagnostic_array(msg.header.stamp, status))

    # ------------------------------------------------------------------ main loop
    def run(self, executor) -> None:
        max_updates = int(self.p['max_updates'])
        depth = max(1, int(self.p['requests_in_flight']))
        timeout_s = float(self.p['request_timeout'])
        while rclpy.ok():
            if max_updates and self.agent.updates >= max_updates:
                break
            now = time.monotonic()
            if not self.waiting.for_service(
                    self.client, f'the {graph.SAMPLE_BATCH} service (no replay node answers)'):
                # The replay is gone: what it was asked will never be answered.
                while self.inflight:
                    self.client.remove_pending_request(self.inflight.popleft()[0])
                    self.failed['replay_gone'] += 1
                executor.spin_once(timeout_sec=0.05)
                continue
            if now >= self.backoff_until:
                while len(self.inflight) < depth:
                    self.request()
            # Let rclpy deliver responses (and flow/timer callbacks) without blocking
            # when a batch is already waiting.
            head_done = bool(self.inflight) and self.inflight[0][0].done()
            if head_done:
                timeout = 0.0
            elif self.inflight and now >= self.backoff_until:
                timeout = 0.05   # returns as soon as a response arrives: no polling
            else:
                timeout = 0.002  # backing off: come back to send the retry
            executor.spin_once(timeout_sec=timeout)
            if self.inflight and not self.inflight[0][0].done() and \
                    time.monotonic() - self.inflight[0][1] > timeout_s:
                # A replay that died and came back before it was seen gone never answers
                # this: drop the request (a stopped one that answers later is ignored).
                future, _ = self.inflight.popleft()
                self.client.remove_pending_request(future)
                self.failed['timeout'] += 1
                self.waiting.update(f'answers from the replay ({graph.SAMPLE_BATCH} unanswered '
                                    f'for {timeout_s:.0f} s)')
                continue
            while self.inflight and self.inflight[0][0].done():
                future = self.inflight.popleft()[0]
                response = future.result()
                if response is None:
                    continue
                if self.auth.check_response(response, future.request) is not None:
                    self.failed['unauthenticated'] += 1   # not the run's replay: unused
                    continue
                if response.status == SampleBatch.Response.OK:
                    self.waiting.update('')
                    self.train_on(response)
                    break  # one update, then refill the pipeline
                self.failed[_STATUS.get(response.status, 'error')] += 1
                if response.status in (SampleBatch.Response.RATE_LIMITED,
                                       SampleBatch.Response.NOT_READY):
                    # The limiter frees a batch per insert: retry soon. (No flow
                    # subscription here: its callbacks would cost the update loop more.)
                    self.waiting.update(f'the replay: {response.message}'
                                        if response.status == SampleBatch.Response.NOT_READY else
                                        'sim steps (the replay holds sampling back to keep the '
                                        'sample-to-insert ratio)')
                    self.backoff_until = time.monotonic() + 0.002
                else:
                    self.get_logger().warning(f'sample request failed: {response.message}',
                                              throttle_duration_sec=2.0)
                    self.backoff_until = time.monotonic() + 0.2
        if rclpy.ok():
            self.publish_policy()
            self.get_logger().info(f'stopped after {self.agent.updates} updates')


def split_rows_to_score(batch: SampledBatch):
    """(the training rows, the ROLE_SCORE rows or None) of a sampled batch."""
    score = batch.roles == ROLE_SCORE
    if not score.any():
        return batch, None

    def part(mask):
        return SampledBatch(
            data=batch.data.take(mask),
            indices=batch.indices[mask], weights=batch.weights[mask], roles=batch.roles[mask],
            generation=batch.generation)
    return part(~score), part(score)


_STATUS = {SampleBatch.Response.NOT_READY: 'not_ready', SampleBatch.Response.BAD_SIZE: 'bad_size',
           SampleBatch.Response.RATE_LIMITED: 'rate_limited',
           SampleBatch.Response.INTERNAL_ERROR: 'internal_error',
           SampleBatch.Response.UNAUTHENTICATED: 'unauthenticated'}


def _run(node: LearnerNode, executor) -> None:
    node.run(executor)
    if node.p['max_updates']:
        # Stay on the graph so the final policy stays latched, until shut down.
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)


def main(args=None) -> int:
    # Checkpoint on every exit: SIGINT, SIGTERM, max_updates.
    return graph.run_node('learner', LearnerNode, run=_run,
                          on_exit=LearnerNode.save_checkpoint, args=args)


if __name__ == '__main__':
    sys.exit(main())
