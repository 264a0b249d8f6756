"""``ros2 run rpe_replay_node replay``: the replay buffer of the graph.

A thin adapter around ``rpe_core.replay.ReplayBuffer``:

- subscribes to ``transitions`` and stores them (bad messages are rejected, logged,
  counted; the node keeps running);
- serves ``sample_batch`` (rpe_interfaces/srv/SampleBatch) with clear error codes;
- applies ``priority_updates`` (stale generations and bad indices discarded, counted);
- keeps the sample-to-insert ratio with ``SampleToInsertRatio`` and publishes the
  limiter state on ``replay/flow`` for the sims (back-pressure) and the learner;
- publishes ``replay/stats`` and ``/diagnostics``.

All callbacks run on one single-threaded executor, so the buffer needs no lock.
"""
from __future__ import annotations

import collections
import sys
import time

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rpe_core import wire
from rpe_core.envs import get_env_spec
from rpe_core.replay.api import TransitionBatch
from rpe_core.replay.buffer import ReplayBuffer
from rpe_core.replay.rate_limiter import SampleToInsertRatio
from rpe_core.replay.strategies import STRATEGY_NAMES
from rpe_interfaces.msg import FlowControl, PriorityUpdate, ReplayStats, Transitions
from rpe_interfaces.srv import SampleBatch

from rpe_replay_node import graph

Response = SampleBatch.Response
_FIELDS = ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated')
FLOW_EVERY = 4   # batches between flow messages in steady state


