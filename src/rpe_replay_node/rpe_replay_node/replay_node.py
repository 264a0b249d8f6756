"""``ros2 run rpe_replay_node replay``: the replay buffer of the graph.

A thin adapter around ``rpe_core.replay.server.ReplayServer`` (buffer, strategy, rate
limiter, staging, per-sim delivery ledgers, snapshots):

- ``transitions``: validated (``rpe_core.transport.wire``; a rejected message is trusted for
  nothing, not even its count or sim id), checked against this run's id, then
  ``server.insert``; resent steps are never stored twice, gaps are resent by the sim;
- ``sample_batch`` (rpe_interfaces/srv/SampleBatch): ``server.sample``, with clear codes;
- ``priority_updates``: ``server.update_priorities`` (stale generations, bad indices
  discarded and counted);
- ``replay/flow``: the limiter state and the per-sim receipts, on every change that
  matters and as a heartbeat every ``flow_period`` seconds, so sims pace themselves
  and notice a restart;
- ``replay/stats`` and ``/diagnostics``, including what the replay waits for;
- a snapshot every ``snapshot_period`` seconds and at shutdown, restored at start.

All callbacks run on one single-threaded executor, so the server needs no lock.
Parameters: ``rpe_graph.params.REPLAY`` (named as rpe-train's flags: ``buffer``,
``buffer_size``, ``start_steps``, ``updates_per_step``, ...).
"""
from __future__ import annotations

import collections
import dataclasses
import os
import sys
import time

import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rpe_core.transport import wire
from rpe_core.reasons import bounded
from rpe_core.transport.auth import Authenticator
from rpe_core.envs import get_env_spec
from rpe_core.disk import writing
from rpe_core.integrity import CorruptFile
from rpe_core.replay import server as core
from rpe_core.replay.server import ReplayServer
from rpe_interfaces.msg import FlowControl, PriorityUpdate, ReplayStats, Transitions
from rpe_interfaces.srv import SampleBatch
from rpe_graph import env_spec, graph, one_name, params
from rpe_graph.helpers import foreign_run

from .diagnostics import replay_diagnostics

Response = SampleBatch.Response
FLOW_EVERY = 4   # batches between flow messages in steady state
_STATUS = {core.NOT_READY: Response.NOT_READY, core.BAD_SIZE: Response.BAD_SIZE,
           core.RATE_LIMITED: Response.RATE_LIMITED,
           core.INTERNAL_ERROR: Response.INTERNAL_ERROR}


