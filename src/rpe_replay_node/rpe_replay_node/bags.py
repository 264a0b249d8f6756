"""rosbag2 / MCAP bag I/O for rpe-ros, without ROS (no rclpy import).

Writing goes through ``rosbags`` (its MCAP storage writer: ``ros2`` profile, ``ros2msg``
schemas with our own types' full definitions, ``cdr`` channels with
``offered_qos_profiles`` metadata, zstd-compressed chunks). Two things the rosbags
``Writer`` does not do are done here on top of its ``McapWriter`` storage class:

* **size split**: rosbags writes exactly one ``.mcap`` per bag. ``BagWriter`` rolls to a
  new file ``<name>_<i>.mcap`` when the current one passes ``max_bag_size`` and lists all
  files in ``metadata.yaml`` (``relative_file_paths`` + ``files``), like rosbag2's split.
  Every file repeats the schemas and channels, so each one is a valid MCAP on its own.
* **crash safety**: rosbags closes a chunk at 1 MiB of uncompressed records and keeps it
  in memory until then. ``BagWriter`` makes the chunk size and a maximum chunk age
  configurable and flushes every closed chunk to the OS, so after ``kill -9`` the file
  holds every chunk closed before the kill (no summary/footer). ``metadata.yaml`` is
  rewritten at open, at every split and at close. ``recover()`` (``bag_tool recover``)
  turns such a bag into a complete one.

Reading (``load_transitions``, ``iter_messages``, ``bag_info``) uses a lenient MCAP scanner
of the data section (header, chunks, messages): it needs no summary, so a truncated file
yields all of its complete chunks, and a corrupt chunk is skipped and counted rather than
ending the read. ``Transitions`` messages are decoded straight from their CDR bytes with
numpy (see ``_decode_transitions`` for the layout), validated field by field.

Bag content is data, never code: nothing here unpickles or evaluates anything.
"""
from __future__ import annotations

import os
import pathlib
import re
import struct
import sys
import time
import zlib
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from io import BytesIO, StringIO

import numpy as np

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd as _zstd
else:
    from backports import zstd as _zstd

TRANSITIONS = 'rpe_interfaces/msg/Transitions'
PRIORITY_UPDATE = 'rpe_interfaces/msg/PriorityUpdate'
REPLAY_STATS = 'rpe_interfaces/msg/ReplayStats'
MCAP_MAGIC = b'\x89MCAP0\r\n'
BAG_VERSION = 8            # rosbag2 metadata version of Jazzy


class BagError(ValueError):
    """A bag that cannot be read at all (missing, not a bag, no readable file)."""


# ----------------------------------------------------------------------------- types
def find_msg_dir() -> pathlib.Path:
    """rpe_interfaces' .msg directory: the ament share dir, else the source tree."""
    for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
        cand = pathlib.Path(prefix) / 'share' / 'rpe_interfaces' / 'msg'
        if any(cand.glob('*.msg')):
            return cand
    roots = []
    if os.environ.get('RPE_ROS_ROOT'):
        roots.append(pathlib.Path(os.environ['RPE_ROS_ROOT']))
    roots.extend(pathlib.Path(__file__).resolve().parents)
    for root in roots:
        cand = root / 'src' / 'rpe_interfaces' / 'msg'
        if any(cand.glob('*.msg')):
            return cand
    raise BagError('cannot find rpe_interfaces/msg (no ament share dir, no source tree)')


_TYPESTORE = None


def typestore():
    """A ROS2_JAZZY rosbags typestore with every rpe_interfaces message registered."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
        store = get_typestore(Stores.ROS2_JAZZY)
        types = {}
        for path in sorted(find_msg_dir().glob('*.msg')):
            types.update(get_types_from_msg(path.read_text(), f'rpe_interfaces/msg/{path.stem}'))
        store.register(types)
        _TYPESTORE = store
    return _TYPESTORE


def _norm_def(text: str) -> str:
    """A message definition without comments/blank lines (to compare definitions)."""
    lines = []
    for line in text.split('\n'):
        if line.startswith('=' * 10):
            break
        line = line.split('#', 1)[0].strip()
        if line:
            lines.append(' '.join(line.split()))
    return '\n'.join(lines)


def _schema_matches(msgtype: str, data: str) -> bool:
    """Whether a bag's schema for ``msgtype`` is this version's definition."""
    try:
        ours, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    except Exception:  # noqa: BLE001 - unknown type
        return False
    return _norm_def(ours) == _norm_def(data)


def qos_from_dict(d: dict):
    """A rosbags Qos from a plain dict (rclpy QoSProfile values, ints or names)."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def enum(cls, value, default):
        if value is None:
            return default
        if isinstance(value, str):
            return cls[value.upper()]
        return cls(int(value))

    def tm(value):
        if value is None:
            return QosTime(0, 0)
        if isinstance(value, dict):
            return QosTime(int(value.get('sec', 0)), int(value.get('nsec', 0)))
        return QosTime(int(value[0]), int(value[1]))

    return Qos(enum(QosHistory, d.get('history'), QosHistory.KEEP_LAST), int(d.get('depth', 10)),
               enum(QosReliability, d.get('reliability'), QosReliability.RELIABLE),
               enum(QosDurability, d.get('durability'), QosDurability.VOLATILE),
               tm(d.get('deadline')), tm(d.get('lifespan')),
               enum(QosLiveliness, d.get('liveliness'), QosLiveliness.AUTOMATIC),
               tm(d.get('liveliness_lease_duration')),
               bool(d.get('avoid_ros_namespace_conventions', False)))


