"""Load a bag's transitions (validated, into a TransitionBatch), restore recorded
priorities, and iterate its raw messages. Bag content is data, never code: nothing here
unpickles or evaluates anything."""
from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np

from ..replay.api import TransitionBatch
from .decode import decode_strings, decode_transitions, gather_elems
from .errors import BagError
from .reader import iter_scans
from .typestore import PRIORITY_UPDATE, REPLAY_STATS, TRANSITIONS, bag_typestore, schema_readable


def _empty_batch(obs_dim: int = 0, act_dim: int = 0) -> TransitionBatch:
    f = np.float32
    return TransitionBatch(np.zeros((0, obs_dim), f), np.zeros((0, act_dim), f),
                           np.zeros(0, f), np.zeros((0, obs_dim), f), np.zeros(0, f),
                           np.zeros(0, f))


@dataclass
class LoadReport:
    loaded: int = 0                               # transitions returned
    skipped: int = 0                              # transitions (or unreadable messages) dropped
    reasons: dict = field(default_factory=dict)   # reason -> count (same unit as skipped)
    messages: int = 0                             # Transitions messages read
    ignored: dict = field(default_factory=dict)   # msgtype -> messages not used
    problems: list = field(default_factory=list)  # file-level: truncation, corrupt chunks
    chunks_skipped: int = 0                       # corrupt chunks skipped (see problems)
    files: int = 0
    env_id: str = ''
    obs_dim: int = 0
    act_dim: int = 0
    priorities_restored: int = 0
    unauthenticated: dict = field(default_factory=dict)   # msgtype -> messages refused (key)

    def add(self, reason: str, n: int):
        if n:
            self.skipped += int(n)
            self.reasons[reason] = self.reasons.get(reason, 0) + int(n)

    def summary(self) -> str:
        s = f'loaded {self.loaded} transitions from {self.messages} messages'
        if self.skipped:
            s += f'; skipped {self.skipped}: ' + ', '.join(
                f'{v} {k}' for k, v in sorted(self.reasons.items(), key=lambda kv: -kv[1]))
        if self.unauthenticated:
            s += '; unauthenticated (ignored): ' + ', '.join(
                f'{v} {k.rsplit("/", 1)[-1]}' for k, v in sorted(self.unauthenticated.items()))
        if self.problems:
            s += '; problems: ' + '; '.join(self.problems)
        return s


# The signer each steering type must come from (rpe_core.transport.auth)
SIGNERS = {PRIORITY_UPDATE: 'learner', REPLAY_STATS: 'replay'}


def _bag_message_class(name: str, fields):
    """A stand-in for the rclpy class of ``name`` (``rpe_interfaces/msg/X``): named ``X``,
    with its fields in the bag schema's order and rosidl's kinds, so that
    ``auth.compute_mac_walking`` encodes a message decoded from the bag as its signer's
    rclpy message encoded."""
    kinds = {}
    for fname, (nodetype, detail) in fields:
        base = detail[0] if nodetype == 1 else None
        kinds[fname] = {'float32': 'float', 'float64': 'double'}.get(base, str(base))
    return type(name.rsplit('/', 1)[-1], (), {
        'get_fields_and_field_types': classmethod(lambda cls: dict(kinds))})


def _as_signed(msg, cls, fields):
    """The values of ``msg`` (rosbags) as rclpy holds them: a sequence of numbers as its
    bytes (rclpy's array.array), of booleans as a list; everything else as it is."""
    out = cls()
    for fname, (nodetype, detail) in fields:
        value = getattr(msg, fname)
        if nodetype == 4 and isinstance(value, np.ndarray):
            value = value.tolist() if value.dtype == np.bool_ else \
                memoryview(np.ascontiguousarray(value)).cast('B')
        setattr(out, fname, value)
    return out


def _verified(key: bytes, name: str, store, msg) -> bool:
    """Whether ``msg`` of type ``name`` carries a valid MAC of the run's key, signed by
    the node that sends this type (``SIGNERS``)."""
    import hmac

    from ..transport.auth import compute_mac_walking
    fields = store.fielddefs[name][1]
    mac = bytes(np.asarray(getattr(msg, 'mac', b''), np.uint8))
    if not mac or str(getattr(msg, 'auth_sender', '')).rsplit('/', 1)[-1] != SIGNERS[name]:
        return False
    signed = _as_signed(msg, _bag_message_class(name, fields), fields)
    return hmac.compare_digest(mac, compute_mac_walking(key, str(msg.run_id), signed))


