"""``ros2 run rpe_replay_node recorder``: record the stack's topics into a rosbag2 MCAP bag.

Subscriptions are ``raw=True``: the serialized CDR bytes are written exactly as received
(no re-serialisation), stamped with their receive time. Each topic is recorded with the
offered QoS of its publishers (``offered_qos_profiles``); the subscription matches them
(reliable unless a publisher is best effort, transient-local when every publisher is).

Parameters: ``rpe_graph.params.RECORDER`` (``output``, ``topics``, ``max_bag_size``,
``compression``, ``chunk_size``, ``flush_period``, ``throttle``, ``run_id``, ...), declared
with descriptors like every node's.

Transitions are recorded exactly once per step (``rpe_core.transport.delivery``): a resent or
duplicated message is not written twice, a message after a gap is left for the sim to
resend in order; a corrupt (checksum) or malformed one is counted, not recorded. Each
message is decoded once; in a keyed run its MAC is checked on what was decoded, and only
then is it admitted: one that does not decode (or that the bag's reader,
``wire.peek_transitions_delivery``, reads otherwise) is malformed and nothing of it is
trusted. The recorder publishes its receipts (and what is flushed, i.e.
durable) on ``recorder/flow``, so sims never run further ahead of the bag than the QoS
history holds, and keep what is not yet on disk. A step is durable once the chunk that
holds it is fsynced: closed by size, or by the flush deadline (``flush_period``, checked
after every batch of messages too, so it holds at any rate). Its ledger (what is
durable) is saved durably beside the bag (``recorder_ledger.json``) after every fsynced
chunk. A restarted recorder (``ledger_file``) reads the transitions its previous part
wrote after that ledger (a kill -9 between a chunk and its ledger) and takes them as
received, so resends of them are not written again: the bag holds each (sim, epoch, seq)
once; steps written twice would be counted as ``bag_duplicates``. In a namespace it
records only that namespace's topics, so two runs on one domain never record each other.

Any failed write stops the recorder: a disk error (ENOSPC, EIO, ...) and every other
failure of the bag or its ledger (ESTALE, ETIMEDOUT, MemoryError, ...), since after one the
writer's open chunk may not hold what was written to it. One ERROR names the file and what is
durable, exit ``rpe_core.disk.EXIT_DISK_ERROR``. A step is admitted to the ledger only once
its write returned, so nothing unwritten is received, let alone durable, in the receipts
the sims are sent.

Finalises the bag (summary, metadata.yaml) on SIGINT/SIGTERM. After a kill -9 the bag is
readable up to its last flushed chunk; ``bag_tool recover BAG`` writes a complete copy.
Status (diagnostic_msgs/DiagnosticArray) on ``recorder/status`` (in the run's namespace)
once per second.
"""
from __future__ import annotations

import os
import pathlib
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rpe_interfaces.msg import Transitions
from rpe_graph import graph, params
from rpe_graph.helpers import diagnostic_array, diagnostic_status, foreign_run
from rpe_graph.messages import msg_class

from rpe_core.transport import wire
from rpe_core.transport.auth import Authenticator
from rpe_core.transport.delivery import Ledgers

from rpe_core import bags
from rpe_core.disk import DiskError, writing
from rpe_core.integrity import fsync_file, write_durably
from rpe_core.training.run_dir import LEDGER_FILE

TRANSITIONS_TYPE = 'rpe_interfaces/msg/Transitions'

DEFAULT_TYPES_PREFIX = 'rpe_interfaces/msg/'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'


def default_output(run_name: str | None = None) -> pathlib.Path:
    root = pathlib.Path(os.environ.get('RPE_ROS_ROOT') or '.')
    return root / 'bags' / (run_name or time.strftime('%Y%m%d-%H%M%S'))