def parse_qos_yaml(text: str) -> list[dict]:
    """offered_qos_profiles (v8 YAML string) -> list of dicts (safe YAML, never code)."""
    if not text:
        return []
    from ruamel.yaml import YAML
    try:
        data = YAML(typ='safe').load(text)
    except Exception:  # noqa: BLE001
        return []
    return [d for d in data if isinstance(d, dict)] if isinstance(data, list) else []


# ----------------------------------------------------------------------------- writer
_MSG_HDR = struct.Struct('<BQHIQQ')   # opcode, record length, channel, sequence, log, publish


def _make_file_writer(file_path: pathlib.Path, compress: bool, chunk_size: int):
    from rosbags.rosbag2 import storage_mcap as sm

    class _McapFile(sm.McapWriter):
        """rosbags' MCAP storage writer with a chosen file name, chunk size and flushing."""

        def __init__(self):  # noqa: D107 - mirrors McapWriter.__init__ with our path
            from collections import defaultdict as dd
            from importlib.metadata import version
            self.path = file_path
            self.bio = self.path.open('xb')
            self.bio.write(MCAP_MAGIC)
            rec = BytesIO()
            sm.write_string(rec, 'ros2')
            sm.write_string(rec, f'rosbags-{version("rosbags")}/rpe-ros')
            sm.write_record(self.bio, 0x01, rec)
            self.schemas = []
            self.channels = []
            self.chunks = []
            self.chunk = sm.PendingChunk(2**63 - 1, 0, BytesIO(), dd(list))
            self.compression = 'zstd' if compress else ''
            self.compressor = _zstd.compress if compress else (lambda x: x)
            self.message_start_time = 2**63 - 1
            self.message_end_time = 0
            self.channel_stats = {}
            self.seq = defaultdict(int)
            self.chunk_opened = time.monotonic()

        def write(self, connection, timestamp, data):
            cid = connection.id
            if timestamp < self.message_start_time:
                self.message_start_time = timestamp
            if timestamp > self.message_end_time:
                self.message_end_time = timestamp
            self.channel_stats[cid] += 1
            chunk = self.chunk
            if timestamp < chunk.message_start_time:
                chunk.message_start_time = timestamp
            if timestamp > chunk.message_end_time:
                chunk.message_end_time = timestamp
            bio = chunk.bio
            chunk.msgs[cid].append((timestamp, bio.tell()))
            self.seq[cid] += 1
            bio.write(_MSG_HDR.pack(0x05, 22 + len(data), cid, self.seq[cid] & 0xFFFFFFFF,
                                    timestamp, timestamp))
            bio.write(data)
            if bio.tell() >= chunk_size:
                self.close_chunk()

        def close_chunk(self):
            if not self.chunk.msgs and not self.chunk.bio.tell():
                return
            super().close_chunk()
            self.bio.flush()
            self.chunk_opened = time.monotonic()

        def pending_bytes(self) -> int:
            return self.chunk.bio.tell()

    return _McapFile()