class ReplayNode(Node):
    def __init__(self, **kwargs):
        super().__init__('replay', **kwargs)
        p = params.declare(self, params.REPLAY)
        self.env_id: str = p['env']
        self.run_id: str = p['run_id']
        self.auth = Authenticator.from_key_file(p['key_file'], self.run_id,
                                                self.get_fully_qualified_name())
        self.strategy_name: str = p['buffer']
        try:
            options = yaml.safe_load(p['replay']) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f'parameter replay: not YAML ({str(exc).splitlines()[0]})') \
                from None
        if not isinstance(options, dict):
            raise ValueError(f'parameter replay: expected a YAML mapping, got {options!r}')
        self.max_abs_value = float(p['max_abs_value'])
        obs_dim, act_dim = p['obs_dim'], p['act_dim']
        if (obs_dim <= 0 or act_dim <= 0) and self.env_id:
            # A sim's announced spec first: the env need not be buildable here.
            try:
                spec, source = env_spec.resolve_spec(
                    self, self.env_id, self.run_id, lambda: get_env_spec(self.env_id),
                    p['spec_wait'], p['spec_timeout'], self.auth)
            except ValueError as exc:   # unknown / discrete ids, and no announcement
                raise ValueError(f'parameter env: {exc}') from None
            obs_dim, act_dim = spec.obs_dim, spec.act_dim
            self.get_logger().info(f'sized obs {obs_dim}, act {act_dim}: the spec of '
                                   f'{self.env_id} {source}')
        if p['error_buffer'] < max(1.0, p['updates_per_step']):
            raise ValueError(f'parameter error_buffer: {p["error_buffer"]:g} must be >= '
                             f'max(1, updates_per_step) = {max(1.0, p["updates_per_step"]):g}')
        try:
            self.server = ReplayServer(
                p['buffer_size'], self.strategy_name, options, seed=p['seed'],
                min_size_to_sample=p['start_steps'],
                samples_per_insert=p['updates_per_step'], error_buffer=p['error_buffer'],
                max_batch_size=p['max_batch_size'], obs_dim=obs_dim, act_dim=act_dim)
        except (TypeError, ValueError) as exc:   # the strategy rejects an option
            raise ValueError(f'parameter replay: {exc}') from None
        self.capacity = p['buffer_size']
        self.limiter = self.server.limiter

        self.rejections: collections.Counter = collections.Counter()
        self.rejected_transitions = 0     # messages, not steps: a rejected count is not trusted
        self.rejected_requests = 0
        self.rejected_updates = 0
        self.foreign_messages = 0
        self.epochs = one_name.EpochWatch()
        self.last_rejection = ''
        self._rate_mark = (time.monotonic(), 0, 0)
        self._last_flow = None

        self.flow_pub = self.create_publisher(FlowControl, graph.FLOW, graph.LATCHED_QOS)
        self.stats_pub = self.create_publisher(ReplayStats, graph.REPLAY_STATS, graph.STATS_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, graph.DIAGNOSTICS, graph.STATS_QOS)
        # Raw: the checksum is verified on the bytes before anything is deserialized.
        self.create_subscription(Transitions, graph.TRANSITIONS, self.on_transitions_raw,
                                 graph.TRANSITIONS_QOS, raw=True)
        graph.create_sealed_subscription(
            self, PriorityUpdate, graph.PRIORITY_UPDATES, self.on_priority_update,
            graph.PRIORITY_QOS, lambda reason, detail: self._reject(reason, detail, 'priorities'),
            auth=self.auth, sender_name='learner')
        self.create_service(SampleBatch, graph.SAMPLE_BATCH, self.on_sample)
        self.create_timer(p['stats_period'], self.publish_stats)
        self.create_timer(p['flow_period'], lambda: self.publish_flow(force=True))

        self.buffer_file = p['buffer_file']
        self.rebuild_bag = p['rebuild_bag']
        self.snapshot_covered = 0   # steps received that the last snapshot written covers
        if self.buffer_file:
            self.load_buffer()
            self.snapshot_covered = self.server.received
        if p['snapshot_period'] > 0 and self.buffer_file:
            self.create_timer(p['snapshot_period'], self.save_buffer)
        if p['preload_bag']:
            self._preload(p['preload_bag'])
        self.publish_flow(force=True)
        self.get_logger().info(
            f'replay ready: buffer={self.strategy_name} buffer_size={self.capacity} '
            f'updates_per_step={self.limiter.samples_per_insert} '
            f'start_steps={self.limiter.min_size_to_sample} '
            f'error_buffer={self.limiter.error_buffer} run_id={self.run_id!r}')
        self.get_logger().info(self.limiter.describe())

    @property
    def buffer(self):
        return self.server.buffer

    def _preload(self, bag: str) -> None:
        from rpe_core.bags import load_transitions

        dims = self.server.dims
        try:
            arrays, priorities, report = load_transitions(
                bag, obs_dim=dims[0] if dims else None, act_dim=dims[1] if dims else None,
                env_id=self.env_id or None, key=self.auth.key)
        except (OSError, ValueError) as exc:
            self.get_logger().error(f'preload_bag {bag!r} not loaded: {exc}')
            self._reject('preload_failed', str(exc), 'transitions')
            return
        if len(arrays.reward):
            buffer = self.server.ensure_buffer(arrays.obs.shape[1], arrays.action.shape[1])
            indices = buffer.add(arrays.obs, arrays.action, arrays.reward, arrays.next_obs,
                                 arrays.terminated, arrays.truncated)
            if priorities is not None and buffer.strategy.prioritised:
                buffer.update_priorities(indices, priorities[-len(indices):], buffer.inserts)
        self.get_logger().info(f'preloaded {len(arrays.reward)} transitions from {bag} '
                               f'(skipped {report.skipped}: {dict(report.reasons)})')

    # ------------------------------------------------------------------ persistence
    def load_buffer(self) -> None:
        """Restore the newest intact snapshot (buffer_file, else the previous one kept
        beside it). A refused one is named in an ERROR and set aside (NAME.corrupt). With
        none intact (or none yet) the buffer is rebuilt from ``rebuild_bag`` when it holds
        steps; else, over a corrupt file, the node does not start (exit 2): never empty."""
        def refused(exc, moved):
            self.get_logger().error(f'snapshot refused: {exc}; kept as {moved}')
        try:
            used = self.server.restore_newest(self.buffer_file, refused)
        except CorruptFile as exc:
            if self.rebuild_from_bag(f'no intact snapshot ({exc})'):
                return
            raise ValueError(f'parameter buffer_file: no intact snapshot ({exc}); refusing '
                             'to start empty over it') from None
        except (OSError, ValueError, KeyError) as exc:   # intact, but not for this buffer
            raise ValueError(f'parameter buffer_file: {self.buffer_file!r} not loaded: '
                             f'{exc}') from None
        if used is None:
            self.rebuild_from_bag(f'no snapshot {self.buffer_file}')
            return
        self.top_up_from_bag()
        # The counts of the previous processes: they add up across lifetimes.
        extra = self.server.restored_counters
        for name in ('rejected_transitions', 'rejected_requests', 'rejected_updates',
                     'foreign_messages'):
            setattr(self, name, getattr(self, name) + extra.get(name, 0))
        self.auth.unauthenticated += extra.get('unauthenticated', 0)
        for key, value in extra.items():
            if key.startswith('rejected['):
                self.rejections[key[len('rejected['):-1]] += value
        self.get_logger().info(
            f'restored {self.buffer.size} transitions ({self.server.received} received, '
            f'{self.server.counters.batches_served} batches, '
            f'{len(self.server.ledgers)} sims) from {used}')

    def rebuild_from_bag(self, why: str) -> bool:
        """Refill the buffer from the run's bag (``rpe_core.replay.rebuild``): its recorded
        transitions go through the same checks and ledgers as live ones, each step once.
        True when it held steps (then snapshotted at once, so the next restart need not
        rebuild again)."""
        from rpe_core.replay import rebuild

        if not self.rebuild_bag or not rebuild.bag_parts(self.rebuild_bag):
            return False
        t0, problems = time.monotonic(), []
        topic = self.resolve_topic_name(graph.TRANSITIONS)
        messages = 0
        for raw in rebuild.recorded_transitions(self.rebuild_bag, topic, problems):
            self.on_transitions_raw(raw)
            messages += 1
        stored = self.server.finish_rebuild()
        if not stored:
            return False
        for problem in problems:
            self.get_logger().warning(f'rebuild: {problem}')
        prioritised = self.buffer.strategy.prioritised
        self.get_logger().warning(
            f'{why}: rebuilt the buffer from the bag {self.rebuild_bag}: {stored} transitions '
            f'of {len(self.server.ledgers)} sims from {messages} messages '
            f'({self.server.counters.duplicate_transitions} recorded twice, skipped) in '
            f'{time.monotonic() - t0:.1f} s; priorities: '
            + ('the strategy\'s insert rule (the running maximum), rescored as the learner '
               'samples them' if prioritised else 'none (uniform)'))
        self.save_buffer()
        return True

    def top_up_from_bag(self) -> None:
        """After a snapshot is restored: take from the bag the steps it holds beyond the
        snapshot's receipts. A sim killed after the snapshot can no longer resend its
        last steps, and its successor continues from these receipts: without them they
        would be in the bag only, counted nowhere."""
        from rpe_core.replay import rebuild

        if not self.rebuild_bag or not rebuild.bag_parts(self.rebuild_bag):
            return
        start = {sim: g.next_seq for sim, g in self.server.ledgers.items()}
        counters, received = dataclasses.replace(self.server.counters), self.server.received
        topic = self.resolve_topic_name(graph.TRANSITIONS)
        for raw in rebuild.recorded_transitions(self.rebuild_bag, topic):
            try:
                _run, sim, seq, _count, _epoch, _lost = wire.peek_transitions_delivery(raw)
            except ValueError:
                continue
            if seq >= start.get(sim, 0):   # receipts end on a message boundary
                self.on_transitions_raw(raw)
        taken = self.server.received - received
        # Rows the snapshot already had are skipped by the ledgers, not received twice.
        self.server.counters.duplicate_transitions = counters.duplicate_transitions
        if taken:
            self.get_logger().warning(
                f'took {taken} transitions from the bag {self.rebuild_bag} beyond the snapshot '
                '(sent after it by a sim that can no longer resend them)')
            self.server.ledgers.mark_durable()
            self.save_buffer()

    def save_buffer(self) -> None:
        if not self.buffer_file or self.buffer is None:
            return
        t0 = time.monotonic()
        counters = {name: getattr(self, name) for name in (
            'rejected_transitions', 'rejected_requests', 'rejected_updates', 'foreign_messages')}
        counters.update({f'rejected[{k}]': v for k, v in self.rejections.items()})
        counters['unauthenticated'] = self.auth.unauthenticated
        # A disk error stops the node (rpe_graph.graph.run_node): the last snapshot stays.
        durable = (f'the previous snapshot ({self.snapshot_covered} steps received) in '
                   f'{self.buffer_file} or its .1 copy' if os.path.exists(self.buffer_file)
                   else 'no snapshot yet')
        with writing(self.buffer_file, durable):
            covered = self.server.snapshot(self.buffer_file, counters)
        self.snapshot_covered = covered
        self.get_logger().info(f'snapshot: {covered} transitions to {self.buffer_file} '
                               f'({time.monotonic() - t0:.2f} s)')
        import rclpy
        if rclpy.ok():
            self.publish_flow(force=True)   # sims may now forget what the snapshot covers

    # ------------------------------------------------------------------ counting
    def _reject(self, reason: str, detail: str, what: str, log=None) -> None:
        """Count a rejected input; ``log``: say so with this logger call instead of a
        throttled warning (False: say nothing)."""
        self.rejections[f'{what}:{reason}'] += 1
        self.last_rejection = bounded(f'{what}: {reason}: {detail}')
        if what == 'transitions':
            self.rejected_transitions += 1
        elif what == 'request':
            self.rejected_requests += 1
        elif what == 'priorities':
            self.rejected_updates += 1
        if log is not None:
            if log:
                log(detail)
            return
        # Throttled: a misbehaving publisher must not flood the log.
        self.get_logger().warning(f'rejected {what}: {reason}: {detail}',
                                  throttle_duration_sec=2.0)

    def _foreign(self, what: str, run_id: str) -> bool:
        """A message of another run (misconfigured namespace or domain): counted, unused."""
        why = foreign_run(run_id, self.run_id)
        if why is None:
            return False
        self.foreign_messages += 1
        self._reject('other_run', why, what)
        return True

    # ------------------------------------------------------------------ callbacks
    def on_transitions_raw(self, raw: bytes) -> None:
        if wire.transitions_checksum_ok(raw) is False:
            self._reject('bad_checksum', 'the message is corrupt (CRC-32 mismatch)',
                         'transitions')
            return
        try:
            msg = deserialize_message(raw, Transitions)
        except Exception as exc:   # noqa: BLE001 - any decode failure is a bad message
            self._reject('bad_cdr', f'not a Transitions message ({exc})'[:200], 'transitions')
            return
        self.on_transitions(msg)

    def on_transitions(self, msg: Transitions) -> None:
        dims = self.server.dims
        try:
            batch = wire.read_transitions(
                msg, obs_dim=dims[0] if dims else None, act_dim=dims[1] if dims else None,
                env_id=self.env_id or None, max_abs_value=self.max_abs_value)
        except ValueError as exc:   # WireError is a ValueError
            # Nothing of a rejected message is trusted: no count, no sim id, no receipt.
            self._reject(getattr(exc, 'reason', 'invalid'), str(exc), 'transitions')
            return
        if self._foreign('transitions', msg.run_id):
            return
        why = self.auth.check(msg, sender=msg.sim_id)   # a forged sim id, step or run
        if why is not None:
            self._reject('unauthenticated', why, 'transitions')
            return
        twin = self.epochs.check(msg.sim_id, int(msg.sim_epoch))
        if twin:   # two live processes under one sim name: never mix their streams
            self._reject('duplicate_sim', twin, 'transitions',
                         log=self.epochs.refused[msg.sim_id] == 1 and self.get_logger().error)
            return
        outcome = self.server.insert(msg.sim_id, int(msg.seq), batch, epoch=int(msg.sim_epoch),
                                     declared_lost=int(msg.declared_lost),
                                     log_prob=wire.read_log_prob(msg))
        if outcome.lost:
            self.get_logger().error(f'{outcome.lost} transitions of {msg.sim_id} lost: the sim '
                                    f'could not resend them (steps {int(msg.seq) - outcome.lost}'
                                    f'..{int(msg.seq)})')
        if outcome.out_of_order:
            self.get_logger().warning(
                f'gap in {msg.sim_id}: got step {int(msg.seq)}, expected '
                f'{self.server.ledgers[msg.sim_id].next_seq}; waiting for the sim to resend',
                throttle_duration_sec=2.0)
            self.publish_flow(force=True)
            return
        self.publish_flow(after_insert=True)

    def on_sample(self, request, response):
        why = self.auth.check(request, sender_name='learner')
        if why is not None:   # a stranger: nothing sampled, the limiter untouched
            self._reject('unauthenticated', why, 'request')
            return self._error(response, Response.UNAUTHENTICATED, 'unauthenticated request')
        return self.auth.sign_response(self._sample(request, response), request)

    def _sample(self, request, response):
        result = self.server.sample(int(request.batch_size), int(request.actor_batch_size))
        if result.status == core.BAD_SIZE:
            self._reject('bad_size', result.message, 'request')
        elif result.status == core.RATE_LIMITED:
            self.publish_flow()   # the learner waits for inserts: make sure sims know
        elif result.status == core.INTERNAL_ERROR:
            self.get_logger().error(result.message)
            self._reject('internal', result.message, 'request')
        if result.status != core.OK:
            return self._error(response, _STATUS[result.status], result.message)
        try:
            wire.fill_sample_response(response, result.batch)
        except Exception as exc:  # never let a request kill the node
            self._reject('internal', repr(exc), 'request')
            return self._error(response, Response.INTERNAL_ERROR, f'sampling failed: {exc}')
        # Each served batch frees one insert; telling the sims every FLOW_EVERY batches
        # (credit in small chunks, well inside error_buffer) costs a quarter of the DDS
        # traffic of telling them every time, on the CPU the learner needs.
        if self.server.counters.batches_served % FLOW_EVERY == 0 or self.server.staged_count:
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
        if self._foreign('priorities', msg.run_id):
            return
        invalid = self.server.update_priorities(indices, priorities, generation)
        if invalid:
            self._reject('bad_values', f'{invalid} of {indices.size} entries out of range or '
                         'not finite', 'priorities')

    # ------------------------------------------------------------------ publishing
    def publish_flow(self, force: bool = False, after_insert: bool = False) -> None:
        flow = self.server.flow()
        state = (flow.inserts, flow.batches_served)
        if state == self._last_flow and not force:
            return
        if after_insert and not force:
            # After an insert the sims only need news when their allowance is nearly used
            # up (or now and then, for their receipts): this halves the flow traffic.
            room = flow.allowed_inserts - flow.inserts
            if room > 2 * FLOW_EVERY and flow.inserts % 64:
                return
        self._last_flow = state
        msg = FlowControl()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.run_id, msg.source, msg.epoch = self.run_id, 'replay', self.server.epoch
        msg.inserts = flow.inserts
        msg.allowed_inserts = flow.allowed_inserts
        msg.batches_served = flow.batches_served
        msg.sampling_allowed = flow.sampling_allowed
        msg.samples_per_insert = flow.samples_per_insert
        msg.sim_ids = flow.sim_ids
        msg.sim_inserts = flow.receipts
        msg.sim_durable = flow.durable if self.buffer_file else flow.receipts
        graph.publish_sealed(self.flow_pub, msg, self.auth)

    def publish_stats(self) -> None:
        now = time.monotonic()
        c = self.server.counters
        inserts = self.server.stored
        t0, inserts0, sampled0 = self._rate_mark
        dt = max(now - t0, 1e-6)
        self._rate_mark = (now, inserts, c.sampled_rows)
        msg = ReplayStats()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.strategy = self.strategy_name
        msg.run_id = self.run_id
        msg.epoch = self.server.epoch
        msg.size = self.buffer.size if self.buffer else 0
        msg.capacity = self.capacity
        msg.inserts = inserts
        msg.sampled = c.sampled_rows
        msg.batches_served = c.batches_served
        msg.insert_rate = (inserts - inserts0) / dt
        msg.sample_rate = (c.sampled_rows - sampled0) / dt
        msg.sample_insert_ratio = self.limiter.ratio(inserts, c.batches_served)
        msg.target_ratio = self.limiter.samples_per_insert
        msg.rate_limited = (inserts >= self.limiter.min_size_to_sample
                            and not self.limiter.can_sample(inserts, c.batches_served))
        if self.buffer is not None and self.buffer.size:
            stats = self.buffer.priority_stats()
            msg.priority_min, msg.priority_max = stats['min'], stats['max']
            msg.priority_mean = stats['mean']
            msg.nbytes = self.buffer.nbytes
        msg.rejected_transitions = self.rejected_transitions
        msg.rejected_requests = self.rejected_requests
        msg.stale_priority_updates = c.stale_updates
        msg.rejected_priority_updates = self.rejected_updates
        msg.last_rejection = self.last_rejection
        msg.duplicate_transitions = c.duplicate_transitions
        msg.out_of_order_messages = c.out_of_order_messages
        msg.lost_transitions = c.lost_transitions
        msg.foreign_messages = self.foreign_messages
        msg.unauthenticated_messages = self.auth.unauthenticated
        msg.staged = self.server.staged_count
        msg.waiting_for = self.server.waiting_for()
        graph.publish_sealed(self.stats_pub, msg, self.auth)
        self.publish_diagnostics(msg)

    def publish_diagnostics(self, stats: ReplayStats) -> None:
        self.diag_pub.publish(replay_diagnostics(
            stats, f'{self.get_name()}: replay buffer', self.get_fully_qualified_name(),
            min_size=self.limiter.min_size_to_sample,
            holding=self.limiter.holding(stats.inserts, stats.batches_served),
            rate_limited=self.server.counters.rate_limited_requests,
            rejections=self.rejections,
            receipts={sim: g.next_seq for sim, g in self.server.ledgers.items()}))


def main(args=None) -> int:
    return graph.run_node('replay', ReplayNode, on_exit=ReplayNode.save_buffer, args=args)


if __name__ == '__main__':
    sys.exit(main())
