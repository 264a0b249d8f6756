"""The MCAP files the writer produces, checked with independent readers: the mcap
library's CRC validation (chunk, data-section and summary CRCs), rosbag2's channel and
metadata records (RIHS01 ``topic_type_hash`` as rosidl computes it, version 9 metadata),
rosbags and mcap_ros2 reading a fresh bag back; ``bag info`` from the summary alone."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import zlib

import numpy as np
import pytest
import yaml

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parents[1]
SAMPLE = REPO / 'bags' / 'sample_hopper'
sys.path.insert(0, str(HERE))

from rpe_core import bags  # noqa: E402
from test_bag_io import _expected, _mcap_messages, _rosbags_messages, _write_bag  # noqa: E402

FOOTER_CRC_AND_MAGIC = 4 + 8      # the footer's summary_crc field, then the closing magic


def _assert_crcs_valid(path: pathlib.Path) -> int:
    """Every CRC of an MCAP file is set and right; returns its message count."""
    from mcap.reader import make_reader
    from mcap.records import Chunk, DataEnd, Footer
    from mcap.stream_reader import StreamReader
    with open(path, 'rb') as fh:      # chunk CRCs, message by message
        reader = make_reader(fh, validate_crcs=True)
        n = sum(1 for _ in reader.iter_messages())
        summary = reader.get_summary()
    assert summary is not None and summary.statistics.message_count == n
    with open(path, 'rb') as fh:      # the whole file in order: data-section CRC at DataEnd
        records = list(StreamReader(fh, validate_crcs=True, emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert chunks and all(c.uncompressed_crc != 0 for c in chunks)
    for c in chunks:
        from mcap.stream_reader import breakup_chunk
        breakup_chunk(c, validate_crc=True)
    data_end = next(r for r in records if isinstance(r, DataEnd))
    footer = next(r for r in records if isinstance(r, Footer))
    assert data_end.data_section_crc != 0
    raw = path.read_bytes()
    data_end_at = footer.summary_start - (1 + 8 + 4)
    assert raw[data_end_at] == 0x0F
    assert zlib.crc32(raw[:data_end_at]) == data_end.data_section_crc
    # summary CRC (the MCAP spec): summary section + footer fields up to the CRC itself
    assert footer.summary_crc != 0
    assert zlib.crc32(raw[footer.summary_start:-FOOTER_CRC_AND_MAGIC]) == footer.summary_crc
    return n


def _rosidl_hash(msgtype: str) -> str:
    """The RIHS01 hash rosidl_generator_type_description wrote for ``msgtype``."""
    pkg, kind, name = msgtype.split('/')
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        f = pathlib.Path(prefix) / 'share' / pkg / kind / f'{name}.json'
        if f.is_file():
            for h in json.loads(f.read_text())['type_hashes']:
                if h['type_name'] == msgtype:
                    return h['hash_string']
    raise AssertionError(f'no rosidl type description for {msgtype}')


def test_sample_bag_passes_mcap_crc_validation():
    files = bags.bag_files(SAMPLE)[0]
    total = sum(_assert_crcs_valid(f) for f in files)
    assert total == bags.read_metadata(SAMPLE)['message_count'] > 500


def test_type_hash_is_rosidls():
    types = [f'rpe_interfaces/msg/{p.stem}' for p in bags.find_msg_dir().glob('*.msg')]
    assert len(types) >= 8
    for t in types + ['diagnostic_msgs/msg/DiagnosticArray', 'std_msgs/msg/String']:
        assert bags.type_hash(t) == _rosidl_hash(t), t
    assert bags.type_hash('alien_msgs/msg/Thing') == ''


def test_fresh_bag_crcs_rosbag2_records_and_independent_readers(tmp_path):
    from mcap.reader import make_reader
    w = _write_bag(tmp_path / 'b', n_msgs=500, k=3, max_bag_size=50_000, chunk_size=8192)
    files = bags.bag_files(tmp_path / 'b')[0]
    assert len(files) >= 2 and len(w.files) == len(files)
    assert sum(_assert_crcs_valid(f) for f in files) == 500
    want_hash = _rosidl_hash(bags.TRANSITIONS)
    meta = bags.read_metadata(tmp_path / 'b')
    assert meta['ros_distro'] == 'jazzy'
    assert meta['topics_with_message_count'][0]['topic_metadata'][
        'type_description_hash'] == want_hash
    for f in files:
        with open(f, 'rb') as fh:
            reader = make_reader(fh)
            assert reader.get_header().profile == 'ros2'
            (ch,) = reader.get_summary().channels.values()
            assert ch.metadata['topic_type_hash'] == want_hash
            assert bags.qos_profiles(ch.metadata['offered_qos_profiles'])[0]['depth'] == 1000
            records = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        # rosbag2 Jazzy's record: serialized_metadata only, ros_distro inside it
        assert [sorted(m.metadata) for m in records] == [['serialized_metadata']]
        inner = yaml.safe_load(records[0].metadata['serialized_metadata'])
        assert inner['version'] == 9 and inner['ros_distro'] == 'jazzy'
        assert inner['storage_identifier'] == 'mcap' and f.name in inner['relative_file_paths']
    # rosbags and mcap_ros2 read the same messages back
    a, b = _rosbags_messages(tmp_path / 'b'), _mcap_messages(tmp_path / 'b')
    assert len(a) == len(b) == 500
    exp = _expected(500, 3)
    np.testing.assert_array_equal(np.concatenate([m.obs for _, _, m in a]), exp['obs'].ravel())
    np.testing.assert_array_equal(
        np.concatenate([np.asarray(m.obs, np.float32) for _, _, m in b]), exp['obs'].ravel())
    assert [ts for _, ts, _ in a] == [ts for _, ts, _ in b]


def test_flush_puts_the_open_chunk_on_disk(tmp_path):
    w = bags.BagWriter(tmp_path / 'b', chunk_size=1 << 20)
    w.open()
    conn = w.add_topic('/transitions', bags.TRANSITIONS)
    from test_bag_io import _serialize
    from pub_transitions import make_msg
    for i in range(20):
        w.write(conn, 100 + i, _serialize(make_msg(0, i, 2, 11, 3)))
    f = bags.bag_files(tmp_path / 'b')[0][0]
    assert bags.scan_mcap(f).channel.size == 0          # still in the open chunk
    w.flush()
    assert w.chunk_age() < 1.0
    scan = bags.scan_mcap(f)                             # readable without a summary
    assert scan.channel.size == 20 and scan.chunks == 1 and not scan.complete
    w.close()
    assert bags.scan_mcap(f).complete


def test_info_reads_the_summary_without_decompressing(tmp_path, monkeypatch):
    _write_bag(tmp_path / 'b', n_msgs=300, k=2, chunk_size=8192)
    want = bags.bag_info(tmp_path / 'b')
    from rpe_core.bags import reader

    def refuse(_chunk):
        raise AssertionError('bag info decompressed a chunk of a complete file')
    monkeypatch.setattr(reader, '_decompress', refuse)
    info = bags.bag_info(tmp_path / 'b')
    assert info == want and info['complete'] and info['messages'] == 300
    assert info['topics'][0]['count'] == 300 and info['compression'] == ['zstd']
    # a file without a summary (cut short) is scanned: here every chunk is refused
    f = bags.bag_files(tmp_path / 'b')[0][0]
    f.write_bytes(f.read_bytes()[:-100])
    info = bags.bag_info(tmp_path / 'b')
    assert not info['complete'] and info['messages'] == 0
    assert any('skipped' in p for p in info['problems'])


def test_bags_package_is_ros_free():
    code = ('import sys, rpe_core.bags as b; b.typestore(); '
            'assert not [m for m in sys.modules if m.startswith(("rclpy", "rosidl"))], '
            'sorted(m for m in sys.modules if m.startswith(("rclpy", "rosidl")))')
    r = subprocess.run([str(REPO / 'scripts' / 'with-env'), 'python', '-c', code],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize('cut', [0.3, 0.7])
def test_file_cut_anywhere_keeps_complete_chunks_in_order(tmp_path, cut):
    """A cut anywhere: no exception, only complete chunks' messages, in order."""
    _write_bag(tmp_path / 'b', n_msgs=400, k=2, chunk_size=4096)
    f = bags.bag_files(tmp_path / 'b')[0][0]
    raw = f.read_bytes()
    f.write_bytes(raw[:int(len(raw) * cut)])
    data, _, rep = bags.load_transitions(tmp_path / 'b')
    assert 0 < rep.messages < 400
    np.testing.assert_array_equal(data.obs, _expected(rep.messages, 2)['obs'])