class BagWriter:
    """Write a rosbag2 bag directory (metadata.yaml + one or more .mcap files).

    ``max_bag_size`` (bytes, 0 = no split) rolls to a new file; ``compression`` is
    'zstd' (chunk compression, rosbag2's ``compression_mode: ''`` storage-level MCAP
    compression) or 'none'. ``chunk_size`` is the uncompressed chunk size; ``flush()``
    closes the pending chunk (the recorder calls it periodically so that a kill loses at
    most that much).
    """

    def __init__(self, path, max_bag_size: int = 0, compression: str = 'zstd',
                 chunk_size: int = 1 << 20, custom_data: dict | None = None):
        self.path = pathlib.Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f'{self.path} exists already, not overwriting')
        if compression not in ('zstd', 'none', ''):
            raise ValueError(f"compression must be 'zstd' or 'none', got {compression!r}")
        self.compress = compression == 'zstd'
        self.max_bag_size = int(max_bag_size or 0)
        self.chunk_size = int(chunk_size)
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.connections = []        # rosbags Connection objects
        self._qos_text = {}          # connection id -> v8 qos yaml
        self.files = []              # dicts: path, start, end, count
        self.counts = Counter()      # connection id -> messages (all files)
        self.min_ts = 2**63 - 1
        self.max_ts = 0
        self._file = None
        self._file_counts = 0
        self._file_min = 2**63 - 1
        self._file_max = 0
        self._closed = False

    # -------------------------------------------------------------- lifecycle
    def open(self):
        self.path.mkdir(parents=True, exist_ok=True)
        self._open_file()
        self._write_metadata()
        return self

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
        return False

    def _open_file(self):
        name = f'{self.path.name}_{len(self.files)}.mcap'
        self._file = _make_file_writer(self.path / name, self.compress, self.chunk_size)
        self.files.append({'path': name, 'start': 2**63 - 1, 'end': 0, 'count': 0})
        for conn in self.connections:
            self._register(conn)

    def _register(self, conn):
        f = self._file
        if not any(s.name == conn.msgtype for s in f.schemas):
            f.add_msgtype(conn)
        f.add_connection(conn, self._qos_text[conn.id])

    def add_topic(self, topic: str, msgtype: str, qos=(), msgdef: str | None = None,
                  digest: str | None = None):
        """Add a connection; ``qos``: rosbags Qos objects, dicts, or a v8 YAML string."""
        from rosbags.interfaces import (Connection, ConnectionExtRosbag2, MessageDefinition,
                                        MessageDefinitionFormat)
        from rosbags.rosbag2.metadata import dump_qos_v8
        for conn in self.connections:
            if conn.topic == topic and conn.msgtype == msgtype:
                return conn
        if msgdef is None:
            msgdef, _ = typestore().generate_msgdef(msgtype, ros_version=2)
        if digest is None:
            try:
                digest = typestore().hash_rihs01(msgtype)
            except Exception:  # noqa: BLE001 - type known only from the bag's schema
                digest = ''
        if isinstance(qos, str):
            qos_text = qos
            qos_list = [qos_from_dict(d) for d in parse_qos_yaml(qos)]
        else:
            qos_list = [q if not isinstance(q, dict) else qos_from_dict(q) for q in qos]
            qos_text = dump_qos_v8(qos_list)
        fmt = (MessageDefinitionFormat.IDL if msgdef.startswith('=' * 80 + '\nIDL: ')
               else MessageDefinitionFormat.MSG)
        conn = Connection(id=len(self.connections) + 1, topic=topic, msgtype=msgtype,
                          msgdef=MessageDefinition(fmt, msgdef), digest=digest, msgcount=0,
                          ext=ConnectionExtRosbag2('cdr', qos_list), owner=self)
        self.connections.append(conn)
        self._qos_text[conn.id] = qos_text
        self._register(conn)
        return conn

    def write(self, conn, timestamp_ns: int, data) -> None:
        """Write serialized CDR bytes as they are (no re-serialisation)."""
        if self._closed:
            raise BagError('bag writer is closed')
        self._file.write(conn, timestamp_ns, data)
        self.counts[conn.id] += 1
        self._file_counts += 1
        if timestamp_ns < self._file_min:
            self._file_min = timestamp_ns
        if timestamp_ns > self._file_max:
            self._file_max = timestamp_ns
        if self.max_bag_size and self.file_bytes() >= self.max_bag_size:
            self.split()

    def file_bytes(self) -> int:
        """Bytes of the current file (written + pending uncompressed chunk)."""
        return self._file.bio.tell() + self._file.pending_bytes()

    def bytes_written(self) -> int:
        done = sum((self.path / f['path']).stat().st_size for f in self.files[:-1]
                   if (self.path / f['path']).exists())
        return done + (self.file_bytes() if self._file else 0)

    def flush(self) -> None:
        """Close the pending chunk (it is then on disk) and refresh metadata.yaml."""
        if self._file is not None:
            self._file.close_chunk()

    def chunk_age(self) -> float:
        return time.monotonic() - self._file.chunk_opened if self._file else 0.0

    def _finish_file(self):
        f = self.files[-1]
        f.update(start=self._file_min, end=self._file_max, count=self._file_counts)
        self.min_ts = min(self.min_ts, self._file_min)
        self.max_ts = max(self.max_ts, self._file_max)
        self._file.close(BAG_VERSION, self._metadata_text(inner=True))
        self._file = None
        self._file_counts = 0
        self._file_min, self._file_max = 2**63 - 1, 0

    def split(self) -> None:
        self._finish_file()
        self._open_file()
        self._write_metadata()

    def close(self) -> None:
        if self._closed:
            return
        self._finish_file()
        self._closed = True
        self._write_metadata()

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    # -------------------------------------------------------------- metadata
    def _metadata(self) -> dict:
        from rosbags.rosbag2.metadata import dump_qos_v8
        files = []
        for f in self.files:
            cur = f is self.files[-1] and self._file is not None
            start = self._file_min if cur else f['start']
            end = self._file_max if cur else f['end']
            count = self._file_counts if cur else f['count']
            if count == 0:
                start, end = 0, 0
            files.append({'path': f['path'], 'starting_time': {'nanoseconds_since_epoch': start},
                          'duration': {'nanoseconds': max(0, end - start)},
                          'message_count': count})
        starts = [f['starting_time']['nanoseconds_since_epoch'] for f in files
                  if f['message_count']]
        ends = [f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
                for f in files if f['message_count']]
        start = min(starts) if starts else 0
        end = max(ends) if ends else 0
        return {'rosbag2_bagfile_information': {
            'version': BAG_VERSION,
            'storage_identifier': 'mcap',
            'relative_file_paths': [f['path'] for f in self.files],
            'duration': {'nanoseconds': max(0, end - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': c.topic, 'type': c.msgtype,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': dump_qos_v8(
                                        c.ext.offered_qos_profiles) or self._qos_text[c.id],
                                    'type_description_hash': c.digest},
                 'message_count': self.counts[c.id]}
                for c in self.connections],
            'compression_format': '',
            'compression_mode': '',
            'files': files,
            'custom_data': self.custom_data or None,
            'ros_distro': 'jazzy',
        }}

    def _metadata_text(self, inner: bool = False) -> str:
        from ruamel.yaml import YAML
        meta = self._metadata()
        yaml = YAML(typ='safe')
        yaml.default_flow_style = False
        out = StringIO()
        yaml.dump(meta['rosbag2_bagfile_information'] if inner else meta, out)
        return out.getvalue().strip() if inner else out.getvalue()

    def _write_metadata(self) -> None:
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(self._metadata_text(), 'utf8')
        tmp.replace(self.path / 'metadata.yaml')


