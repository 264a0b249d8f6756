"""Bag upkeep: ``bag info`` (from the summary when a file has one, plus the steps stored
twice, by (sim, epoch, seq)) and ``recover`` (a complete copy of a killed or truncated
bag)."""
from __future__ import annotations

import pathlib
import shutil
import time
from collections import Counter

from .errors import BagError
from .load import LoadReport
from .reader import bag_files, iter_scans, read_metadata, read_summary, scan_mcap
from .writer import BagWriter


def _file_info(f: pathlib.Path) -> dict:
    """One file's topics, counts, times and chunk compression: from its summary when it
    has one (no chunk is decompressed), else from a lenient scan of its data section."""
    summary = read_summary(f)
    if summary is not None and summary.statistics is not None:
        st = summary.statistics
        topics = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            topics[cid] = (ch.topic, schema.name if schema else '?', ch.message_encoding,
                           int(st.channel_message_counts.get(cid, 0)))
        n = int(st.message_count)
        return {'topics': topics, 'messages': n, 'complete': True, 'problems': [],
                'start': int(st.message_start_time) if n else None,
                'end': int(st.message_end_time) if n else None,
                'compression': {c.compression for c in summary.chunk_indexes}}
    scan = scan_mcap(f)
    counts = Counter(scan.channel.tolist())
    topics = {cid: (topic, scan.schemas.get(sid, ('?',))[0], enc, counts.get(cid, 0))
              for cid, (topic, sid, enc, _m) in scan.channels.items()}
    has = bool(scan.log_time.size)
    return {'topics': topics, 'messages': int(scan.channel.size),
            'complete': scan.complete and not scan.chunks_skipped, 'problems': scan.problems,
            'start': int(scan.log_time.min()) if has else None,
            'end': int(scan.log_time.max()) if has else None,
            'compression': set(scan.compression)}


def bag_info(path, duplicates: bool = False) -> dict:
    """rosbag2-style summary. Counts come from each file's summary, or, for a file without
    one (recorder killed, file cut short), from scanning it; metadata.yaml supplies the
    distro and version when present. ``duplicates``: also read every Transitions message
    and count the steps stored twice (``transition_duplicates``)."""
    path = pathlib.Path(path)
    files, problems = bag_files(path)
    meta = read_metadata(path) if path.is_dir() else None
    topics, total, tmin, tmax, complete, comp = {}, 0, None, None, True, set()
    for f in files:
        try:
            fi = _file_info(f)
        except BagError as exc:
            problems.append(str(exc))
            continue
        complete &= fi['complete']
        problems.extend(f'{f.name}: {p}' for p in fi['problems'])
        for topic, name, enc, count in fi['topics'].values():
            t = topics.setdefault(topic, {'name': topic, 'type': name, 'count': 0,
                                          'serialization_format': enc})
            t['count'] += count
        total += fi['messages']
        if fi['start'] is not None:
            tmin = fi['start'] if tmin is None else min(tmin, fi['start'])
            tmax = fi['end'] if tmax is None else max(tmax, fi['end'])
        comp |= fi['compression']
    return {'path': str(path), 'files': [f.name for f in files],
            'bag_size': sum(f.stat().st_size for f in files),
            'storage_id': 'mcap',
            'ros_distro': (meta or {}).get('ros_distro', ''),
            'version': (meta or {}).get('version'),
            'duration_ns': (tmax - tmin) if tmin is not None else 0,
            'start_ns': tmin or 0, 'end_ns': tmax or 0, 'messages': total,
            'topics': sorted(topics.values(), key=lambda t: t['name']),
            'compression': sorted(comp - {''}),
            'complete': complete, 'has_metadata': meta is not None, 'problems': problems,
            **(transition_duplicates(path) if duplicates else {})}


def iter_deliveries(path):
    """(file, (run_id, sim, seq, count, sim_epoch, declared_lost)) of every well-formed
    Transitions message of a bag (or one .mcap file), in recording order, read leniently
    (an unfinished file yields its complete chunks)."""
    from ..transport.wire import peek_transitions_delivery
    from .typestore import TRANSITIONS
    for scan in iter_scans(path):
        ids = {cid for cid, (_t, sid, _e, _m) in scan.channels.items()
               if scan.schemas.get(sid, ('',))[0] == TRANSITIONS}
        for i in range(len(scan.channel)):
            if int(scan.channel[i]) in ids:
                try:
                    yield scan.path, peek_transitions_delivery(scan.data(i))
                except ValueError:
                    continue


def transition_duplicates(path) -> dict:
    """``transition_steps``: steps in the bag's Transitions messages; ``duplicate_steps``:
    those of a message whose (sim, epoch, seq) an earlier one had (each sim's stream is
    recorded once, so this is 0 unless a step was written twice)."""
    seen, steps, dups = set(), 0, 0
    for _file, (_run, sim, seq, count, epoch, _lost) in iter_deliveries(path):
        steps += count
        if epoch == 0:          # an unsequenced publisher: no key to compare
            continue
        key = (sim, epoch, seq)
        if key in seen:
            dups += count
        seen.add(key)
    return {'transition_steps': steps, 'duplicate_steps': dups}


