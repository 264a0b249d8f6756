"""Write rosbag2 bags (metadata.yaml + MCAP files) with the ``mcap`` library's Writer.

Each ``.mcap`` uses the ``ros2`` profile as rosbag2 Jazzy writes it
(rosbag2_storage_mcap/src/mcap_storage.cpp): ``ros2msg`` schemas with our own types' full
definitions, ``cdr`` channels whose metadata carries ``offered_qos_profiles`` (v9 YAML,
see ``typestore``) and ``topic_type_hash`` (RIHS01), zstd-compressed chunks with their
CRCs, the data-section and summary CRCs, and a ``rosbag2`` metadata record whose one key,
``serialized_metadata``, is the bag's metadata (version 9, ``ros_distro`` included).
``metadata.yaml`` is version 9 with rosbag2's keys in rosbag2's order
(rosbag2_storage/include/rosbag2_storage/yaml.hpp, convert<BagMetadata>::encode). On top
of the mcap Writer:

* **size split**: ``BagWriter`` rolls to a new file ``<name>_<i>.mcap`` when the current
  one passes ``max_bag_size`` and lists all files in ``metadata.yaml``
  (``relative_file_paths`` + ``files``), like rosbag2's split. Every file repeats the
  schemas and channels, so each one is a valid MCAP on its own.
* **crash safety**: the chunk size and a maximum chunk age are configurable and every
  closed chunk, whether closed by size or by ``flush()``, is written and fsynced at once,
  so after ``kill -9`` or a power cut the file holds every chunk closed before it (no
  summary/footer). ``synced`` counts those fsyncs and ``durable_messages`` the messages
  they cover: a message is durable only once its chunk is on disk.
* **disk errors**: ENOSPC, EIO, ... raise ``rpe_core.disk.DiskError`` naming the file and
  what is durable; nothing is retried. ``metadata.yaml`` is rewritten at open, at every
  split and at close. ``recover()`` (``bag_tool recover``) turns such a bag into a
  complete one.
"""
from __future__ import annotations

import os
import pathlib
import time
from collections import Counter
from dataclasses import dataclass
from io import StringIO

from ..disk import DiskError, is_disk_error
from ..integrity import write_durably
from .errors import BagError
from .typestore import (BAG_VERSION, ROS_DISTRO, dump_qos, message_definition, qos_profiles,
                        type_hash, yaml_dump)

_MESSAGE_RECORD_OVERHEAD = 31    # opcode 1 + length 8 + channel 2 + sequence 4 + 2 times 8


@dataclass
class Topic:
    """One recorded topic (a connection): what every file's schema and channel say."""

    id: int                  # 1-based, the same channel id in every file of the bag
    topic: str
    msgtype: str
    msgdef: str              # the schema text
    schema_encoding: str     # ros2msg | ros2idl
    digest: str              # RIHS01 type hash ('' when unknown)
    qos: list                # offered_qos_profiles, v9 maps (metadata.yaml)
    qos_text: str            # the same as a YAML string (the MCAP channel's)