# ----------------------------------------------------------------------------- scanner
_REC = struct.Struct('<BQ')
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_MSG = struct.Struct('<HIQQ')
_CHUNK = struct.Struct('<QQQI')


@dataclass
class McapScan:
    """What the lenient scanner found in the data section of one .mcap file."""

    path: pathlib.Path
    schemas: dict = field(default_factory=dict)    # id -> (name, encoding, data str)
    channels: dict = field(default_factory=dict)   # id -> (topic, schema_id, encoding, meta)
    buf: np.ndarray | None = None                  # concatenated record payloads (uint8)
    channel: np.ndarray | None = None              # per message: channel id
    log_time: np.ndarray | None = None             # per message: log time (ns)
    offset: np.ndarray | None = None               # per message: data offset in buf
    length: np.ndarray | None = None               # per message: data length
    chunks: int = 0
    chunks_skipped: int = 0
    complete: bool = False                         # data end / footer reached
    problems: list = field(default_factory=list)
    size: int = 0

    def data(self, i: int) -> bytes:
        o = int(self.offset[i])
        return self.buf[o:o + int(self.length[i])].tobytes()


def _read_str(b, pos):
    (n,) = _U32.unpack_from(b, pos)
    pos += 4
    if pos + n > len(b):
        raise ValueError('string runs past the record')
    return bytes(b[pos:pos + n]).decode('utf8', 'replace'), pos + n


def _decompress(kind: str, data: bytes, size: int) -> bytes:
    if kind == '':
        return bytes(data)
    if kind == 'zstd':
        return _zstd.decompress(data)
    if kind == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f'unknown chunk compression {kind!r}')


def scan_mcap(path) -> McapScan:
    """Read the data section of an MCAP file record by record (no summary needed).

    Stops at DataEnd/Footer, or at the first record that runs past the end of the file
    (a truncated file: everything before it is kept). A chunk that fails to decompress,
    has a bad CRC or malformed records is skipped and reported.
    """
    path = pathlib.Path(path)
    scan = McapScan(path)
    try:
        with open(path, 'rb') as fh:
            raw = fh.read()
    except OSError as exc:
        raise BagError(f'{path}: cannot read ({exc.strerror})') from None
    scan.size = len(raw)
    if len(raw) < 8 or raw[:8] != MCAP_MAGIC:
        raise BagError(f'{path}: not an MCAP file (bad magic)')
    parts = []          # decompressed buffers; messages point into them
    part_base = [0]     # running total length of parts
    msgs = [[], [], [], []]  # channel, log_time, absolute offset, length

    def parse(b, start, end, base, in_chunk, out):
        """Parse records in b[start:end]; return (stop_reason, pos). Raises EOFError."""
        pos = start
        ch_l, lt_l, off_l, len_l = out
        unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
        while pos < end:
            if pos + 9 > end:
                raise EOFError(pos)
            op, ln = unpack_rec(b, pos)
            body = pos + 9
            if body + ln > end:
                raise EOFError(pos)
            if op == 0x05:
                if ln < 22:
                    raise ValueError('short message record')
                ch, _seq, lt, _pt = unpack_msg(b, body)
                ch_l.append(ch)
                lt_l.append(lt)
                off_l.append(base + body + 22)
                len_l.append(ln - 22)
            elif op == 0x03:
                (sid,) = _U16.unpack_from(b, body)
                name, p = _read_str(b, body + 2)
                enc, p = _read_str(b, p)
                data, p = _read_str(b, p)
                scan.schemas[sid] = (name, enc, data)
            elif op == 0x04:
                cid, sid = struct.unpack_from('<HH', b, body)
                topic, p = _read_str(b, body + 4)
                enc, p = _read_str(b, p)
                (n,) = _U32.unpack_from(b, p)
                p += 4
                meta, stop = {}, p + n
                while p < stop:
                    k, p = _read_str(b, p)
                    v, p = _read_str(b, p)
                    meta[k] = v
                scan.channels[cid] = (topic, sid, enc, meta)
            elif not in_chunk and op == 0x06:
                chunk(b, body, ln)
            elif not in_chunk and op in (0x0F, 0x02):
                return 'end', pos
            pos = body + ln
        return 'eof', pos

    def chunk(b, body, ln):
        try:
            _st, _et, usize, crc = _CHUNK.unpack_from(b, body)
            comp, p = _read_str(b, body + 28)
            (clen,) = _U64.unpack_from(b, p)
            p += 8
            if p + clen > body + ln:
                raise ValueError('compressed records run past the chunk')
            data = _decompress(comp, b[p:p + clen], usize)
            if len(data) != usize:
                raise ValueError(f'uncompressed size {len(data)} != {usize}')
            if crc and zlib.crc32(data) != crc:
                raise ValueError('CRC mismatch')
            local = [[], [], [], []]
            try:
                parse(data, 0, len(data), part_base[0], True, local)
            except (EOFError, struct.error, ValueError) as exc:
                raise ValueError(f'malformed records inside ({type(exc).__name__})') from None
        except Exception as exc:  # noqa: BLE001 - corrupt chunk: skip it, keep going
            scan.chunks_skipped += 1
            scan.problems.append(f'chunk at byte {body - 9} skipped: {exc}')
            return
        parts.append(data)
        part_base[0] += len(data)
        for dst, src in zip(msgs, local):
            dst.extend(src)
        scan.chunks += 1

    top = [[], [], [], []]   # messages outside chunks (offsets into raw, re-based below)
    try:
        reason, _ = parse(raw, 8, len(raw), 0, False, top)
        scan.complete = reason == 'end'
        if not scan.complete:
            scan.problems.append('no DataEnd/Footer record: the file was not finalised')
    except EOFError as exc:
        scan.problems.append(f'file truncated ({len(raw)} bytes): the record at byte '
                             f'{exc.args[0]} is incomplete; kept {scan.chunks} complete '
                             f'chunk(s)')
    except (struct.error, ValueError) as exc:
        scan.problems.append(f'corrupt record ({exc}); kept the {scan.chunks} chunk(s) '
                             f'before it')
    if top[0]:
        # top-level (unchunked) messages: copy their bytes into a trailing part
        extra = bytearray()
        for i in range(len(top[0])):
            o, n = top[2][i], top[3][i]
            top[2][i] = part_base[0] + len(extra)
            extra += raw[o:o + n]
        parts.append(bytes(extra))
        part_base[0] += len(extra)
        for dst, src in zip(msgs, top):
            dst.extend(src)
    scan.buf = np.frombuffer(b''.join(parts), dtype=np.uint8) if parts else \
        np.zeros(0, np.uint8)
    scan.channel = np.asarray(msgs[0], dtype=np.int64)
    scan.log_time = np.asarray(msgs[1], dtype=np.int64)
    scan.offset = np.asarray(msgs[2], dtype=np.int64)
    scan.length = np.asarray(msgs[3], dtype=np.int64)
    if top[0]:
        order = np.argsort(scan.log_time, kind='stable')
        for name in ('channel', 'log_time', 'offset', 'length'):
            setattr(scan, name, getattr(scan, name)[order])
    return scan