def load_transitions(bag_path, obs_dim: int | None = None, act_dim: int | None = None,
                     env_id: str | None = None, topics=None, with_priorities: bool = True,
                     key: bytes | None = None):
    """Load every valid transition of a bag.

    Returns ``(TransitionBatch, priorities or None, LoadReport)``: actions as recorded,
    normalised to [-1, 1]; terminated/truncated as float32 0/1. ``priorities`` is a
    float32 array aligned with the transitions (NaN where none was recorded) restored
    from the bag's PriorityUpdate messages (see ``restore_priorities``), or None when the
    bag has none. Dims/env given: other messages are skipped with a reason; not given:
    the first valid message sets them. Raises BagError only when nothing is readable.
    ``key``: the run's key (a keyed run's bag); the PriorityUpdate and ReplayStats messages
    the priorities and the capacity come from must then carry its MAC, by the learner and
    the replay: the others are counted (``report.unauthenticated``) and ignored.
    (Transitions are checked before they are recorded.)
    """
    report = LoadReport()
    parts = []                     # (TransitionBatch, global transition indices)
    raw_total = 0                  # transitions in the bag's order, including skipped ones
    kept_index = []                # raw index of every kept transition
    prio_msgs = []                 # (log_time, generation, indices, priorities)
    capacity = None
    want_dims = (obs_dim, act_dim)
    topics = set(topics) if topics else None
    any_file = False
    for scan in iter_scans(bag_path, report):
        any_file = True
        by_type = defaultdict(list)
        for cid, (topic, sid, enc, _meta) in scan.channels.items():
            name = scan.schemas.get(sid, ('', '', ''))[0]
            by_type[name].append((cid, topic, sid, enc))
        chan_type = {cid: scan.schemas.get(sid, ('?',))[0]
                     for cid, (_t, sid, _e, _m) in scan.channels.items()}
        # ignored/unknown types
        if scan.channel.size:
            uniq, cnt = np.unique(scan.channel, return_counts=True)
            for cid, c in zip(uniq.tolist(), cnt.tolist()):
                t = chan_type.get(cid)
                if t is None:
                    report.add('messages on an undeclared channel', c)
                elif t != TRANSITIONS:
                    report.ignored[t] = report.ignored.get(t, 0) + c
        tcids = []
        for cid, topic, sid, enc in by_type.get(TRANSITIONS, []):
            n = int(np.count_nonzero(scan.channel == cid))
            if topics is not None and topic not in topics:
                report.ignored[TRANSITIONS + f' on {topic}'] = n
                continue
            if enc != 'cdr':
                report.add(f'messages with encoding {enc!r} (not cdr)', n)
                continue
            if not schema_readable(TRANSITIONS, scan.schemas[sid][2]):
                report.add('messages whose Transitions definition differs from this '
                           'version', n)
                continue
            tcids.append(cid)
        if with_priorities:
            for name, target in ((PRIORITY_UPDATE, 'p'), (REPLAY_STATS, 's')):
                for cid, topic, sid, enc in by_type.get(name, []):
                    if enc != 'cdr':
                        continue
                    try:
                        store = bag_typestore(name, scan.schemas[sid][2])
                    except Exception:  # noqa: BLE001 - an unparsable schema
                        report.problems.append(f'{name} messages with an unreadable schema '
                                               'skipped')
                        continue
                    for i in np.nonzero(scan.channel == cid)[0]:
                        try:
                            msg = store.deserialize_cdr(scan.data(i), name)
                        except Exception:  # noqa: BLE001
                            report.problems.append(f'undecodable {name} message skipped')
                            continue
                        if key is not None and not _verified(key, name, store, msg):
                            report.unauthenticated[name] = \
                                report.unauthenticated.get(name, 0) + 1
                            continue
                        if target == 'p':
                            prio_msgs.append((int(scan.log_time[i]), int(msg.generation),
                                              np.asarray(msg.indices, np.int64),
                                              np.asarray(msg.priorities, np.float32)))
                        elif msg.capacity:
                            capacity = int(msg.capacity)
        sel = np.nonzero(np.isin(scan.channel, tcids))[0] if tcids else np.zeros(0, np.int64)
        report.messages += sel.size
        if sel.size == 0:
            continue
        off, length = scan.offset[sel], scan.length[sel]
        d = decode_transitions(scan.buf, off, length)
        ok, count = d['ok'], d['count']
        # one "transition index" per message row, in the bag's order (for priorities)
        plausible = np.where(ok, count, 1)
        starts = raw_total + np.concatenate([[0], np.cumsum(plausible)[:-1]]).astype(np.int64)
        raw_total += int(plausible.sum())
        report.add('messages with another CDR encapsulation (big-endian/XCDR2)',
                   int(np.count_nonzero(d['bad_encap'])))
        report.add('corrupt messages (fields run past the message end)',
                   int(np.count_nonzero(~ok & ~d['bad_encap'])))
        f = d['fields']
        consistent = ((f['obs'][1] == count * d['obs_dim'])
                      & (f['next_obs'][1] == count * d['obs_dim'])
                      & (f['action'][1] == count * d['act_dim'])
                      & (f['reward'][1] == count) & (f['terminated'][1] == count)
                      & (f['truncated'][1] == count))
        bad = ok & ~consistent
        report.add('transitions in messages whose array lengths do not match count/dims',
                   int(count[bad].sum()))
        ok &= consistent
        ok &= count > 0
        if env_id is not None:
            envs = decode_strings(scan.buf, d['data'], d['env_pos'], d['env_len'], ok)
            wrong = ok & (envs != env_id)
            for e in set(envs[wrong].tolist()):
                report.add(f'transitions from env {e!r} (expected {env_id!r})',
                           int(count[wrong & (envs == e)].sum()))
            ok &= ~wrong
        if ok.any():
            first = int(np.nonzero(ok)[0][0])
            if want_dims[0] is None and not report.obs_dim:
                report.obs_dim = int(d['obs_dim'][first])
            if want_dims[1] is None and not report.act_dim:
                report.act_dim = int(d['act_dim'][first])
            if not report.env_id:
                report.env_id = decode_strings(scan.buf, d['data'][first:first + 1],
                                         d['env_pos'][first:first + 1],
                                         d['env_len'][first:first + 1], ok[first:first + 1])[0]
        od = want_dims[0] if want_dims[0] is not None else report.obs_dim
        ad = want_dims[1] if want_dims[1] is not None else report.act_dim
        wrong = ok & ((d['obs_dim'] != od) | (d['act_dim'] != ad))
        if wrong.any():
            for o, a in set(zip(d['obs_dim'][wrong].tolist(), d['act_dim'][wrong].tolist())):
                w = wrong & (d['obs_dim'] == o) & (d['act_dim'] == a)
                report.add(f'transitions with obs_dim={o}, act_dim={a} (expected '
                           f'obs_dim={od}, act_dim={ad})', int(count[w].sum()))
            ok &= ~wrong
        if not ok.any():
            continue
        idx = np.nonzero(ok)[0]
        cnt = count[idx]
        # group by count K: the arrays of every message of a group have the same shape
        for k in np.unique(cnt).tolist():
            g = idx[cnt == k]
            base = d['data'][g]

            def rows(name, n, dtype, _g=g, _base=base):
                return gather_elems(scan.buf, _base + f[name][0][_g], n, dtype)
            arr = TransitionBatch(
                obs=rows('obs', k * od, np.float32).reshape(-1, od),
                action=rows('action', k * ad, np.float32).reshape(-1, ad),
                reward=rows('reward', k, np.float32).reshape(-1),
                next_obs=rows('next_obs', k * od, np.float32).reshape(-1, od),
                terminated=rows('terminated', k, np.uint8).reshape(-1).astype(np.float32),
                truncated=rows('truncated', k, np.uint8).reshape(-1).astype(np.float32))
            gidx = (starts[g][:, None] + np.arange(k)).reshape(-1)
            parts.append((arr, gidx))
    if not any_file:
        raise BagError(f'{bag_path}: no readable .mcap file')
    od = obs_dim if obs_dim is not None else report.obs_dim
    ad = act_dim if act_dim is not None else report.act_dim
    report.obs_dim, report.act_dim = int(od or 0), int(ad or 0)
    if not parts:
        out = _empty_batch(report.obs_dim, report.act_dim)
        gidx = np.zeros(0, np.int64)
    else:
        gidx = np.concatenate([g for _, g in parts])
        # one group of equal K in bag order needs neither a concatenation nor a reorder
        order = None if np.all(gidx[1:] > gidx[:-1]) else np.argsort(gidx, kind='stable')
        if order is not None:
            gidx = gidx[order]
        out = TransitionBatch.concat(p for p, _ in parts)
        if order is not None:
            out = out.take(order)
        # drop transitions with non-finite values: never feed NaN/inf silently
        finite = (np.isfinite(out.obs).all(1) & np.isfinite(out.next_obs).all(1)
                  & np.isfinite(out.action).all(1) & np.isfinite(out.reward))
        flags_ok = (out.terminated <= 1) & (out.truncated <= 1)
        report.add('transitions with NaN/inf values', int(np.count_nonzero(~finite)))
        report.add('transitions with terminated/truncated not 0/1',
                   int(np.count_nonzero(finite & ~flags_ok)))
        keep = finite & flags_ok
        if not keep.all():
            out = out.take(keep)
            gidx = gidx[keep]
    report.loaded = len(out)
    priorities = None
    if prio_msgs:
        priorities = restore_priorities(prio_msgs, gidx, capacity)
        report.priorities_restored = int(np.count_nonzero(~np.isnan(priorities)))
    return out, priorities, report


