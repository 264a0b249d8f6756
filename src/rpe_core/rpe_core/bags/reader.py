"""Read the MCAP files of a bag leniently, with the ``mcap`` library's stream reader.

``scan_mcap`` walks the data section record by record: the wrapper checks each record's
framing against the file size, and mcap's ``StreamReader`` parses the record. It needs
no summary, so a truncated file yields every complete chunk before the cut; a record or
chunk that fails to parse, decompress or match its CRC is skipped and counted, and the
walk goes on with the next record. The data-section CRC is checked when the file has one.
Inside a chunk, schemas and channels are parsed by mcap too; messages by a short loop
that only records each payload's offset, and the payloads stay in one numpy buffer so that
the CDR decoder reads them vectorised (mcap's ``breakup_chunk`` builds one Message object
per message: 3-4x slower on a bag of K=1 messages).

``read_summary`` returns the summary section of a complete file (no chunk is read).
"""
from __future__ import annotations

import pathlib
import re
import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO

import numpy as np

from .errors import BagError
from .typestore import MCAP_MAGIC

_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQQ')
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 2, 3, 4, 5, 6, 15


@dataclass
class McapScan:
    """What the lenient scan found in the data section of one .mcap file."""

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
    compression: set = field(default_factory=set)  # of the chunks read ('' = none)
    complete: bool = False                         # data end / footer reached
    problems: list = field(default_factory=list)
    size: int = 0

    def data(self, i: int) -> bytes:
        o = int(self.offset[i])
        return self.buf[o:o + int(self.length[i])].tobytes()


def _parse_record(raw, start: int, end: int):
    """One record of ``raw[start:end]``, parsed by mcap's StreamReader (chunks not opened)."""
    from mcap.stream_reader import StreamReader
    reader = StreamReader(BytesIO(raw[start:end]), skip_magic=True, emit_chunks=True,
                          record_size_limit=end - start)
    return next(iter(reader.records))


def _decompress(chunk) -> bytes:
    """A chunk's records, decompressed and checked against its size and CRC."""
    if chunk.compression == '':
        data = bytes(chunk.data)
    elif chunk.compression == 'zstd':
        import zstandard
        data = zstandard.ZstdDecompressor().decompress(chunk.data,
                                                       max_output_size=chunk.uncompressed_size)
    elif chunk.compression == 'lz4':
        import lz4.frame
        data = lz4.frame.decompress(chunk.data)
    else:
        raise ValueError(f'unknown chunk compression {chunk.compression!r}')
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f'uncompressed size {len(data)} != {chunk.uncompressed_size}')
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError('CRC mismatch')
    return data


