"""Bag I/O without a ROS graph: writer, two independent readers, the numpy CDR decoder,
split, truncation/corruption recovery, bad input, D4RL export, priorities, CLIs."""
from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
SAMPLE = REPO / 'bags' / 'sample_hopper'
sys.path.insert(0, str(pathlib.Path(__file__).parent))

from rpe_core import bags  # noqa: E402
from pub_transitions import make_arrays, make_msg  # noqa: E402

T = bags.TRANSITIONS


def _serialize(msg):
    from rclpy.serialization import serialize_message
    return serialize_message(msg)


def _write_bag(path, n_msgs=300, k=4, seed=0, max_bag_size=0, chunk_size=32 * 1024,
               extra=None, obs_dim=11, act_dim=3):
    """A bag of rclpy-serialized Transitions (message i = make_arrays(seed, i, k))."""
    w = bags.BagWriter(path, max_bag_size=max_bag_size, chunk_size=chunk_size)
    w.open()
    conn = w.add_topic('/transitions', T, [{'depth': 1000, 'reliability': 1}])
    for i in range(n_msgs):
        m = make_msg(seed, i, k, obs_dim, act_dim)
        m.header.frame_id = 'x' * (i % 7)          # vary string lengths -> alignment
        m.sim_id = 's' * (1 + i % 5)
        w.write(conn, 1_000_000_000 + i * 1000, _serialize(m))
    if extra:
        extra(w)
    w.close()
    return w


def _expected(n_msgs, k, seed=0, obs_dim=11, act_dim=3):
    parts = [make_arrays(seed, i, k, obs_dim, act_dim) for i in range(n_msgs)]
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def _rosbags_messages(path):
    from rosbags.rosbag2 import Reader
    out = []
    with Reader(path) as reader:
        for conn, ts, raw in reader.messages():
            # each type as the bag's own schema defines it (a bag may predate a field)
            store = bags.bag_typestore(conn.msgtype, conn.msgdef.data)
            out.append((conn.topic, ts, store.deserialize_cdr(raw, conn.msgtype)))
    return out