def restore_priorities(prio_msgs, gidx, capacity):
    """Priorities per loaded transition from PriorityUpdate messages (last one wins).

    A PriorityUpdate names replay-buffer slots and the buffer's insert count when the batch
    was sampled (``generation``). Slot s at generation g held insert number
    j = s + C * floor((g - 1 - s) / C) (C = capacity, from a recorded ReplayStats; without
    one the buffer is taken as never wrapped: j = s). Insert j is matched with the bag's
    j-th recorded transition: exact for one sim node (the recorder and the replay node
    receive the same ordered stream); with several sims the interleaving seen by the two
    subscribers may differ slightly. Updates are applied in recorded order.
    """
    total = int(gidx.max()) + 1 if gidx.size else 0
    pri = np.full(total, np.nan, np.float32)
    for _t, gen, idx, p in sorted(prio_msgs, key=lambda x: x[0]):
        if idx.size != p.size:
            continue
        if capacity:
            j = idx + capacity * ((gen - 1 - idx) // capacity)
        else:
            j = idx.copy()
        valid = (idx >= 0) & (j >= 0) & (j < min(gen, total)) & np.isfinite(p) & (p >= 0)
        pri[j[valid]] = p[valid]
    return pri[gidx] if gidx.size else np.zeros(0, np.float32)


# ----------------------------------------------------------------------------- messages
def iter_messages(bag, topics=None, report: LoadReport | None = None):
    """Yield ``(topic, msgtype, log_time_ns, cdr_bytes, qos_yaml)`` of every readable
    message, file by file in recorded order."""
    topics = set(topics) if topics else None
    for scan in iter_scans(bag, report):
        info = {}
        for cid, (topic, sid, enc, meta) in scan.channels.items():
            name = scan.schemas.get(sid, ('', '', ''))[0]
            info[cid] = (topic, name, meta.get('offered_qos_profiles', ''), enc)
        for i in range(scan.channel.size):
            cid = int(scan.channel[i])
            if cid not in info:
                continue
            topic, name, qos, _enc = info[cid]
            if topics is not None and topic not in topics:
                continue
            yield topic, name, int(scan.log_time[i]), scan.data(i), qos


def bag_topics(bag) -> dict:
    """topic -> {'type', 'qos', 'msgdef', 'count', 'serialization_format'} from scanning."""
    out = {}
    for scan in iter_scans(bag):
        counts = Counter(scan.channel.tolist())
        for cid, (topic, sid, enc, meta) in scan.channels.items():
            name, _e, data = scan.schemas.get(sid, ('', '', ''))
            t = out.setdefault(topic, {'type': name, 'qos': meta.get('offered_qos_profiles', ''),
                                       'msgdef': data, 'count': 0,
                                       'serialization_format': enc})
            t['count'] += counts.get(cid, 0)
    return out