class ReplayNode(Node):
    def __init__(self, **kwargs):
        super().__init__('replay', **kwargs)
        p = self._declare_parameters()
        self.env_id: str = p['env_id']
        self.strategy_name: str = p['strategy']
        if self.strategy_name not in STRATEGY_NAMES:
            raise ValueError(f'strategy must be one of {STRATEGY_NAMES}, got '
                             f'{self.strategy_name!r}')
        options = yaml.safe_load(p['strategy_options']) or {}
        if not isinstance(options, dict):
            raise ValueError(f'strategy_options must be a YAML mapping, got {options!r}')
        self.strategy_options = options
        self.capacity = p['capacity']
        self.max_batch_size = p['max_batch_size']
        self.rng = np.random.default_rng(p['seed'])
        self.limiter = SampleToInsertRatio(p['samples_per_insert'], p['min_size_to_sample'],
                                           p['error_buffer'])
        self.buffer: ReplayBuffer | None = None
        obs_dim, act_dim = p['obs_dim'], p['act_dim']
        if (obs_dim <= 0 or act_dim <= 0) and self.env_id:
            spec = get_env_spec(self.env_id)   # ValueError for unknown / discrete ids
            obs_dim, act_dim = spec.obs_dim, spec.act_dim
        if obs_dim > 0 and act_dim > 0:
            self._create_buffer(obs_dim, act_dim)

        self.batches_served = 0
        self.sampled_rows = 0
        self.rejections: collections.Counter = collections.Counter()
        self.rejected_transitions = 0
        self.rejected_requests = 0
        self.rate_limited_requests = 0
        self.stale_updates = 0
        self.rejected_updates = 0
        self.last_rejection = ''
        self.sim_inserts: collections.Counter = collections.Counter()
        self.staged: collections.deque[TransitionBatch] = collections.deque()
        self.staged_count = 0
        self._rate_mark = (time.monotonic(), 0, 0)
        self._last_flow = None

        self.flow_pub = self.create_publisher(FlowControl, graph.FLOW, graph.LATCHED_QOS)
        self.stats_pub = self.create_publisher(ReplayStats, graph.REPLAY_STATS, graph.STATS_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, graph.DIAGNOSTICS, graph.STATS_QOS)
        self.create_subscription(Transitions, graph.TRANSITIONS, self.on_transitions,
                                 graph.TRANSITIONS_QOS)
        self.create_subscription(PriorityUpdate, graph.PRIORITY_UPDATES,
                                 self.on_priority_update, graph.PRIORITY_QOS)
        self.create_service(SampleBatch, graph.SAMPLE_BATCH, self.on_sample)
        self.create_timer(p['stats_period'], self.publish_stats)

        self.buffer_file = p['buffer_file']
        if self.buffer_file:
            self.load_buffer()
        if p['preload_bag']:
            self._preload(p['preload_bag'])
        self.publish_flow(force=True)
        self.get_logger().info(
            f'replay ready: strategy={self.strategy_name} capacity={self.capacity} '
            f'samples_per_insert={self.limiter.samples_per_insert} '
            f'min_size_to_sample={self.limiter.min_size_to_sample} '
            f'error_buffer={self.limiter.error_buffer}')

    def _declare_parameters(self) -> dict:
        defaults = {
            'env_id': '',                # '' = accept any env id (dims from first message)
            'obs_dim': 0, 'act_dim': 0,  # 0 = from env_id, else from the first message
            'capacity': 1_000_000,       # [paper][TD3] 1M transitions
            'strategy': 'rpe',           # uniform | per | lap | la3p | maper | rpe
            'strategy_options': '{}',    # YAML mapping passed to make_strategy
            'seed': 0,
            'min_size_to_sample': 10_000,  # = the random warm-up (TrainConfig.start_steps)
            'samples_per_insert': 1.0,   # [paper] one update per env step; 0 = no limit
            'error_buffer': 10.0,        # allowed |credit| of the limiter, in batches
            'max_batch_size': 8192,
            'stats_period': 1.0,
            'preload_bag': '',           # rosbag2 directory to load before serving
            'buffer_file': '',           # .npz: loaded at start if present, saved at shutdown
        }
        return {q.name: q.value for q in self.declare_parameters('', list(defaults.items()))}

    def _create_buffer(self, obs_dim: int, act_dim: int) -> None:
        self.buffer = ReplayBuffer(self.capacity, obs_dim, act_dim, self.strategy_name,
                                   **self.strategy_options)
        self.get_logger().info(f'buffer: obs_dim={obs_dim} act_dim={act_dim} '
                               f'({self.buffer.nbytes / 2**20:.0f} MiB preallocated)')

    def _preload(self, bag: str) -> None:
        from rpe_replay_node.bags import load_transitions

        try:
            arrays, priorities, report = load_transitions(
                bag, obs_dim=self.buffer.storage.obs_dim if self.buffer else None,
                act_dim=self.buffer.storage.act_dim if self.buffer else None,
                env_id=self.env_id or None)
        except (OSError, ValueError) as exc:
            self.get_logger().error(f'preload_bag {bag!r} not loaded: {exc}')
            self._reject('preload_failed', str(exc), 'transitions', count=0)
            return
        if self.buffer is None and len(arrays.reward):
            self._create_buffer(arrays.obs.shape[1], arrays.action.shape[1])
        if len(arrays.reward):
            indices = self.buffer.add(arrays.obs, arrays.action, arrays.reward,
                                      arrays.next_obs, arrays.terminated, arrays.truncated)
            if priorities is not None and self.buffer.strategy.prioritised:
                self.buffer.update_priorities(indices, priorities[-len(indices):],
                                              self.buffer.inserts)
        self.get_logger().info(f'preloaded {len(arrays.reward)} transitions from {bag} '
                               f'(skipped {report.skipped}: {dict(report.reasons)})')

    # ------------------------------------------------------------------ persistence
    def load_buffer(self) -> None:
        import os
        if not os.path.exists(self.buffer_file):
            return
        if self.buffer is None:
            with np.load(self.buffer_file, allow_pickle=False) as f:
                obs_dim, act_dim = int(f['obs_dim']), int(f['act_dim'])
            self._create_buffer(obs_dim, act_dim)
        try:
            self.buffer.load(self.buffer_file)
            with np.load(self.buffer_file, allow_pickle=False) as f:
                self.batches_served = int(f['batches_served'])
        except (OSError, ValueError, KeyError) as exc:
            self.get_logger().error(f'buffer_file {self.buffer_file!r} not loaded: {exc}')
            return
        self.get_logger().info(f'loaded {self.buffer.size} transitions ({self.buffer.inserts} '
                               f'inserts, {self.batches_served} batches) from '
                               f'{self.buffer_file}')

    def save_buffer(self) -> None:
        if not (self.buffer_file and self.buffer is not None):
            return
        import os
        while self.staged:  # received but held back by the limiter: keep them too
            batch = self.staged.popleft()
            self.buffer.add(batch.obs, batch.action, batch.reward, batch.next_obs,
                            batch.terminated, batch.truncated)
        self.staged_count = 0
        os.makedirs(os.path.dirname(os.path.abspath(self.buffer_file)), exist_ok=True)
        tmp = self.buffer_file + '.tmp.npz'
        state = self.buffer.state_dict()
        state.update(obs_dim=np.array(self.buffer.storage.obs_dim),
                     act_dim=np.array(self.buffer.storage.act_dim),
                     batches_served=np.array(self.batches_served))
        np.savez(tmp, **state)
        os.replace(tmp, self.buffer_file)  # atomic: a kill mid-save keeps the old file
        self.get_logger().info(f'saved {self.buffer.size} transitions to {self.buffer_file}')

    # ------------------------------------------------------------------ counting
    def _reject(self, reason: str, detail: str, what: str, count: int = 1) -> None:
        self.rejections[f'{what}:{reason}'] += 1
        self.last_rejection = f'{what}: {reason}: {detail}'
        if what == 'transitions':
            self.rejected_transitions += count
        elif what == 'request':
            self.rejected_requests += 1
        elif what == 'priorities':
            self.rejected_updates += 1
        # Throttled: a misbehaving publisher must not flood the log.
        self.get_logger().warning(f'rejected {what}: {reason}: {detail}',
                                  throttle_duration_sec=2.0)

    # ------------------------------------------------------------------ callbacks
    def on_transitions(self, msg: Transitions) -> None:
        try:
            if self.buffer is None:
                self._create_buffer(int(msg.obs_dim), int(msg.act_dim))
            storage = self.buffer.storage
            batch = wire.read_transitions(msg, obs_dim=storage.obs_dim,
                                          act_dim=storage.act_dim,
                                          env_id=self.env_id or None)
            self.staged.append(batch)
            self.staged_count += len(batch)
            self._store_staged()
        except ValueError as exc:  # WireError is a ValueError; so are buffer checks
            self._reject(getattr(exc, 'reason', 'invalid'), str(exc), 'transitions',
                         count=max(int(getattr(msg, 'count', 1)), 1))
            # Still acknowledged: the sim must not wait for transitions that never count.
            self.sim_inserts[msg.sim_id] += max(int(getattr(msg, 'count', 1)), 1)
            self.publish_flow(force=True)
            return
        self.sim_inserts[msg.sim_id] += len(batch)
        self.publish_flow(after_insert=True)

    def _store_staged(self) -> None:
        """Move staged transitions into the buffer as far as the limiter allows.

        Transitions that arrive beyond the limiter's allowance (sims can overshoot by what
        they have in flight) wait here, received but not yet sampleable, so the ratio of
        batches to *stored* transitions holds exactly; nothing is dropped.
        """
        allowed = self.limiter.allowed_inserts(self.batches_served)
        while self.staged:
            room = allowed - self.buffer.inserts
            if room <= 0:
                return
            batch = self.staged[0]
            if len(batch) > room:  # store the part that fits, keep the rest staged
                head = TransitionBatch(*(getattr(batch, f)[:room] for f in _FIELDS))
                self.staged[0] = TransitionBatch(*(getattr(batch, f)[room:] for f in _FIELDS))
                batch = head
            else:
                self.staged.popleft()
            self.buffer.add(batch.obs, batch.action, batch.reward, batch.next_obs,
                            batch.terminated, batch.truncated)
            self.staged_count -= len(batch)

    def on_sample(self, request, response):
        inserts = self.buffer.inserts if self.buffer else 0
        size = request.batch_size
        actor_size = request.actor_batch_size or size
        if size == 0 or size > self.max_batch_size or actor_size > self.max_batch_size:
            self._reject('bad_size', f'batch_size={size} actor_batch_size='
                         f'{request.actor_batch_size} (allowed 1..{self.max_batch_size})',
                         'request')
            return self._error(response, Response.BAD_SIZE,
                               f'batch_size must be in 1..{self.max_batch_size}, got {size}'
                               + (f' (actor_batch_size {actor_size})' if actor_size != size
                                  else ''))
        if self.buffer is None or inserts < self.limiter.min_size_to_sample:
            return self._error(response, Response.NOT_READY,
                               f'{inserts} transitions stored, sampling starts at '
                               f'{self.limiter.min_size_to_sample}')
        if not self.limiter.can_sample(inserts, self.batches_served):
            self.rate_limited_requests += 1
            self.publish_flow()   # the learner waits for inserts: make sure sims know
            return self._error(response, Response.RATE_LIMITED,
                               f'sample-to-insert ratio would exceed '
                               f'{self.limiter.samples_per_insert} (+{self.limiter.error_buffer})')
        try:
            batch = self.buffer.sample(size, self.rng, actor_batch_size=actor_size)
            wire.fill_sample_response(response, batch)
        except Exception as exc:  # never let a request kill the node
            self.get_logger().error(f'sampling failed: {exc!r}')
            self._reject('internal', repr(exc), 'request')
            return self._error(response, Response.INTERNAL_ERROR, f'sampling failed: {exc}')
        self.batches_served += 1
        self.sampled_rows += size
        self._store_staged()
        # Each served batch frees one insert; telling the sims every FLOW_EVERY batches
        # (credit in small chunks, well inside error_buffer) costs a quarter of the DDS
        # traffic of telling them every time, on the CPU the learner needs.
        if self.batches_served % FLOW_EVERY == 0 or self.staged_count:
            self.publish_flow()
        return response

    @staticmethod
    def _error(response, status: int, message: str):
        response.status = status
        response.message = message
        return response

    def on_priority_update(self, msg: PriorityUpdate) -> None:
        if self.buffer is None:
            self._reject('no_buffer', 'priority update before any transition', 'priorities')
            return
        try:
            indices, priorities, generation = wire.read_priority_update(
                msg, strategy=self.strategy_name)
        except ValueError as exc:
            self._reject(getattr(exc, 'reason', 'invalid'), str(exc), 'priorities')
            return
        valid = ((indices >= 0) & (indices < self.buffer.size) & np.isfinite(priorities)
                 & ((priorities >= 0) | self.buffer.strategy.signed_priorities))  # signed_rpe
        if not valid.all():
            self._reject('bad_values', f'{int((~valid).sum())} of {indices.size} entries '
                         'out of range or not finite', 'priorities')
        _, stale = self.buffer.update_priorities(indices[valid], priorities[valid], generation)
        self.stale_updates += stale

    # ------------------------------------------------------------------ publishing
    def publish_flow(self, force: bool = False, after_insert: bool = False) -> None:
        stored = self.buffer.inserts if self.buffer else 0
        inserts = stored + self.staged_count   # received: what the sims must account for
        state = (inserts, self.batches_served)
        if state == self._last_flow and not force:
            return
        if after_insert and not force:
            # Every served batch publishes (it frees an insert). After an insert, the sims
            # only need news when their allowance is nearly used up (or now and then, for
            # their in-flight counts): this halves the flow traffic in steady state.
            room = self.limiter.allowed_inserts(self.batches_served) - inserts
            if room > 2 * FLOW_EVERY and inserts % 64:
                return
        self._last_flow = state
        msg = FlowControl()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.inserts = inserts
        msg.allowed_inserts = self.limiter.allowed_inserts(self.batches_served)
        msg.batches_served = self.batches_served
        msg.sampling_allowed = self.limiter.can_sample(stored, self.batches_served)
        msg.samples_per_insert = self.limiter.samples_per_insert
        msg.sim_ids = list(self.sim_inserts.keys())
        msg.sim_inserts = list(self.sim_inserts.values())
        self.flow_pub.publish(msg)

    def publish_stats(self) -> None:
        now = time.monotonic()
        inserts = self.buffer.inserts if self.buffer else 0
        t0, inserts0, sampled0 = self._rate_mark
        dt = max(now - t0, 1e-6)
        self._rate_mark = (now, inserts, self.sampled_rows)
        msg = ReplayStats()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.strategy = self.strategy_name
        msg.size = self.buffer.size if self.buffer else 0
        msg.capacity = self.capacity
        msg.inserts = inserts
        msg.sampled = self.sampled_rows
        msg.batches_served = self.batches_served
        msg.insert_rate = (inserts - inserts0) / dt
        msg.sample_rate = (self.sampled_rows - sampled0) / dt
        msg.sample_insert_ratio = self.limiter.ratio(inserts, self.batches_served)
        msg.target_ratio = self.limiter.samples_per_insert
        msg.rate_limited = (inserts >= self.limiter.min_size_to_sample
                            and not self.limiter.can_sample(inserts, self.batches_served))
        if self.buffer is not None and self.buffer.size:
            stats = self.buffer.priority_stats()
            msg.priority_min, msg.priority_max = stats['min'], stats['max']
            msg.priority_mean = stats['mean']
            msg.nbytes = self.buffer.nbytes
        msg.rejected_transitions = self.rejected_transitions
        msg.rejected_requests = self.rejected_requests
        msg.stale_priority_updates = self.stale_updates
        msg.rejected_priority_updates = self.rejected_updates
        msg.last_rejection = self.last_rejection
        self.stats_pub.publish(msg)
        self.publish_diagnostics(msg)

    def publish_diagnostics(self, stats: ReplayStats) -> None:
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: replay buffer'
        status.hardware_id = self.get_fully_qualified_name()
        rejected = stats.rejected_transitions + stats.rejected_requests + \
            stats.rejected_priority_updates
        if stats.size < self.limiter.min_size_to_sample:
            status.level, status.message = DiagnosticStatus.OK, 'filling (warm-up)'
        elif rejected:
            status.level, status.message = DiagnosticStatus.WARN, f'{rejected} rejected inputs'
        else:
            status.level, status.message = DiagnosticStatus.OK, 'serving'
        values = {'strategy': stats.strategy, 'size': stats.size, 'inserts': stats.inserts,
                  'batches_served': stats.batches_served, 'staged': self.staged_count,
                  'sample_insert_ratio': f'{stats.sample_insert_ratio:.4f}',
                  'rate_limited_requests': self.rate_limited_requests,
                  'rejected_transitions': stats.rejected_transitions,
                  'rejected_requests': stats.rejected_requests,
                  'stale_priority_updates': stats.stale_priority_updates,
                  'rejected_priority_updates': stats.rejected_priority_updates}
        values.update({f'rejected[{k}]': v for k, v in sorted(self.rejections.items())})
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = stats.header.stamp
        array.status = [status]
        self.diag_pub.publish(array)


def main(args=None) -> int:
    return graph.run_node('replay', ReplayNode, on_exit=ReplayNode.save_buffer, args=args)


if __name__ == '__main__':
    sys.exit(main())