def _mcap_messages(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out = []
    files = [path] if pathlib.Path(path).is_file() else bags.bag_files(path)[0]
    for f in files:
        with open(f, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _schema, channel, message, decoded in reader.iter_decoded_messages():
                out.append((channel.topic, message.log_time, decoded))
    return out


# --------------------------------------------------------------------------- decoder
def test_numpy_cdr_decoder_matches_rosbags_deserializer(tmp_path):
    rng = np.random.default_rng(1)
    w = bags.BagWriter(tmp_path / 'b', chunk_size=16 * 1024)
    w.open()
    conn = w.add_topic('/transitions', T)
    msgs = []
    for i in range(400):
        k = int(rng.integers(1, 25))        # K*obs_dim both sides of ROW_COPY_MIN
        m = make_msg(7, i, k, 5, 2, env_id='E' * int(rng.integers(0, 12)),
                     sim_id='s' * int(rng.integers(0, 9)))
        m.header.frame_id = 'f' * int(rng.integers(0, 13))
        m.episode_id = [] if i % 3 == 0 else m.episode_id   # empty uint64[]: no 8-alignment
        m.step_index = [] if i % 5 == 0 else m.step_index
        data = _serialize(m)
        msgs.append(data)
        w.write(conn, 10 + i, data)
    w.close()
    data, pri, rep = bags.load_transitions(tmp_path / 'b')
    assert pri is None and rep.skipped == 0, rep.summary()
    # reference 1: rclpy's own typesupport (the wire format); reference 2: rosbags, for
    # the messages it can read (rosbags 0.11.9 mis-aligns an *empty* uint64[] sequence,
    # which rmw_fastrtps does not pad: see bags._decode_transitions)
    from rclpy.serialization import deserialize_message
    from rpe_interfaces.msg import Transitions
    ref = [deserialize_message(d, Transitions) for d in msgs]
    store = bags.typestore()
    for d, r in zip(msgs, ref):
        if len(r.episode_id):
            rb = store.deserialize_cdr(d, T)
            assert rb.count == r.count and np.array_equal(rb.obs, np.asarray(r.obs, np.float32))
    np.testing.assert_array_equal(data.obs, np.concatenate([r.obs for r in ref]).reshape(-1, 5))
    np.testing.assert_array_equal(data.action, np.concatenate([r.action for r in ref]).reshape(-1, 2))
    np.testing.assert_array_equal(data.reward, np.concatenate([r.reward for r in ref]))
    np.testing.assert_array_equal(data.next_obs,
                                  np.concatenate([r.next_obs for r in ref]).reshape(-1, 5))
    np.testing.assert_array_equal(data.terminated, np.concatenate([r.terminated for r in ref]))
    np.testing.assert_array_equal(data.truncated, np.concatenate([r.truncated for r in ref]))
    assert rep.loaded == sum(r.count for r in ref)


# --------------------------------------------------------------------------- readers
def test_sample_bag_two_readers_and_ros2_profile():
    assert SAMPLE.is_dir(), 'bags/sample_hopper is committed'
    a = _rosbags_messages(SAMPLE)
    b = _mcap_messages(SAMPLE)
    assert len(a) == len(b) > 0
    from collections import Counter
    assert Counter(t for t, _, _ in a) == Counter(t for t, _, _ in b)
    meta = bags.read_metadata(SAMPLE)
    assert meta['message_count'] == len(a)
    n_tr = 0
    for (ta, tsa, ma), (tb, tsb, mb) in zip(a, b):
        assert (ta, tsa) == (tb, tsb)
        if ta == '/transitions':
            n_tr += ma.count
            assert ma.env_id == mb.env_id == 'Hopper-v5'
            np.testing.assert_array_equal(ma.obs, np.asarray(mb.obs, np.float32))
            np.testing.assert_array_equal(ma.reward, np.asarray(mb.reward, np.float32))
            np.testing.assert_array_equal(ma.terminated, np.frombuffer(bytes(mb.terminated), np.uint8)
                                          if isinstance(mb.terminated, (bytes, bytearray))
                                          else np.asarray(mb.terminated))
    data, _, rep = bags.load_transitions(SAMPLE, env_id='Hopper-v5', obs_dim=11, act_dim=3)
    assert rep.loaded == n_tr >= 2000 and rep.skipped == 0
    # MCAP ros2 profile: header, schemas (our own definitions), cdr, QoS metadata, zstd
    from mcap.reader import make_reader
    for f in bags.bag_files(SAMPLE)[0]:
        with open(f, 'rb') as fh:
            reader = make_reader(fh)
            assert reader.get_header().profile == 'ros2'
            summary = reader.get_summary()
            schemas = {s.name: s for s in summary.schemas.values()}
            assert {s.encoding for s in schemas.values()} == {'ros2msg'}
            tdef = schemas[T].data.decode()
            assert 'float32[] next_obs' in tdef and 'MSG: std_msgs/Header' in tdef
            for ch in summary.channels.values():
                assert ch.message_encoding == 'cdr'
                qos = bags.qos_profiles(ch.metadata['offered_qos_profiles'])
                assert qos and {'reliability', 'durability', 'depth'} <= set(qos[0])
            assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    tmeta = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert tmeta['/transitions']['topic_metadata']['type_description_hash'].startswith('RIHS01_')
    assert tmeta['/transitions']['topic_metadata']['serialization_format'] == 'cdr'


def test_split_by_size_every_file_complete(tmp_path):
    w = _write_bag(tmp_path / 'b', n_msgs=600, k=4, max_bag_size=60_000, chunk_size=8 * 1024)
    files = bags.bag_files(tmp_path / 'b')[0]
    assert len(files) >= 3 and len(w.files) == len(files)
    meta = bags.read_metadata(tmp_path / 'b')
    assert meta['relative_file_paths'] == [f.name for f in files]
    assert sum(f['message_count'] for f in meta['files']) == meta['message_count'] == 600
    assert len(_rosbags_messages(tmp_path / 'b')) == 600
    for f in files:   # each split file is a complete MCAP with its own schemas/channels
        assert len(_mcap_messages(f)) > 0
    data, _, rep = bags.load_transitions(tmp_path / 'b')
    exp = _expected(600, 4)
    np.testing.assert_array_equal(data.obs, exp['obs'])
    np.testing.assert_array_equal(data.terminated, exp['terminated'])


# --------------------------------------------------------------------------- damage
def test_truncated_bag_yields_complete_chunks_and_recovers(tmp_path):
    src = tmp_path / 'b'
    _write_bag(src, n_msgs=800, k=2, chunk_size=16 * 1024)
    f = bags.bag_files(src)[0][0]
    from mcap.reader import make_reader
    with open(f, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 6
    mid = chunks[4]
    cut = mid.chunk_start_offset + mid.chunk_length // 2   # in the middle of chunk 5
    # messages in chunks 0..3: count them with the mcap reader on the intact file
    with open(f, 'rb') as fh:
        times = [m.log_time for _, _, m in make_reader(fh).iter_messages()]
    complete = sum(1 for t in times if t <= chunks[3].message_end_time)
    dmg = tmp_path / 'damaged'
    shutil.copytree(src, dmg)
    (dmg / f.name).write_bytes(f.read_bytes()[:cut])
    (dmg / 'metadata.yaml').unlink()           # like a kill -9 before the first split/close
    data, _, rep = bags.load_transitions(dmg)
    assert rep.messages == complete and rep.loaded == 2 * complete
    assert any('truncated' in p for p in rep.problems), rep.problems
    exp = _expected(complete, 2)
    np.testing.assert_array_equal(data.obs, exp['obs'])
    info = bags.bag_info(dmg)
    assert not info['complete'] and info['messages'] == complete
    assert 'INCOMPLETE' in bags.format_info(info)
    # the recovery step: a complete copy, readable by rosbags and mcap
    res = bags.recover(dmg)
    out = pathlib.Path(res['out'])
    assert out == tmp_path / 'damaged-recovered' and res['messages'] == complete
    assert len(_rosbags_messages(out)) == complete == len(_mcap_messages(out))
    assert bags.bag_info(out)['complete']
    data2, _, rep2 = bags.load_transitions(out)
    assert rep2.problems == [] and rep2.loaded == 2 * complete
    np.testing.assert_array_equal(data2.obs, data.obs)
    # in place
    res = bags.recover(dmg, in_place=True)
    assert res['out'] == str(dmg) and len(_rosbags_messages(dmg)) == complete


def test_corrupt_chunk_skipped_rest_loaded(tmp_path):
    src = tmp_path / 'b'
    _write_bag(src, n_msgs=400, k=2, chunk_size=8 * 1024)
    f = bags.bag_files(src)[0][0]
    from mcap.reader import make_reader
    with open(f, 'rb') as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    raw = bytearray(f.read_bytes())
    c = chunks[2]
    mid = c.chunk_start_offset + c.chunk_length // 2
    raw[mid:mid + 64] = bytes(64)              # zero bytes inside zstd data
    f.write_bytes(bytes(raw))
    data, _, rep = bags.load_transitions(src)
    assert any('skipped' in p for p in rep.problems), rep.problems
    assert rep.chunks_skipped == 1
    assert 0 < rep.messages < 400
    assert rep.loaded == 2 * rep.messages
    assert np.isfinite(data.obs).all()


def test_bad_input_clear_messages(tmp_path):
    with pytest.raises(bags.BagError, match='no such bag'):
        bags.load_transitions(tmp_path / 'nope')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(bags.BagError, match='no .mcap'):
        bags.load_transitions(tmp_path / 'empty')
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'x.mcap').write_bytes(b'not an mcap at all')
    with pytest.raises(bags.BagError, match='no readable|not an MCAP'):
        bags.load_transitions(tmp_path / 'junk')
    # dims that do not match the env
    _write_bag(tmp_path / 'b', n_msgs=50, k=3)
    data, _, rep = bags.load_transitions(tmp_path / 'b', obs_dim=17, act_dim=6)
    assert rep.loaded == 0 and rep.skipped == 150
    assert any('obs_dim=11' in r and 'expected obs_dim=17' in r for r in rep.reasons)
    assert data.obs.shape == (0, 17)
    data, _, rep = bags.load_transitions(tmp_path / 'b', env_id='HalfCheetah-v5')
    assert rep.loaded == 0 and "env 'Hopper-v5'" in next(iter(rep.reasons))


@pytest.mark.parametrize('escape', ['absolute', 'dotdot', 'symlink'])
def test_metadata_paths_outside_the_bag_are_refused(tmp_path, escape):
    """metadata.yaml's relative_file_paths (and the .mcap files found) must stay in the
    bag directory: a path out of it is a clear BagError, and nothing outside is read."""
    import yaml
    outside = tmp_path / 'other'
    _write_bag(outside, n_msgs=5, k=1)
    victim = next(outside.glob('*.mcap'))
    bag = tmp_path / 'b'
    _write_bag(bag, n_msgs=5, k=1)
    meta_path = bag / 'metadata.yaml'
    meta = yaml.safe_load(meta_path.read_text())
    info = meta['rosbag2_bagfile_information']
    if escape == 'absolute':
        info['relative_file_paths'].append(str(victim))
    elif escape == 'dotdot':
        info['relative_file_paths'].append(f'../other/{victim.name}')
    else:
        (bag / 'more.mcap').symlink_to(victim)
        info['relative_file_paths'].append('more.mcap')
    meta_path.write_text(yaml.safe_dump(meta))
    with pytest.raises(bags.BagError, match='not a path relative|outside the bag'):
        bags.load_transitions(bag)
    if escape == 'symlink':     # found by the glob too, when not listed
        info['relative_file_paths'].remove('more.mcap')
        meta_path.write_text(yaml.safe_dump(meta))
        with pytest.raises(bags.BagError, match='outside the bag'):
            bags.load_transitions(bag)


def _reward_length_offset(payload: bytes) -> int:
    """Where the `reward` array's length prefix sits in a serialized Transitions."""
    from rpe_core.transport.wire import _Cursor

    c = _Cursor(payload)
    c.scalar('i', 4), c.scalar('I', 4), c.string()        # header
    c.string(), c.string()                                 # env_id, sim_id
    c.scalar('I', 4), c.scalar('I', 4), c.scalar('I', 4)   # obs_dim, act_dim, count
    c.scalar('Q', 8)                                       # policy_version
    for item in (8, 4, 4, 4):                              # episode_id .. action
        c.skip_sequence(item)
    return c.pos


def _writer_with_ten_transitions(path):
    """An open bag writer holding ten K = 1 transitions (steps 0-9) on /transitions."""
    w = bags.BagWriter(path)
    w.open()
    tc = w.add_topic('/transitions', T)
    for i in range(10):
        w.write(tc, i, _serialize(make_msg(0, i, 1, 11, 3)))
    return w

def test_corrupt_messages_unknown_types_nan_skipped_and_counted(tmp_path):
    good = _serialize(make_msg(0, 0, 4, 11, 3))

    def extra(w):
        conn = w.conn_t
        bad = bytearray(good)
        at = _reward_length_offset(good)
        bad[at:at + 4] = b'\xff\xff\xff\x7f'         # a length that runs past the end
        w.write(conn, 2_000_000_000, bytes(bad))
        w.write(conn, 2_000_000_001, good[:40])     # truncated message
        w.write(conn, 2_000_000_002, b'\x00\x00')   # shorter than a CDR header
        m = make_msg(0, 1, 4, 11, 3)
        m.obs[5] = np.nan
        w.write(conn, 2_000_000_003, _serialize(m))  # one NaN transition
        m = make_msg(0, 2, 4, 11, 3)
        m.count = 5                                  # count disagrees with the arrays
        w.write(conn, 2_000_000_004, _serialize(m))
        m = make_msg(0, 3, 2, 17, 6)                 # other dims in the same bag
        w.write(conn, 2_000_000_005, _serialize(m))
        from std_msgs.msg import String
        sc = w.add_topic('/chatter', 'std_msgs/msg/String')
        w.write(sc, 2_000_000_006, _serialize(String(data='hi')))
        # a topic whose type this version does not know (schema only in the bag)
        uc = w.add_topic('/alien', 'alien_msgs/msg/Thing', msgdef='int32 x\n', digest='')
        w.write(uc, 2_000_000_007, b'\x00\x01\x00\x00\x05\x00\x00\x00')

    w = bags.BagWriter(tmp_path / 'b', chunk_size=4096)
    w.open()
    w.conn_t = w.add_topic('/transitions', T)
    for i in range(10):
        w.write(w.conn_t, 1_000 + i, _serialize(make_msg(0, 100 + i, 4, 11, 3)))
    extra(w)
    w.close()
    data, _, rep = bags.load_transitions(tmp_path / 'b')
    assert rep.loaded == 40 + 3, rep.summary()   # 10 good messages + 3 finite rows
    assert rep.reasons['corrupt messages (fields run past the message end)'] == 3, rep.reasons
    assert rep.reasons['transitions with NaN/inf values'] == 1
    assert any('do not match count/dims' in r for r in rep.reasons)
    assert any('obs_dim=17' in r for r in rep.reasons)
    assert rep.ignored == {'std_msgs/msg/String': 1, 'alien_msgs/msg/Thing': 1}
    assert np.isfinite(data.obs).all() and data.obs.shape == (43, 11)
    # a Transitions schema that is not this version's definition is refused, not guessed
    w = bags.BagWriter(tmp_path / 'old')
    w.open()
    c = w.add_topic('/transitions', T, msgdef='float32[] obs\nfloat32[] reward\n', digest='')
    w.write(c, 1, good)
    w.close()
    _, _, rep = bags.load_transitions(tmp_path / 'old')
    assert rep.loaded == 0 and 'definition differs' in next(iter(rep.reasons))


# --------------------------------------------------------------------------- priorities
def test_priorities_restored_last_update_wins(tmp_path):
    from rpe_interfaces.msg import PriorityUpdate, ReplayStats

    def extra(w):
        pc = w.add_topic('/priority_updates', bags.PRIORITY_UPDATE)
        for gen, idx, pri in ((40, [0, 1, 2], [5., 6., 7.]), (80, [1, 70], [9., 3.]),
                              (80, [79, 100], [1., 2.])):   # 100 >= generation: invalid
            w.write(pc, 3_000_000_000 + gen, _serialize(PriorityUpdate(
                strategy='per', generation=gen, indices=idx, priorities=pri)))
    _write_bag(tmp_path / 'b', n_msgs=40, k=2, extra=extra)
    data, pri, rep = bags.load_transitions(tmp_path / 'b')
    assert pri.shape == (80,) and rep.priorities_restored == 5
    assert pri[[0, 1, 2, 70, 79]].tolist() == [5., 9., 7., 3., 1.]
    assert np.isnan(pri[3])
    # with a wrapped ring buffer (capacity from ReplayStats): slot s at generation g
    w = _writer_with_ten_transitions(tmp_path / 'w')
    sc = w.add_topic('/replay/stats', bags.REPLAY_STATS)
    w.write(sc, 20, _serialize(ReplayStats(capacity=4)))
    pc = w.add_topic('/priority_updates', bags.PRIORITY_UPDATE)
    w.write(pc, 21, _serialize(PriorityUpdate(generation=10, indices=[0, 1, 2, 3],
                                              priorities=[1., 2., 3., 4.])))
    w.close()
    _, pri, _ = bags.load_transitions(tmp_path / 'w')
    # inserts 8, 9 sit in slots 0, 1; inserts 6, 7 in slots 2, 3
    assert np.isnan(pri[:6]).all() and pri[6:].tolist() == [3., 4., 1., 2.]


def test_a_keyed_bag_takes_priorities_and_capacity_only_from_signed_messages(tmp_path):
    """Given the run's key, the loader checks the MAC and signer of every PriorityUpdate
    and ReplayStats it takes values from: unsigned, forged or wrongly signed ones are
    counted and ignored (they once set the priorities and the ring's capacity)."""
    from rpe_core.transport import auth
    from rpe_interfaces.msg import PriorityUpdate, ReplayStats

    key = auth.load_key(auth.make_key_file(tmp_path))
    learner = auth.Authenticator(key, 'run1', '/rpe/x/learner', epoch=3)
    replay = auth.Authenticator(key, 'run1', '/rpe/x/replay', epoch=4)
    stranger = auth.Authenticator(b'k' * 32, 'run1', '/rpe/x/learner', epoch=5)
    w = _writer_with_ten_transitions(tmp_path / 'w')
    sc = w.add_topic('/replay/stats', bags.REPLAY_STATS)
    w.write(sc, 20, _serialize(replay.sign(ReplayStats(capacity=4, run_id='run1'))))
    w.write(sc, 21, _serialize(ReplayStats(capacity=3, run_id='run1')))          # unsigned
    pc = w.add_topic('/priority_updates', bags.PRIORITY_UPDATE)
    w.write(pc, 22, _serialize(learner.sign(PriorityUpdate(
        generation=10, indices=[0, 1, 2, 3], priorities=[1., 2., 3., 4.], run_id='run1'))))
    w.write(pc, 23, _serialize(stranger.sign(PriorityUpdate(               # another key
        generation=10, indices=[0], priorities=[99.], run_id='run1'))))
    w.write(pc, 24, _serialize(replay.sign(PriorityUpdate(                 # not the learner
        generation=10, indices=[1], priorities=[98.], run_id='run1'))))
    w.close()
    _, pri, rep = bags.load_transitions(tmp_path / 'w', key=key)
    assert np.isnan(pri[:6]).all() and pri[6:].tolist() == [3., 4., 1., 2.]   # capacity 4
    assert rep.unauthenticated == {bags.REPLAY_STATS: 1, bags.PRIORITY_UPDATE: 2}
    assert 'unauthenticated (ignored): 2 PriorityUpdate, 1 ReplayStats' in rep.summary()
    _, pri, rep = bags.load_transitions(tmp_path / 'w')      # no key: taken as they come
    assert rep.unauthenticated == {} and 99. in pri.tolist()


# --------------------------------------------------------------------------- export
@pytest.mark.parametrize('suffix', ['.hdf5', '.npz'])
def test_export_d4rl(tmp_path, suffix):
    _write_bag(tmp_path / 'b', n_msgs=30, k=5)
    out = tmp_path / f'ds{suffix}'
    rep = bags.export_d4rl(tmp_path / 'b', out)
    assert rep.loaded == 150
    exp = _expected(30, 5)
    keys = ['observations', 'actions', 'rewards', 'next_observations', 'terminals', 'timeouts']
    if suffix == '.hdf5':
        import h5py
        with h5py.File(out) as h5:
            ds = {k: h5[k][()] for k in keys}
            assert h5.attrs['env_id'] == 'Hopper-v5'
    else:
        with np.load(out, allow_pickle=False) as f:
            ds = {k: f[k] for k in keys}
    np.testing.assert_array_equal(ds['observations'], exp['obs'])
    np.testing.assert_array_equal(ds['actions'], exp['action'])
    np.testing.assert_array_equal(ds['rewards'], exp['reward'])
    np.testing.assert_array_equal(ds['next_observations'], exp['next_obs'])
    assert ds['terminals'].dtype == bool and ds['timeouts'].dtype == bool
    np.testing.assert_array_equal(ds['terminals'], exp['terminated'].astype(bool))
    assert ds['observations'].dtype == np.float32


# --------------------------------------------------------------------------- CLIs
def _run(*cmd):
    return subprocess.run([str(REPO / 'scripts' / 'with-env'), *cmd], capture_output=True,
                          text=True, timeout=120, cwd=REPO)


def test_cli_info_export_recover(tmp_path):
    r = _run('ros2', 'bag', 'info', str(SAMPLE))
    assert r.returncode == 0, r.stderr
    assert 'Storage id:        mcap' in r.stdout
    assert 'Topic: /transitions' in r.stdout and 'rpe_interfaces/msg/Transitions' in r.stdout
    assert 'Serialization Format: cdr' in r.stdout
    r = _run('ros2', 'run', 'rpe_replay_node', 'bag_tool', 'info', str(SAMPLE), '--json')
    info = json.loads(r.stdout)
    assert info['messages'] == bags.read_metadata(SAMPLE)['message_count']
    r = _run('ros2', 'run', 'rpe_replay_node', 'bag_tool', 'export', str(SAMPLE),
             str(tmp_path / 'd.npz'))
    assert r.returncode == 0 and 'loaded' in r.stdout, r.stderr
    r = _run('ros2', 'run', 'rpe_replay_node', 'bag_tool', 'export', str(tmp_path / 'missing'),
             str(tmp_path / 'd.npz'))
    assert r.returncode == 1 and 'no such bag' in r.stderr and 'Traceback' not in r.stderr
    r = _run('ros2', 'bag', 'info', str(tmp_path / 'missing'))
    assert r.returncode == 1 and 'no such bag' in r.stderr and 'Traceback' not in r.stderr