def _duration(d) -> dict:
    """rclpy Duration -> rmw_time_t map, as rosbag2 records it; infinite (2**63 - 1 ns, or
    negative) is RMW_DURATION_INFINITE."""
    ns = int(getattr(d, 'nanoseconds', 0))
    if ns >= 2**63 - 1 or ns < 0:
        sec, nsec = bags.RMW_DURATION_INFINITE
        return {'sec': sec, 'nsec': nsec}
    return {'sec': ns // 10**9, 'nsec': ns % 10**9}


def qos_to_dict(q) -> dict:
    """rclpy QoSProfile -> profile dict (rmw enum values; the bag writer stores v9 names)."""
    return {'history': int(q.history), 'depth': int(q.depth),
            'reliability': int(q.reliability), 'durability': int(q.durability),
            'deadline': _duration(q.deadline), 'lifespan': _duration(q.lifespan),
            'liveliness': int(q.liveliness),
            'liveliness_lease_duration': _duration(q.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': bool(q.avoid_ros_namespace_conventions)}


class Recorder(Node):
    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        p = params.declare(self, params.RECORDER)
        self.run_id = str(p['run_id'])
        self.auth = Authenticator.from_key_file(p['key_file'], self.run_id,
                                                self.get_fully_qualified_name())
        out = p['output'] or str(default_output())
        self.explicit = [t for t in (p['topics'] or []) if t]
        self.subs = {}           # topic -> (subscription, connection)
        self.counts = {}         # topic -> messages
        self.errors = 0
        self.unknown = set()
        self.last_error = ''
        self.closed = False
        self.flush_period = p['flush_period']
        self.queue_depth = p['queue_depth']
        self.throttle = {}
        for item in p['throttle'] or []:
            if not item:
                continue
            name, _, seconds = item.rpartition(':')
            try:
                if float(seconds) > 0:
                    self.throttle[name.strip('/')] = float(seconds)
            except ValueError:
                raise ValueError(f'parameter throttle: entries are NAME:SECONDS, got {item!r}')
        self.held = {}           # topic -> (conn, latest skipped message) of throttled topics
        import json

        self.json = json
        self.epoch = time.time_ns() & (2**63 - 1)
        self.ledgers = Ledgers()
        self.delivery = {'corrupt': 0, 'duplicates': 0, 'out_of_order': 0, 'foreign': 0,
                         'malformed': 0, 'unauthenticated': 0, 'lost': 0, 'orphaned': 0,
                         'bag_duplicates': 0}
        ledger_file = p['ledger_file']
        if ledger_file:
            try:
                with open(ledger_file) as fh:
                    saved = json.load(fh)
                self.ledgers = Ledgers.from_dict(saved['ledgers'])
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise ValueError(f'parameter ledger_file: {ledger_file!r} not readable: {exc}')
            taken, dups = take_previous_tail(self.ledgers, pathlib.Path(ledger_file).parent,
                                             saved.get('transitions_messages'))
            self.delivery['bag_duplicates'] += dups
            if taken or dups:
                self.get_logger().info(
                    f'{ledger_file}: {taken} transitions messages of the previous part were '
                    f'written after its ledger; taken as received ({dups} steps in it twice)')
        # Opened once every parameter is known good: a bad one leaves no empty bag behind.
        self.writer = bags.BagWriter(out, max_bag_size=p['max_bag_size'],
                                     compression=p['compression'], chunk_size=p['chunk_size'],
                                     custom_data={'recorder': 'rpe_replay_node/recorder'})
        self.writer.open()
        self.writer.on_durable = self._on_synced
        self.output = self.writer.path
        self.disk_error: DiskError | None = None
        self._transitions_written = 0     # transitions messages in this part
        self.ledgers.mark_durable()       # what earlier parts hold is on disk
        self._durable_state = None
        self._on_synced()
        self._save_ledger()               # every part has a ledger from its start
        self._since_flow = 0
        self._msgtypes = {}
        from rpe_interfaces.msg import FlowControl
        self._flow_cls = FlowControl
        self.flow_pub = self.create_publisher(FlowControl, graph.RECORDER_FLOW,
                                              graph.LATCHED_QOS)
        self.flow_topic = self.resolve_topic_name(graph.RECORDER_FLOW)
        from diagnostic_msgs.msg import DiagnosticArray
        self.status_pub = self.create_publisher(DiagnosticArray, graph.RECORDER_STATUS,
                                                graph.STATS_QOS)
        self.create_timer(p['discovery_period'], self.discover)
        self.create_timer(min(self.flush_period, 1.0) / 2, self.maintain)
        self.create_timer(1.0, self.publish_status)
        self.create_timer(p['flow_period'], self.publish_flow)
        self.get_logger().info(f'recording to {self.output}')
        self.discover()

    # ----------------------------------------------------------------- discovery
    def _wanted(self, topic: str, types) -> str | None:
        if topic == self.flow_topic:
            return None
        if self.explicit:
            return types[0] if topic in self.explicit else None
        ns = self.get_namespace()
        if ns != '/' and not topic.startswith(ns.rstrip('/') + '/'):
            return None   # another stack's topics (or /diagnostics, which all share)
        for t in types:
            if t.startswith(DEFAULT_TYPES_PREFIX):
                return t
        if (topic == '/diagnostics' or topic.endswith('/diagnostics')) and \
                DIAGNOSTICS_TYPE in types:
            return DIAGNOSTICS_TYPE
        return None

    def discover(self):
        if self.closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic == self.status_pub.topic_name:
                continue
            msgtype = self._wanted(topic, types)
            if msgtype is None or (topic, msgtype) in self.unknown:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue            # only subscribers so far: wait for a publisher's QoS
            try:
                cls = msg_class(msgtype)
                bags.typestore().generate_msgdef(msgtype, ros_version=2)
            except Exception as exc:  # noqa: BLE001 - unknown type: skip, say so once
                self.unknown.add((topic, msgtype))
                self.errors += 1
                self.last_error = f'{topic}: unknown type {msgtype} ({exc})'
                self.get_logger().error(f'not recording {self.last_error}')
                continue
            offered = [i.qos_profile for i in infos]
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.queue_depth)
            qos.reliability = (ReliabilityPolicy.BEST_EFFORT if any(
                q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
                else ReliabilityPolicy.RELIABLE)
            qos.durability = (DurabilityPolicy.TRANSIENT_LOCAL if all(
                q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
                else DurabilityPolicy.VOLATILE)
            conn = self.writer.add_topic(topic, msgtype, [qos_to_dict(q) for q in offered])
            self.counts[topic] = 0
            self._msgtypes[topic] = msgtype
            holder = []
            sub = self.create_subscription(cls, topic, self._callback(topic, conn, holder),
                                           qos, raw=True)
            holder.append(sub)
            self.subs[topic] = (sub, conn)
            self.get_logger().info(f'recording {topic} [{msgtype}]')

    def _period(self, topic: str) -> float:
        for name, seconds in self.throttle.items():
            if topic.strip('/') == name or topic.endswith('/' + name):
                return seconds
        return 0.0

    def _callback(self, topic, conn, holder):
        counts = self.counts
        now = time.time_ns
        period_ns = int(self._period(topic) * 1e9)
        if period_ns:
            last = [-period_ns]

            def write(conn, stamp, data):
                if stamp - last[0] >= period_ns:
                    last[0] = stamp
                    self.writer.write(conn, stamp, data)
                    self.held.pop(topic, None)
                else:
                    self.held[topic] = (conn, stamp, data)
        else:
            write = self.writer.write
        if self._is_transitions(topic):
            write = self._delivering(write)

        def cb(data):
            # The executor's per-callback cost dominates at high rates: after the message
            # it delivered, take what else is queued on this subscription directly
            # (bounded, so timers and other topics still get their turn).
            if self.disk_error is not None or self.closed:
                return
            try:
                write(conn, now(), data)
                n = 1
                sub = holder[0]
                handle, msg_type = sub.handle, sub.msg_type
                with handle:
                    take = handle.take_message
                    while n < 256:
                        got = take(msg_type, True)
                        if got is None:
                            break
                        write(conn, now(), got[0])
                        n += 1
                counts[topic] += n
                # The flush deadline holds however fast messages come: the timer may wait
                # behind a busy subscription.
                if self.writer.chunk_age() >= self.flush_period:
                    self.writer.flush()
                self._publish_durable()
            except Exception as exc:   # noqa: BLE001 - any failed write stops the recorder
                if not rclpy.ok():     # a publish after a stop signal: no write failed
                    raise
                raise self._stopped_by(exc) from None
        return cb

    def _stopped_by(self, exc: BaseException) -> DiskError:
        """Stop at a failed write: nothing unwritten may count as durable, and what the
        writer holds after a failure is not known; run_node reports the DiskError and
        exits 5."""
        if self.disk_error is None:
            self.disk_error = DiskError.failure(exc, self.writer.current_file or self.output,
                                                self.writer.durable_text())
        return self.disk_error

    def _is_transitions(self, topic: str) -> bool:
        return self._msgtypes.get(topic) == TRANSITIONS_TYPE

    def _delivering(self, write):
        """Write each step of each sim once, in order (see ``rpe_core.transport.delivery``)."""
        counters, ledgers, log = self.delivery, self.ledgers, self.get_logger()

        def deliver(conn, stamp, data):
            if wire.transitions_checksum_ok(data) is False:
                counters['corrupt'] += 1     # never recorded: it would load as experience
                return
            msg = self._decoded(data)
            if msg is None:
                # Not recorded: the bag holds the experience the replay can store, and
                # the replay cannot decode this either. Nothing of it is trusted.
                counters['malformed'] += 1
                return
            run_id, sim, seq, count, epoch, lost = (
                msg.run_id, msg.sim_id, int(msg.seq), int(msg.count), int(msg.sim_epoch),
                int(msg.declared_lost))
            if foreign_run(run_id, self.run_id) is not None:
                counters['foreign'] += 1
                return
            if self.auth.check(msg, sender=sim) is not None:   # forged: never recorded
                counters['unauthenticated'] += 1
                return
            before = ledgers.saved(sim)
            admission = ledgers.admit(sim, seq, count, epoch, lost)
            if admission.out_of_order:
                counters['out_of_order'] += 1
                return
            if admission.lost or admission.orphaned:
                counters['lost'] += admission.lost
                counters['orphaned'] += admission.orphaned
                log.error(f'{sim}: {admission.lost} steps declared lost by the sim, '
                          f'{admission.orphaned} steps of its previous process are in the '
                          'bag but not in the replay')
            if admission.take == 0:
                counters['duplicates'] += count
                return
            # A message that overlaps what the bag has is written whole: its overlap is in
            # the bag twice (a resend is never cut, so this stays 0; it is counted).
            counters['bag_duplicates'] += admission.skip
            # counted before the write: the chunk it closes, if any, holds it
            self._transitions_written += 1
            try:
                write(conn, stamp, data)
            except BaseException:   # not written: not received either (the recorder stops)
                self._transitions_written -= 1
                ledgers.restore(sim, before)
                raise
            self._since_flow += 1
            if self._since_flow >= 32:   # well inside the sims' credit window
                self.publish_flow()
        return deliver

    def _decoded(self, data: bytes):
        """The Transitions message ``data`` holds, decoded once (its MAC is checked on what
        is decoded, and what is admitted is what the MAC covers), or None when it is
        malformed: undecodable, or read otherwise by the bag's own reader
        (``wire.peek_transitions_delivery``, which the ledger is rebuilt with)."""
        try:
            peeked = wire.peek_transitions_delivery(data)
            msg = deserialize_message(data, Transitions)
        except Exception:   # noqa: BLE001 - any decode failure is a malformed message
            return None
        if peeked != (msg.run_id, msg.sim_id, msg.seq, msg.count, msg.sim_epoch,
                      msg.declared_lost):
            return None
        return msg

    # ----------------------------------------------------------------- upkeep
    def maintain(self):
        if self.closed or self.disk_error is not None:
            return
        try:
            if self.writer.chunk_age() >= self.flush_period:
                self.writer.flush()
            self._publish_durable()
        except Exception as exc:   # noqa: BLE001 - any failed write stops the recorder
            if not rclpy.ok():         # a publish after a stop signal: no write failed
                raise
            raise self._stopped_by(exc) from None

    def _on_synced(self) -> None:
        """The bag writer fsynced a chunk: every step written so far is durable. Called
        inside the write that closed it, so nothing admitted later is included."""
        self.ledgers.mark_durable()
        self._durable_state = {'ledgers': self.ledgers.to_dict(),
                               'transitions_messages': self._transitions_written,
                               'bag_file': str(self.writer.current_file or '')}

    def _publish_durable(self) -> None:
        """After a sync: keep the ledger, then tell the sims (in this order, so a sim never
        lets go of a step the ledger does not have)."""
        if self._durable_state is not None:
            self._save_ledger()
            self.publish_flow()

    def _save_ledger(self) -> None:
        state, self._durable_state = self._durable_state, None
        if state is None:
            return
        path = pathlib.Path(self.output) / LEDGER_FILE
        text = self.json.dumps({**state, 'delivery': self.delivery})
        with writing(path, self.writer.durable_text()):
            write_durably(path, lambda tmp: tmp.write_text(text))

    def publish_flow(self):
        if self.closed:
            return
        msg = self._flow_cls()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.run_id, msg.source, msg.epoch = self.run_id, 'recorder', self.epoch
        msg.sim_ids, msg.sim_inserts, msg.sim_durable = self.ledgers.receipts()
        self._since_flow = 0
        graph.publish_sealed(self.flow_pub, msg, self.auth)

    def publish_status(self):
        if self.closed:
            return
        from diagnostic_msgs.msg import DiagnosticStatus
        values = {'messages': self.writer.message_count, 'bytes': self.writer.bytes_written(),
                  'files': len(self.writer.files), 'topics': len(self.subs),
                  'errors': self.errors, 'durable_messages': self.writer.durable_messages}
        values.update({f'count{t}': c for t, c in self.counts.items()})
        values.update({f'delivery[{k}]': v for k, v in self.delivery.items()})
        status = diagnostic_status('recorder', str(self.output),
                                   DiagnosticStatus.WARN if self.errors else DiagnosticStatus.OK,
                                   self.last_error or 'recording', values)
        self.status_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), status))

    def close(self):
        if self.closed:
            return
        self.closed = True
        if self.disk_error is not None:   # the bag stays readable up to its durable chunks
            print(f'[recorder] bag {self.output} not finalised after the disk error: '
                  f'{self.writer.durable_text()}', file=sys.stderr, flush=True)
            return
        try:
            for conn, stamp, data in self.held.values():   # the latest policy, always
                self.writer.write(conn, stamp, data)
            self.writer.close()
            self._save_ledger()
        except Exception as exc:   # noqa: BLE001 - the bag is not finalised: say so, exit 5
            raise self._stopped_by(exc) from None
        total = self.writer.message_count
        summary = ', '.join(f'{t}: {c}' for t, c in sorted(self.counts.items()))
        print(f'[recorder] bag {self.output} finalised: {total} messages ({summary}); '
              f'{self.errors} errors', file=sys.stderr, flush=True)


def take_previous_tail(ledgers: Ledgers, part: pathlib.Path, covered) -> tuple[int, int]:
    """Admit into ``ledgers`` the transitions the previous bag ``part`` wrote after its
    ledger (which covers its first ``covered`` transitions messages): they are on disk, so
    their resends must not be written again. Returns (messages taken, steps found twice)."""
    if covered is None or not part.is_dir():   # an older ledger: no count to go on
        return 0, 0
    seen = taken = dups = 0
    synced = set()
    for path, (_run, sim, seq, count, epoch, lost) in bags.iter_deliveries(part):
        if path not in synced:   # flushed by the killed process: make it durable
            fsync_file(path)
            synced.add(path)
        seen += 1
        if seen <= covered:
            continue
        admission = ledgers.admit(sim, seq, count, epoch, lost)
        dups += admission.skip
        taken += 1
    return taken, dups


def main(args=None) -> int:
    # (rclpy.experimental.EventsExecutor ignores SIGINT/SIGTERM in Jazzy's wheels)
    return graph.run_node('recorder', Recorder, on_exit=Recorder.close, args=args)


if __name__ == '__main__':
    sys.exit(main())