class _CountingFile:
    """A binary file that counts the bytes written: mcap's Writer asks for tell(), and a
    BufferedWriter's tell() costs more than writing a message."""

    def __init__(self, path: pathlib.Path):
        self.file = path.open('xb')
        self.position = 0

    def write(self, data) -> int:
        self.position += len(data)
        return self.file.write(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        self.file.flush()

    def sync(self) -> None:
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()


class _McapFile:
    """One .mcap file of a bag: mcap's Writer plus chunk-age and pending-size tracking."""

    def __init__(self, path: pathlib.Path, compress: bool, chunk_size: int):
        from importlib.metadata import version

        from mcap.writer import CompressionType, Writer
        self.path = path
        self.stream = _CountingFile(path)
        self.writer = Writer(self.stream, chunk_size=chunk_size,
                             compression=CompressionType.ZSTD if compress
                             else CompressionType.NONE,
                             enable_crcs=True, enable_data_crcs=True)
        self.writer.start(profile='ros2', library=f'mcap-python-{version("mcap")}/rpe-ros')
        self.stream.sync()       # the header is on disk: the file is an MCAP from the start
        self.schema_ids = {}     # msgtype -> schema id
        self.channel_ids = {}    # Topic.id -> channel id
        self.sequence = Counter()
        self.on_disk = self.stream.position
        self.pending = 0         # message bytes in the open chunk
        self.chunk_opened = time.monotonic()

    def register(self, t: Topic) -> None:
        if t.msgtype not in self.schema_ids:
            self.schema_ids[t.msgtype] = self.writer.register_schema(
                t.msgtype, t.schema_encoding, t.msgdef.encode())
        self.channel_ids[t.id] = self.writer.register_channel(
            t.topic, 'cdr', self.schema_ids[t.msgtype],
            {'offered_qos_profiles': t.qos_text, 'topic_type_hash': t.digest})

    def write(self, t: Topic, timestamp: int, data) -> bool:
        """Add a message; True when it closed a full chunk, now on disk with every
        message before it."""
        self.sequence[t.id] += 1
        self.writer.add_message(self.channel_ids[t.id], timestamp, bytes(data), timestamp,
                                self.sequence[t.id] & 0xFFFFFFFF)
        self.pending += _MESSAGE_RECORD_OVERHEAD + len(data)
        if self.stream.position != self.on_disk:    # mcap closed a full chunk
            self._chunk_closed()
            return True
        return False

    def _chunk_closed(self) -> None:
        self.stream.sync()
        self.on_disk = self.stream.position
        self.pending = 0
        self.chunk_opened = time.monotonic()

    def close_chunk(self) -> bool:
        """Close the open chunk (when it holds messages) and fsync it; True when
        something new reached the disk."""
        if self.pending:
            self.writer.flush()
        if self.stream.position == self.on_disk:
            self.chunk_opened = time.monotonic()
            return False
        self._chunk_closed()
        return True

    def size(self) -> int:
        """Bytes written plus the open chunk's (uncompressed) message bytes."""
        return self.on_disk + self.pending

    def close(self, serialized_metadata: str) -> None:
        self.writer.flush()
        self.writer.add_metadata('rosbag2', {'serialized_metadata': serialized_metadata})
        self.writer.finish()
        self.stream.sync()
        self.stream.close()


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
        self.connections: list[Topic] = []
        self.files = []              # dicts: path, start, end, count
        self.counts = Counter()      # Topic.id -> messages (all files)
        self.min_ts = 2**63 - 1
        self.max_ts = 0
        self._file = None
        self._file_counts = 0
        self._file_min = 2**63 - 1
        self._file_max = 0
        self._closed = False
        self.synced = 0              # fsyncs that brought new messages to disk
        self.durable_messages = 0    # messages in fsynced chunks (all files)
        self._file_written = 0       # messages of the current file, on disk or not
        self._file_durable = 0       # ... of them in fsynced chunks
        self.on_durable = None       # called after each fsync that brought messages to disk

    # -------------------------------------------------------------- lifecycle
    def open(self):
        with self._writing(self.path):
            self.path.mkdir(parents=True, exist_ok=True)
            self._open_file()
            self._write_metadata()
        return self

    def durable_text(self) -> str:
        return (f'{self.durable_messages} messages of {self.path} in fsynced chunks '
                f'({self.message_count - self.durable_messages} written after them are not)')

    def _writing(self, path):
        """A disk error while writing ``path``: DiskError naming it and what is durable."""
        return _DiskErrors(self, path)

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
        return False

    def _open_file(self):
        name = f'{self.path.name}_{len(self.files)}.mcap'
        self._file = _McapFile(self.path / name, self.compress, self.chunk_size)
        self.files.append({'path': name, 'start': 2**63 - 1, 'end': 0, 'count': 0})
        self._file_written = self._file_durable = 0
        for conn in self.connections:
            self._file.register(conn)

    def add_topic(self, topic: str, msgtype: str, qos=(), msgdef: str | None = None,
                  digest: str | None = None) -> Topic:
        """Add a connection; ``qos``: rosbags Qos objects, profile dicts (v8 or v9), or a
        channel's YAML string (v8 or v9), written as v9.
        ``msgdef``/``digest`` default to this version's definition and RIHS01 hash."""
        for conn in self.connections:
            if conn.topic == topic and conn.msgtype == msgtype:
                return conn
        if msgdef is None:
            msgdef = message_definition(msgtype)
        if digest is None:
            digest = type_hash(msgtype)
        encoding = 'ros2idl' if msgdef.startswith('=' * 80 + '\nIDL: ') else 'ros2msg'
        profiles = qos_profiles(qos)
        conn = Topic(len(self.connections) + 1, topic, msgtype, msgdef, encoding, digest,
                     profiles, dump_qos(profiles))
        self.connections.append(conn)
        with self._writing(self._file.path):
            self._file.register(conn)
        return conn

    def write(self, conn: Topic, timestamp_ns: int, data) -> None:
        """Write serialized CDR bytes as they are (no re-serialisation)."""
        if self._closed:
            raise BagError('bag writer is closed')
        with self._writing(self._file.path):
            self._file_written += 1
            closed = self._file.write(conn, timestamp_ns, data)
        if closed:
            self._now_durable()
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
        return self._file.size()

    def bytes_written(self) -> int:
        done = sum((self.path / f['path']).stat().st_size for f in self.files[:-1]
                   if (self.path / f['path']).exists())
        return done + (self.file_bytes() if self._file else 0)

    def flush(self) -> None:
        """Close the pending chunk and fsync it: it is then on disk."""
        if self._file is not None:
            with self._writing(self._file.path):
                if self._file.close_chunk():
                    self._now_durable()

    def _now_durable(self) -> None:
        """Every message written to the current file so far is in an fsynced chunk."""
        self.durable_messages += self._file_written - self._file_durable
        self._file_durable = self._file_written
        self.synced += 1
        if self.on_durable is not None:
            self.on_durable()

    @property
    def current_file(self) -> pathlib.Path | None:
        return self._file.path if self._file is not None else None

    def chunk_age(self) -> float:
        return time.monotonic() - self._file.chunk_opened if self._file else 0.0

    def _finish_file(self):
        f = self.files[-1]
        f.update(start=self._file_min, end=self._file_max, count=self._file_counts)
        self.min_ts = min(self.min_ts, self._file_min)
        self.max_ts = max(self.max_ts, self._file_max)
        with self._writing(self._file.path):
            self._file.close(self._metadata_text(inner=True))
        self._now_durable()
        self._file = None
        self._file_counts = 0
        self._file_min, self._file_max = 2**63 - 1, 0

    def split(self) -> None:
        self._finish_file()
        with self._writing(self.path):
            self._open_file()
            self._write_metadata()

    def close(self) -> None:
        if self._closed:
            return
        self._finish_file()
        self._closed = True
        with self._writing(self.path / 'metadata.yaml'):
            self._write_metadata()

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    # -------------------------------------------------------------- metadata
    def _metadata(self) -> dict:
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
        # rosbag2's keys in rosbag2's order (yaml.hpp, convert<BagMetadata>::encode)
        return {'rosbag2_bagfile_information': {
            'version': BAG_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': max(0, end - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': c.topic, 'type': c.msgtype,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': c.qos,
                                    'type_description_hash': c.digest},
                 'message_count': self.counts[c.id]}
                for c in self.connections],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f['path'] for f in self.files],
            'files': files,
            'custom_data': self.custom_data or None,
            'ros_distro': ROS_DISTRO,
        }}

    def _metadata_text(self, inner: bool = False) -> str:
        meta = self._metadata()
        out = StringIO()
        yaml_dump(meta['rosbag2_bagfile_information'] if inner else meta, out)
        return out.getvalue().strip() if inner else out.getvalue()

    def _write_metadata(self) -> None:
        text = self._metadata_text()
        write_durably(self.path / 'metadata.yaml', lambda tmp: tmp.write_text(text, 'utf8'))


class _DiskErrors:
    """``BagWriter._writing``: a context that re-raises a disk error as a DiskError."""

    def __init__(self, writer: BagWriter, path):
        self.writer, self.path = writer, path

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if exc is not None and is_disk_error(exc) and not isinstance(exc, DiskError):
            raise DiskError.of(exc, self.path, self.writer.durable_text()) from None
        return False