def _fmt_size(n: int) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.1f} {unit}' if unit != 'B' else f'{n} B'
        n /= 1024
    return f'{n}'


def _fmt_time(ns: int) -> str:
    t = time.localtime(ns // 10**9)
    return f'{time.strftime("%b %e %Y %H:%M:%S", t)}.{ns % 10**9:09d} ' \
           f'({ns // 10**9}.{ns % 10**9:09d})'


def format_info(info: dict) -> str:
    """The text ``ros2 bag info`` prints (rosbag2's layout)."""
    lines = []
    files = info['files']
    lines.append(f"Files:             {files[0] if files else ''}")
    lines.extend(f'                   {f}' for f in files[1:])
    lines.append(f"Bag size:          {_fmt_size(info['bag_size'])}")
    lines.append(f"Storage id:        {info['storage_id']}")
    if info.get('ros_distro'):
        lines.append(f"ROS Distro:        {info['ros_distro']}")
    d = info['duration_ns']
    lines.append(f'Duration:          {d // 10**9}.{d % 10**9:09d}s')
    lines.append(f"Start:             {_fmt_time(info['start_ns'])}")
    lines.append(f"End:               {_fmt_time(info['end_ns'])}")
    lines.append(f"Messages:          {info['messages']}")
    topics = info['topics']
    width = max((len(t['name']) for t in topics), default=0)
    twidth = max((len(t['type']) for t in topics), default=0)
    for i, t in enumerate(topics):
        head = 'Topic information: ' if i == 0 else ' ' * 19
        lines.append(f"{head}Topic: {t['name']:<{width}} | Type: {t['type']:<{twidth}} | "
                     f"Count: {t['count']} | Serialization Format: "
                     f"{t['serialization_format']}")
    if not topics:
        lines.append('Topic information: ')
    if info.get('compression'):
        lines.append(f"Chunk compression: {', '.join(info['compression'])}")
    if info.get('transition_steps'):
        lines.append(f"Transitions:       {info['transition_steps']} steps, "
                     f"{info['duplicate_steps']} duplicate (same sim, epoch, seq)")
    if not info['complete'] or not info['has_metadata']:
        lines.append('Status:            INCOMPLETE (recorder killed or file damaged); '
                     'counts above are the readable part. Fix with: '
                     'ros2 run rpe_replay_node bag_tool recover BAG')
    for p in info['problems']:
        lines.append(f'  ! {p}')
    return '\n'.join(lines)


# ----------------------------------------------------------------------------- recover
def recover(bag, out=None, in_place: bool = False, max_bag_size: int = 0) -> dict:
    """Write a complete copy of a damaged bag: every message of its complete chunks, a
    fresh summary/index per file and a fresh metadata.yaml.

    ``out`` defaults to ``<bag>-recovered``; ``in_place`` replaces the bag (the damaged
    files are moved aside to ``<bag>.damaged`` and removed after success).
    """
    bag = pathlib.Path(bag)
    files, problems = bag_files(bag)
    meta = read_metadata(bag) if bag.is_dir() else None
    name = bag.name if bag.is_dir() else bag.stem
    if in_place:
        target = bag.with_name(name + '.recovering')
    else:
        target = pathlib.Path(out) if out else bag.with_name(name + '-recovered')
    hashes = {}
    for t in (meta or {}).get('topics_with_message_count') or []:
        tm = t.get('topic_metadata', {})
        hashes[(tm.get('name'), tm.get('type'))] = tm.get('type_description_hash')
    writer = BagWriter(target, max_bag_size=max_bag_size,
                       custom_data=(meta or {}).get('custom_data') or {'recovered_from':
                                                                       str(bag)})
    writer.open()
    counts = Counter()
    report = LoadReport()
    try:
        for scan in iter_scans(bag, report):
            conns = {}
            for cid, (topic, sid, enc, m) in scan.channels.items():
                sname, _e, sdata = scan.schemas.get(sid, ('', '', ''))
                if not sname or enc != 'cdr':
                    continue
                digest = m.get('topic_type_hash') or hashes.get((topic, sname))
                conns[cid] = writer.add_topic(topic, sname, m.get('offered_qos_profiles', ''),
                                              msgdef=sdata, digest=digest)
            for i in range(scan.channel.size):
                conn = conns.get(int(scan.channel[i]))
                if conn is None:
                    counts['<dropped: unknown channel>'] += 1
                    continue
                writer.write(conn, int(scan.log_time[i]), scan.data(i))
                counts[conn.topic] += 1
    finally:
        writer.close()
    if in_place:
        backup = bag.with_name(name + '.damaged')
        bag.rename(backup)
        target.rename(bag)
        # rename the files inside to match the bag's own name
        shutil.rmtree(backup)
        target = bag
        _rename_files(bag, name + '.recovering', name)
    return {'out': str(target), 'messages': sum(counts.values()), 'topics': dict(counts),
            'problems': problems + report.problems}


def _rename_files(bag: pathlib.Path, old: str, new: str):
    meta_path = bag / 'metadata.yaml'
    text = meta_path.read_text()
    for p in bag.glob(f'{old}_*.mcap'):
        p.rename(bag / p.name.replace(old, new, 1))
    meta_path.write_text(text.replace(f'{old}_', f'{new}_'))