# ----------------------------------------------------------------------------- bag files
def read_metadata(bag) -> dict | None:
    """metadata.yaml's rosbag2_bagfile_information (safe YAML), or None."""
    meta_path = pathlib.Path(bag) / 'metadata.yaml'
    if not meta_path.is_file():
        return None
    from ruamel.yaml import YAML
    try:
        data = YAML(typ='safe').load(meta_path.read_text())
        info = data['rosbag2_bagfile_information']
        return info if isinstance(info, dict) else None
    except Exception:  # noqa: BLE001
        return None


def bag_files(bag) -> tuple[list[pathlib.Path], list[str]]:
    """The .mcap files of a bag (directory or a single .mcap); problems found."""
    bag = pathlib.Path(bag)
    problems = []
    if not bag.exists():
        raise BagError(f'{bag}: no such bag (file or directory not found)')
    if bag.is_file():
        return [bag], problems
    meta = read_metadata(bag)
    files = []
    if meta is None:
        problems.append('metadata.yaml missing or unreadable: using the .mcap files found')
    else:
        if meta.get('storage_identifier', 'mcap') != 'mcap':
            raise BagError(f"{bag}: storage '{meta.get('storage_identifier')}' is not "
                           'supported (mcap only)')
        if meta.get('compression_mode'):
            raise BagError(f"{bag}: compression_mode '{meta.get('compression_mode')}' "
                           'is not supported (use storage-level chunk compression)')
        for rel in meta.get('relative_file_paths') or []:
            p = bag / rel
            if p.is_file():
                files.append(p)
            else:
                problems.append(f'{rel}: listed in metadata.yaml but missing')
    listed = set(files)
    for p in sorted(bag.glob('*.mcap'), key=_split_key):
        if p not in listed:
            if meta is not None:
                problems.append(f'{p.name}: not listed in metadata.yaml, read anyway')
            files.append(p)
    if not files:
        raise BagError(f'{bag}: no .mcap file in the bag')
    return files, problems


def _split_key(p: pathlib.Path):
    m = re.search(r'_(\d+)\.mcap$', p.name)
    return (int(m.group(1)) if m else -1, p.name)


# ----------------------------------------------------------------------------- transitions
@dataclass
class TransitionArrays:
    obs: np.ndarray          # (N, obs_dim) float32
    action: np.ndarray       # (N, act_dim) float32
    reward: np.ndarray       # (N,) float32
    next_obs: np.ndarray     # (N, obs_dim) float32
    terminated: np.ndarray   # (N,) uint8
    truncated: np.ndarray    # (N,) uint8

    def __len__(self):
        return int(self.reward.shape[0])

    @classmethod
    def empty(cls, obs_dim=0, act_dim=0):
        f = np.float32
        return cls(np.zeros((0, obs_dim), f), np.zeros((0, act_dim), f), np.zeros(0, f),
                   np.zeros((0, obs_dim), f), np.zeros(0, np.uint8), np.zeros(0, np.uint8))


