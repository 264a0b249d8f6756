"""The recorder node over real DDS: a publisher process -> recorder process -> bag, read
back by rosbags and by mcap + mcap-ros2-support; SIGINT/SIGTERM finalise; kill -9 leaves
every flushed chunk readable and `bag_tool recover` completes it; size split."""
from __future__ import annotations

import os
import pathlib
import signal
import sys

import numpy as np
import pytest

from helpers import wait_for

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE))

from pub_transitions import make_arrays  # noqa: E402
from rpe_core import bags  # noqa: E402
from test_bag_io import _mcap_messages, _rosbags_messages  # noqa: E402

ENV = str(REPO / 'scripts' / 'with-env')
pytestmark = pytest.mark.graph


# Other stacks on this machine may share a domain id by chance: every test uses its own
# namespace and records only its topics.
NS = f'/rec{os.getpid()}'
TOPICS = f'topics:=[{NS}/transitions,{NS}/priority_updates]'


def _recorder(spawn, out, *params):
    args = [ENV, 'ros2', 'run', 'rpe_replay_node', 'recorder', '--ros-args',
            '-p', f'output:={out}', '-p', TOPICS]
    for p in params:
        args += ['-p', p]
    return spawn(args, name='recorder')


def _publisher(spawn, *args):
    return spawn([ENV, 'python', str(HERE / 'pub_transitions.py'), '--ns', NS, *args],
                 name='pub')


def _expected(n, k, seed):
    parts = [make_arrays(seed, i, k, 11, 3) for i in range(n)]
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def _recording(rec):
    return 'recording to' in rec.log()


def _on_disk(out) -> int:
    """Messages the recorder has put on disk so far, read leniently from the open bag
    (it closes and flushes a chunk at least every flush_period, 1 s by default)."""
    try:
        return sum(int(bags.scan_mcap(f).channel.size) for f in bags.bag_files(out)[0])
    except bags.BagError:
        return 0


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_record_publish_finalise_two_readers(spawn, tmp_path, sig):
    out = tmp_path / 'bag'
    rec = _recorder(spawn, out)
    wait_for(lambda: _recording(rec), 30, what='recorder start')
    n, k = 150, 4
    pub = _publisher(spawn, '--count', str(n), '--k', str(k), '--seed', '3', '--rate', '300',
                     '--priorities')
    wait_for(lambda: pub.popen.poll() is not None, 60, what='publisher done')
    assert 'published 150' in pub.log(), pub.log()
    wait_for(lambda: _on_disk(out) >= 300, 30,
             what='the recorder to write all 300 messages (150 transitions, 150 priorities)')
    assert rec.stop(sig, timeout=20) == 0, rec.log()
    assert 'finalised: 300 messages' in rec.log(), rec.log()
    info = bags.bag_info(out)
    assert info['complete'] and info['has_metadata']
    a, b = _rosbags_messages(out), _mcap_messages(out)
    assert len(a) == len(b) == 300
    ta = [m for t, _, m in a if t == f'{NS}/transitions']
    tb = [m for t, _, m in b if t == f'{NS}/transitions']
    assert len(ta) == len(tb) == n
    exp = _expected(n, k, 3)
    np.testing.assert_array_equal(np.concatenate([m.obs for m in ta]), exp['obs'].ravel())
    np.testing.assert_array_equal(np.concatenate([np.asarray(m.obs, np.float32) for m in tb]),
                                  exp['obs'].ravel())
    np.testing.assert_array_equal(np.concatenate([m.reward for m in ta]), exp['reward'])
    data, pri, rep = bags.load_transitions(out)
    assert rep.loaded == n * k and rep.skipped == 0
    np.testing.assert_array_equal(data.obs, exp['obs'])
    np.testing.assert_array_equal(data.next_obs, exp['next_obs'])
    np.testing.assert_array_equal(data.terminated, exp['terminated'])
    # priorities: update i set slots i*k..(i+1)*k-1 to i+1
    np.testing.assert_array_equal(pri, np.repeat(np.arange(1, n + 1, dtype=np.float32), k))
    # offered QoS of the publisher is in the metadata: reliable, volatile (the history
    # depth is not sent over DDS discovery, so the graph reports 0, as rosbag2 records it)
    meta = bags.read_metadata(out)
    tmeta = {t['topic_metadata']['name']: t['topic_metadata']
             for t in meta['topics_with_message_count']}
    (q,) = tmeta[f'{NS}/transitions']['offered_qos_profiles']     # v9: a list of maps
    assert q['reliability'] == 'reliable' and q['durability'] == 'volatile', q
    assert q['history'] == 'unknown' and q['depth'] == 0, q
    # DDS's default deadline/lifespan/lease is infinite: RMW_DURATION_INFINITE
    assert q['deadline'] == q['lifespan'] == q['liveliness_lease_duration'] == \
        {'sec': 9223372036, 'nsec': 854775807}, q


def test_kill9_keeps_flushed_chunks_then_recover(spawn, tmp_path):
    out = tmp_path / 'bag'
    rec = _recorder(spawn, out, 'flush_period:=0.2', 'chunk_size:=16384')
    wait_for(lambda: _recording(rec), 30, what='recorder start')
    pub = _publisher(spawn, '--count', '3000', '--k', '2', '--seed', '5', '--rate', '400')
    mcap = out / 'bag_0.mcap'
    wait_for(lambda: mcap.exists() and mcap.stat().st_size > 60_000 and _on_disk(out) > 50,
             60, what='more than 50 messages in flushed chunks')
    rec.stop(signal.SIGKILL)
    assert 'finalised' not in rec.log()
    data, _, rep = bags.load_transitions(out)
    assert rep.messages > 50, rep.summary()
    assert any('not finalised' in p or 'truncated' in p for p in rep.problems), rep.problems
    m = rep.messages
    exp = _expected(m, 2, 5)        # the first m published messages, exactly, in order
    np.testing.assert_array_equal(data.obs, exp['obs'])
    np.testing.assert_array_equal(data.reward, exp['reward'])
    # the documented recovery step
    from subprocess import run
    r = run([ENV, 'ros2', 'run', 'rpe_replay_node', 'bag_tool', 'recover', str(out)],
            capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and f'recovered {m} messages' in r.stdout, r.stdout + r.stderr
    fixed = tmp_path / 'bag-recovered'
    assert len(_rosbags_messages(fixed)) == m == len(_mcap_messages(fixed))
    assert bags.bag_info(fixed)['complete']
    pub.stop()


def test_recorder_splits_by_size(spawn, tmp_path):
    out = tmp_path / 'bag'
    rec = _recorder(spawn, out, 'max_bag_size:=40000', 'chunk_size:=8192')
    wait_for(lambda: _recording(rec), 30, what='recorder start')
    pub = _publisher(spawn, '--count', '400', '--k', '4', '--seed', '1')
    wait_for(lambda: pub.popen.poll() is not None, 60, what='publisher done')
    wait_for(lambda: _on_disk(out) >= 400, 30, what='the recorder to write all 400 messages')
    assert rec.stop(signal.SIGINT, timeout=20) == 0
    files = bags.bag_files(out)[0]
    assert len(files) >= 3
    meta = bags.read_metadata(out)
    assert meta['relative_file_paths'] == [f.name for f in files]
    assert len(_rosbags_messages(out)) == 400
    data, _, rep = bags.load_transitions(out)
    np.testing.assert_array_equal(data.obs, _expected(400, 4, 1)['obs'])