class _Scanner:
    """State of one scan: schemas/channels, message payload parts and their offsets."""

    def __init__(self, scan: McapScan):
        self.scan = scan
        self.parts = []          # decompressed chunk buffers; messages point into them
        self.base = 0            # running total length of parts
        self.msgs = ([], [], [], [])   # channel, log_time, absolute offset, length
        self.top_level = False   # messages outside chunks: order by log time at the end

    def definition(self, rec) -> None:
        from mcap.records import Channel, Schema
        if isinstance(rec, Schema):
            self.scan.schemas[rec.id] = (rec.name, rec.encoding,
                                         bytes(rec.data).decode('utf8', 'replace'))
        elif isinstance(rec, Channel):
            self.scan.channels[rec.id] = (rec.topic, rec.schema_id, rec.message_encoding,
                                          dict(rec.metadata))

    def chunk(self, rec, at: int) -> None:
        scan = self.scan
        try:
            data = _decompress(rec)
            local = self.records(data, self.base)
        except Exception as exc:  # noqa: BLE001 - corrupt chunk: skip it, keep going
            scan.chunks_skipped += 1
            scan.problems.append(f'chunk at byte {at} skipped: {exc}')
            return
        self.parts.append(data)
        for dst, src in zip(self.msgs, local):
            dst.extend(src)
        self.base += len(data)
        scan.chunks += 1
        scan.compression.add(rec.compression)

    def records(self, data: bytes, base: int):
        """Messages (fast path; offsets from ``base``) and schemas/channels (mcap's parser)
        of a chunk's records."""
        out = ([], [], [], [])
        ch_l, lt_l, off_l, len_l = out
        unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
        pos, end = 0, len(data)
        defs = []
        while pos < end:
            if pos + 9 > end:
                raise ValueError('malformed records inside (record header past the end)')
            op, ln = unpack_rec(data, pos)
            body = pos + 9
            if body + ln > end:
                raise ValueError('malformed records inside (record past the end)')
            if op == _OP_MESSAGE:
                if ln < 22:
                    raise ValueError('malformed records inside (short message)')
                ch, _seq, lt, _pt = unpack_msg(data, body)
                ch_l.append(ch)
                lt_l.append(lt)
                off_l.append(base + body + 22)
                len_l.append(ln - 22)
            elif op in (_OP_SCHEMA, _OP_CHANNEL):
                defs.append(_parse_record(data, pos, body + ln))
            pos = body + ln
        for rec in defs:
            self.definition(rec)
        return out

    def top_level_message(self, raw, rec_start: int, body: int, ln: int) -> None:
        ch, _seq, lt, _pt = _MSG.unpack_from(raw, body)
        payload = bytes(raw[body + 22:body + ln])
        self.top_level = True
        self.msgs[0].append(ch)
        self.msgs[1].append(lt)
        self.msgs[2].append(self.base)
        self.msgs[3].append(len(payload))
        self.parts.append(payload)
        self.base += len(payload)

    def finish(self) -> None:
        scan = self.scan
        scan.buf = (np.frombuffer(b''.join(self.parts), dtype=np.uint8) if self.parts
                    else np.zeros(0, np.uint8))
        scan.channel = np.asarray(self.msgs[0], dtype=np.int64)
        scan.log_time = np.asarray(self.msgs[1], dtype=np.int64)
        scan.offset = np.asarray(self.msgs[2], dtype=np.int64)
        scan.length = np.asarray(self.msgs[3], dtype=np.int64)
        if self.top_level:
            order = np.argsort(scan.log_time, kind='stable')
            for name in ('channel', 'log_time', 'offset', 'length'):
                setattr(scan, name, getattr(scan, name)[order])


def scan_mcap(path) -> McapScan:
    """Read the data section of an MCAP file record by record (no summary needed).

    Stops at DataEnd/Footer, or at the first record that runs past the end of the file
    (a truncated file: everything before it is kept). A chunk that fails to decompress,
    has a bad CRC or malformed records is skipped and reported; so is any other record
    that mcap cannot parse.
    """
    path = pathlib.Path(path)
    scan = McapScan(path)
    try:
        with open(path, 'rb') as fh:
            raw = fh.read()
    except OSError as exc:
        raise BagError(f'{path}: cannot read ({exc.strerror})') from None
    scan.size = size = len(raw)
    if size < 8 or raw[:8] != MCAP_MAGIC:
        raise BagError(f'{path}: not an MCAP file (bad magic)')
    from mcap.records import Chunk, DataEnd
    state = _Scanner(scan)
    pos = 8
    while True:
        if pos == size:
            scan.problems.append('no DataEnd/Footer record: the file was not finalised')
            break
        if pos + 9 > size:
            scan.problems.append(f'file truncated ({size} bytes): the record at byte {pos} '
                                 f'is incomplete; kept {scan.chunks} complete chunk(s)')
            break
        op, ln = _REC.unpack_from(raw, pos)
        end = pos + 9 + ln
        if end > size:
            scan.problems.append(f'file truncated ({size} bytes): the record at byte {pos} '
                                 f'is incomplete; kept {scan.chunks} complete chunk(s)')
            break
        if op == _OP_FOOTER:
            scan.complete = True
            break
        if op in (_OP_SCHEMA, _OP_CHANNEL, _OP_CHUNK, _OP_DATA_END, _OP_MESSAGE):
            try:
                if op == _OP_MESSAGE:
                    if ln < 22:
                        raise ValueError('short message record')
                    state.top_level_message(raw, pos, pos + 9, ln)
                    rec = None
                else:
                    rec = _parse_record(raw, pos, end)
            except Exception as exc:  # noqa: BLE001 - skip the record, keep going
                if op == _OP_CHUNK:
                    scan.chunks_skipped += 1
                    scan.problems.append(f'chunk at byte {pos} skipped: {exc}')
                else:
                    scan.problems.append(f'corrupt record at byte {pos} skipped ({exc})')
                pos = end
                continue
            if isinstance(rec, Chunk):
                state.chunk(rec, pos)
            elif isinstance(rec, DataEnd):
                if (rec.data_section_crc and not scan.chunks_skipped
                        and zlib.crc32(raw[:pos]) != rec.data_section_crc):
                    scan.problems.append('data section CRC mismatch: a record outside the '
                                         'chunks (schema, channel, index) is damaged')
                scan.complete = True
                break
            elif rec is not None:
                state.definition(rec)
        pos = end
    state.finish()
    return scan