@dataclass
class LoadReport:
    loaded: int = 0                               # transitions returned
    skipped: int = 0                              # transitions (or unreadable messages) dropped
    reasons: dict = field(default_factory=dict)   # reason -> count (same unit as skipped)
    messages: int = 0                             # Transitions messages read
    ignored: dict = field(default_factory=dict)   # msgtype -> messages not used
    problems: list = field(default_factory=list)  # file-level: truncation, corrupt chunks
    files: int = 0
    env_id: str = ''
    obs_dim: int = 0
    act_dim: int = 0
    priorities_restored: int = 0

    def add(self, reason: str, n: int):
        if n:
            self.skipped += int(n)
            self.reasons[reason] = self.reasons.get(reason, 0) + int(n)

    def summary(self) -> str:
        s = f'loaded {self.loaded} transitions from {self.messages} messages'
        if self.skipped:
            s += f'; skipped {self.skipped}: ' + ', '.join(
                f'{v} {k}' for k, v in sorted(self.reasons.items(), key=lambda kv: -kv[1]))
        if self.problems:
            s += '; problems: ' + '; '.join(self.problems)
        return s


def _gather_u32(buf, pos):
    b = buf
    return (b[pos].astype(np.int64) | (b[pos + 1].astype(np.int64) << 8)
            | (b[pos + 2].astype(np.int64) << 16) | (b[pos + 3].astype(np.int64) << 24))


def _gather_elems(buf: np.ndarray, pos: np.ndarray, n: int, dtype) -> np.ndarray:
    """Rows of ``n`` little-endian ``dtype`` elements starting at byte offsets ``pos``."""
    dtype = np.dtype(dtype).newbyteorder('<')
    size = dtype.itemsize
    out = np.empty((pos.size, n), dtype=dtype)
    if pos.size == 0 or n == 0:
        return out
    ar = np.arange(n, dtype=np.int64)
    block = max(1, (1 << 22) // n)
    for r in range(size):
        sel = np.nonzero(pos % size == r)[0]
        if sel.size == 0:
            continue
        view = buf[r:r + ((buf.size - r) // size) * size].view(dtype)
        for s in range(0, sel.size, block):
            rows = sel[s:s + block]
            idx = (pos[rows] - r) // size
            out[rows] = view[idx[:, None] + ar]
    return out


def _decode_transitions(buf: np.ndarray, off: np.ndarray, length: np.ndarray):
    """Vectorised CDR decode of rpe_interfaces/msg/Transitions messages.

    Layout (XCDR1 / classic CDR little-endian, as rmw_fastrtps writes it): a 4-byte
    encapsulation header (00 01 00 00 = CDR_LE), then the fields; alignment is relative to
    the end of that header: a primitive of size s starts at a multiple of s; a string is
    uint32 length (incl. NUL) + bytes; a sequence is uint32 element count (aligned 4)
    followed by its elements aligned to the element size. Header = int32 sec, uint32
    nanosec, string frame_id. Then string env_id, string sim_id, uint32 obs_dim, act_dim,
    count, uint64 policy_version (align 8), uint64[] episode_id, uint32[] step_index,
    float32[] obs, action, reward, next_obs, uint8[] terminated, truncated.

    Returns a dict of per-message arrays (positions relative to the message start) and an
    ``ok`` mask; every length is bounds-checked against the message size, so a corrupt
    message is flagged, never read out of bounds.
    """
    m = off.size
    data = off + 4                     # alignment origin
    end = length - 4                   # usable bytes after the encapsulation header
    ok = length >= 4 + 12
    bad_encap = np.zeros(m, bool)
    if m:
        safe0 = np.where(length >= 4, off, 0)
        bad_encap = ((buf[safe0] != 0) | (buf[safe0 + 1] != 1)) & (length >= 4)
        ok &= ~bad_encap

    def u32(p):
        nonlocal ok
        ok &= (p + 4 <= end) & (p >= 0)
        return _gather_u32(buf, np.where(ok, data + p, 0))

    def al(p, a):
        return (p + (a - 1)) & ~np.int64(a - 1)

    p = np.full(m, 8, np.int64)
    for _ in range(3):                  # frame_id, env_id, sim_id
        p = al(p, 4)
        n = u32(p)
        if _ == 1:
            env_pos, env_len = p + 4, n
        p = p + 4 + n
    p = al(p, 4)
    obs_dim, act_dim, count = u32(p), u32(p + 4), u32(p + 8)
    p = al(p + 12, 8) + 8               # policy_version
    n_ep = u32(p)
    p = p + 4
    p = np.where(n_ep > 0, al(p, 8), p) + 8 * n_ep
    fields = {}
    for name, size in (('step_index', 4), ('obs', 4), ('action', 4), ('reward', 4),
                       ('next_obs', 4), ('terminated', 1), ('truncated', 1)):
        p = al(p, 4)
        n = u32(p)
        p = p + 4
        fields[name] = (p.copy(), n)
        p = p + size * n
    ok &= p <= end
    return {'ok': ok, 'bad_encap': bad_encap, 'data': data, 'obs_dim': obs_dim,
            'act_dim': act_dim, 'count': count, 'n_ep': n_ep, 'env_pos': env_pos,
            'env_len': env_len, 'fields': fields}


def _strings(buf, data, pos, n, ok):
    out = np.empty(pos.size, dtype=object)
    for i in range(pos.size):
        if ok[i] and n[i] > 0:
            a = int(data[i] + pos[i])
            out[i] = buf[a:a + int(n[i]) - 1].tobytes().decode('utf8', 'replace')
        else:
            out[i] = ''
    return out


def _iter_scans(bag, report: LoadReport | None = None):
    files, problems = bag_files(bag)
    if report is not None:
        report.problems.extend(problems)
        report.files = len(files)
    for f in files:
        try:
            scan = scan_mcap(f)
        except BagError as exc:
            if report is not None:
                report.problems.append(str(exc))
            continue
        if report is not None:
            report.problems.extend(f'{f.name}: {p}' for p in scan.problems
                                   if 'not finalised' not in p or scan.chunks == 0)
            if not scan.complete and not any('truncated' in p for p in scan.problems):
                report.problems.append(f'{f.name}: not finalised (recorder killed?); read '
                                       f'{scan.chunks} complete chunk(s)')
        yield scan


def load_transitions(bag_path, obs_dim: int | None = None, act_dim: int | None = None,
                     env_id: str | None = None, topics=None, with_priorities: bool = True):
    """Load every valid transition of a bag.

    Returns ``(TransitionArrays, priorities or None, LoadReport)``. ``priorities`` is a
    float32 array aligned with the transitions (NaN where none was recorded) restored
    from the bag's PriorityUpdate messages (see ``_restore_priorities``), or None when the
    bag has none. Dims/env given: other messages are skipped with a reason; not given:
    the first valid message sets them. Raises BagError only when nothing is readable.
    """
    report = LoadReport()
    parts = []                     # (TransitionArrays, global transition index start)
    raw_total = 0                  # transitions in the bag's order, including skipped ones
    kept_index = []                # raw index of every kept transition
    prio_msgs = []                 # (log_time, generation, indices, priorities)
    capacity = None
    want_dims = (obs_dim, act_dim)
    topics = set(topics) if topics else None
    any_file = False
    for scan in _iter_scans(bag_path, report):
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
            if not _schema_matches(TRANSITIONS, scan.schemas[sid][2]):
                report.add('messages whose Transitions definition differs from this '
                           'version', n)
                continue
            tcids.append(cid)
        if with_priorities:
            for name, target in ((PRIORITY_UPDATE, 'p'), (REPLAY_STATS, 's')):
                for cid, topic, sid, enc in by_type.get(name, []):
                    if enc != 'cdr' or not _schema_matches(name, scan.schemas[sid][2]):
                        continue
                    for i in np.nonzero(scan.channel == cid)[0]:
                        try:
                            msg = typestore().deserialize_cdr(scan.data(i), name)
                        except Exception:  # noqa: BLE001
                            report.problems.append(f'undecodable {name} message skipped')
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
        d = _decode_transitions(scan.buf, off, length)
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
            envs = _strings(scan.buf, d['data'], d['env_pos'], d['env_len'], ok)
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
                report.env_id = _strings(scan.buf, d['data'][first:first + 1],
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
                return _gather_elems(scan.buf, _base + f[name][0][_g], n, dtype)
            arr = TransitionArrays(
                obs=rows('obs', k * od, np.float32).reshape(-1, od),
                action=rows('action', k * ad, np.float32).reshape(-1, ad),
                reward=rows('reward', k, np.float32).reshape(-1),
                next_obs=rows('next_obs', k * od, np.float32).reshape(-1, od),
                terminated=rows('terminated', k, np.uint8).reshape(-1),
                truncated=rows('truncated', k, np.uint8).reshape(-1))
            gidx = (starts[g][:, None] + np.arange(k)).reshape(-1)
            parts.append((arr, gidx))
    if not any_file:
        raise BagError(f'{bag_path}: no readable .mcap file')
    od = obs_dim if obs_dim is not None else report.obs_dim
    ad = act_dim if act_dim is not None else report.act_dim
    report.obs_dim, report.act_dim = int(od or 0), int(ad or 0)
    if not parts:
        out = TransitionArrays.empty(report.obs_dim, report.act_dim)
        gidx = np.zeros(0, np.int64)
    else:
        gidx = np.concatenate([g for _, g in parts])
        order = np.argsort(gidx, kind='stable')
        gidx = gidx[order]

        def cat(name):
            a = np.concatenate([getattr(p, name) for p, _ in parts])
            return a[order]
        out = TransitionArrays(cat('obs'), cat('action'), cat('reward'), cat('next_obs'),
                               cat('terminated'), cat('truncated'))
        # drop transitions with non-finite values: never feed NaN/inf silently
        finite = (np.isfinite(out.obs).all(1) & np.isfinite(out.next_obs).all(1)
                  & np.isfinite(out.action).all(1) & np.isfinite(out.reward))
        flags_ok = (out.terminated <= 1) & (out.truncated <= 1)
        report.add('transitions with NaN/inf values', int(np.count_nonzero(~finite)))
        report.add('transitions with terminated/truncated not 0/1',
                   int(np.count_nonzero(finite & ~flags_ok)))
        keep = finite & flags_ok
        if not keep.all():
            out = TransitionArrays(*(getattr(out, n)[keep] for n in
                                     ('obs', 'action', 'reward', 'next_obs', 'terminated',
                                      'truncated')))
            gidx = gidx[keep]
    report.loaded = len(out)
    priorities = None
    if prio_msgs:
        priorities = _restore_priorities(prio_msgs, gidx, capacity)
        report.priorities_restored = int(np.count_nonzero(~np.isnan(priorities)))
    return out, priorities, report


def _restore_priorities(prio_msgs, gidx, capacity):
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
    for scan in _iter_scans(bag, report):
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
    for scan in _iter_scans(bag):
        counts = Counter(scan.channel.tolist())
        for cid, (topic, sid, enc, meta) in scan.channels.items():
            name, _e, data = scan.schemas.get(sid, ('', '', ''))
            t = out.setdefault(topic, {'type': name, 'qos': meta.get('offered_qos_profiles', ''),
                                       'msgdef': data, 'count': 0,
                                       'serialization_format': enc})
            t['count'] += counts.get(cid, 0)
    return out


# ----------------------------------------------------------------------------- info
def bag_info(path) -> dict:
    """rosbag2-style summary. Counts come from scanning the files (the truth even when the
    recorder was killed); metadata.yaml supplies QoS/hashes when present."""
    path = pathlib.Path(path)
    files, problems = bag_files(path)
    meta = read_metadata(path) if path.is_dir() else None
    topics, total, tmin, tmax, complete, comp = {}, 0, None, None, True, set()
    for f in files:
        try:
            scan = scan_mcap(f)
        except BagError as exc:
            problems.append(str(exc))
            continue
        complete &= scan.complete and not scan.chunks_skipped
        problems.extend(f'{f.name}: {p}' for p in scan.problems)
        counts = Counter(scan.channel.tolist())
        for cid, (topic, sid, enc, _m) in scan.channels.items():
            name = scan.schemas.get(sid, ('?',))[0]
            t = topics.setdefault(topic, {'name': topic, 'type': name, 'count': 0,
                                          'serialization_format': enc})
            t['count'] += counts.get(cid, 0)
        total += scan.channel.size
        if scan.log_time.size:
            lo, hi = int(scan.log_time.min()), int(scan.log_time.max())
            tmin = lo if tmin is None else min(tmin, lo)
            tmax = hi if tmax is None else max(tmax, hi)
        with open(f, 'rb') as fh:  # compression of the first chunk
            head = fh.read(1 << 16)
        m = re.search(rb'\x06.{8}.{28}\x04\x00\x00\x00(zstd)', head, re.S)
        comp.add('zstd' if m else ('' if scan.chunks else '?'))
    return {'path': str(path), 'files': [f.name for f in files],
            'bag_size': sum(f.stat().st_size for f in files),
            'storage_id': 'mcap',
            'ros_distro': (meta or {}).get('ros_distro', ''),
            'version': (meta or {}).get('version'),
            'duration_ns': (tmax - tmin) if tmin is not None else 0,
            'start_ns': tmin or 0, 'end_ns': tmax or 0, 'messages': total,
            'topics': sorted(topics.values(), key=lambda t: t['name']),
            'compression': sorted(comp - {'?'}),
            'complete': complete, 'has_metadata': meta is not None, 'problems': problems}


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
    files are moved to ``<bag>/.damaged/``... removed after success).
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
        for scan in _iter_scans(bag, report):
            conns = {}
            for cid, (topic, sid, enc, m) in scan.channels.items():
                sname, _e, sdata = scan.schemas.get(sid, ('', '', ''))
                if not sname or enc != 'cdr':
                    continue
                conns[cid] = writer.add_topic(topic, sname, m.get('offered_qos_profiles', ''),
                                              msgdef=sdata,
                                              digest=hashes.get((topic, sname)))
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
        import shutil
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


# ----------------------------------------------------------------------------- export
def export_d4rl(bag, out_path, obs_dim=None, act_dim=None, env_id=None) -> LoadReport:
    """Write the bag's transitions as a D4RL-style dataset (.hdf5/.h5 via h5py, or .npz).

    Keys: observations, actions, rewards, next_observations (float32), terminals,
    timeouts (bool). Attributes/extra keys: env_id, source bag, counts.
    """
    out_path = pathlib.Path(out_path)
    data, priorities, report = load_transitions(bag, obs_dim, act_dim, env_id)
    arrays = {'observations': data.obs, 'actions': data.action, 'rewards': data.reward,
              'next_observations': data.next_obs,
              'terminals': data.terminated.astype(bool),
              'timeouts': data.truncated.astype(bool)}
    if priorities is not None:
        arrays['infos/priorities'] = priorities
    attrs = {'env_id': report.env_id, 'source_bag': str(bag), 'skipped': report.skipped}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    suffix = out_path.suffix.lower()
    if suffix in ('.hdf5', '.h5'):
        import h5py
        with h5py.File(out_path, 'w') as h5:
            for k, v in arrays.items():
                h5.create_dataset(k, data=v, compression='gzip' if v.size > 4096 else None)
            for k, v in attrs.items():
                h5.attrs[k] = v
    elif suffix == '.npz':
        np.savez_compressed(out_path, **{k.replace('/', '_'): v for k, v in arrays.items()},
                            **{k: np.array(v) for k, v in attrs.items()})
    else:
        raise ValueError(f'{out_path}: use a .hdf5, .h5 or .npz file name')
    return report