def read_summary(path):
    """The summary section of a complete MCAP file (mcap's reader), or None when the file
    has none, is truncated or its footer is unreadable."""
    from mcap.reader import make_reader
    try:
        with open(path, 'rb') as fh:
            fh.seek(0, 2)
            if fh.tell() < 16:
                return None
            fh.seek(-8, 2)
            if fh.read(8) != MCAP_MAGIC:
                return None
            fh.seek(0)
            return make_reader(fh).get_summary()
    except Exception:  # noqa: BLE001 - no usable summary: the caller scans instead
        return None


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
            p = _inside(bag, rel)
            if p.is_file():
                files.append(p)
            else:
                problems.append(f'{rel}: listed in metadata.yaml but missing')
    listed = set(files)
    for p in sorted(bag.glob('*.mcap'), key=_split_key):
        _inside(bag, p.name)       # a link to a file elsewhere is refused too
        if p not in listed:
            if meta is not None:
                problems.append(f'{p.name}: not listed in metadata.yaml, read anyway')
            files.append(p)
    if not files:
        raise BagError(f'{bag}: no .mcap file in the bag')
    return files, problems


def _inside(bag: pathlib.Path, rel) -> pathlib.Path:
    """``bag / rel``, a file of the bag: BagError when ``rel`` is not a relative path
    that stays in the bag directory once resolved (absolute, ``..``, a symbolic link to
    a file elsewhere), so metadata.yaml can never make a reader open another file."""
    if not isinstance(rel, str) or not rel or pathlib.PurePath(rel).is_absolute():
        raise BagError(f'{bag}: metadata.yaml lists {str(rel)[:120]!r}, not a path relative '
                       'to the bag')
    root = bag.resolve()
    path = (bag / rel).resolve()
    if path.parent != root and root not in path.parents:
        raise BagError(f'{bag}: {rel[:120]!r} resolves to {str(path)[:200]}, outside the bag '
                       'directory')
    return bag / rel


def _split_key(p: pathlib.Path):
    m = re.search(r'_(\d+)\.mcap$', p.name)
    return (int(m.group(1)) if m else -1, p.name)


def iter_scans(bag, report=None):
    """Scan every file of a bag in order; file-level problems go into ``report``."""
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
            report.chunks_skipped += scan.chunks_skipped
            report.problems.extend(f'{f.name}: {p}' for p in scan.problems
                                   if 'not finalised' not in p or scan.chunks == 0)
            if not scan.complete and not any('truncated' in p for p in scan.problems):
                report.problems.append(f'{f.name}: not finalised (recorder killed?); read '
                                       f'{scan.chunks} complete chunk(s)')
        yield scan
