"""rpe_core.transport.auth: the run's key and the keyed MAC (no ROS: plain message objects)."""
from __future__ import annotations

import array
import copy
import os
import stat
from pathlib import Path

import pytest

from rpe_core.transport import auth

RUN = 'run-a'


class Msg:
    """A message-like object: fields as attributes, as rclpy messages have them."""

    def __init__(self, **fields):
        self.__dict__.update(fields)


def transitions(**over):
    fields = dict(run_id=RUN, sim_id='/rpe/x/sim', seq=7, sim_epoch=3, count=2,
                  obs=array.array('f', [0.5, -1.0, 2.0, 3.0]), policy_version=4,
                  reward=array.array('f', [1.0, 0.0]), names=['w', 'b'], checksum=0,
                  auth_sender='', auth_epoch=0, auth_seq=0, mac=array.array('B'))
    fields.update(over)
    return Msg(**fields)


@pytest.fixture
def key(tmp_path):
    return auth.load_key(auth.make_key_file(tmp_path))


def signed(key, sender='/rpe/x/sim', **over):
    return auth.Authenticator(key, RUN, sender, epoch=100).sign(transitions(**over))


def test_key_file_is_private_and_reused(tmp_path):
    path = auth.make_key_file(tmp_path)
    assert path.name == auth.KEY_FILE
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = auth.load_key(path)
    assert len(key) == auth.KEY_BYTES
    assert auth.make_key_file(tmp_path) == path and auth.load_key(path) == key   # --resume
    other = tmp_path / 'other'
    other.mkdir()
    assert auth.load_key(auth.make_key_file(other)) != key     # a new run, a new key


def test_key_file_readable_by_others_is_refused(tmp_path):
    path = auth.make_key_file(tmp_path)
    os.chmod(path, 0o644)
    with pytest.raises(ValueError, match='must be 0600'):
        auth.load_key(path)
    os.chmod(path, 0o600)
    path.write_text('abcd\n')
    with pytest.raises(ValueError, match='hex digits'):
        auth.load_key(path)


def test_key_file_must_be_the_owners_own_regular_file(tmp_path, monkeypatch):
    """load_key opens without following a link and checks what it opened: a link, a
    directory or a FIFO, or a file of another user is refused before anything is read."""
    path = auth.make_key_file(tmp_path)
    link = tmp_path / 'link.key'
    link.symlink_to(path)
    with pytest.raises(ValueError, match='symbolic link'):
        auth.load_key(link)
    with pytest.raises(ValueError, match='not a regular file'):
        auth.load_key(tmp_path)
    fifo = tmp_path / 'fifo.key'
    os.mkfifo(fifo, 0o600)
    with pytest.raises(ValueError, match='not a regular file'):   # and never blocks
        auth.load_key(fifo)
    monkeypatch.setattr(auth.os, 'geteuid', lambda: os.getuid() + 1)
    with pytest.raises(ValueError, match='owned by uid'):
        auth.load_key(path)


def test_a_new_key_is_made_durably_with_its_directory(tmp_path, monkeypatch):
    synced = []
    monkeypatch.setattr(auth, 'fsync_dir', lambda d: synced.append(Path(d)))
    auth.make_key_file(tmp_path)
    assert synced == [tmp_path]
    auth.make_key_file(tmp_path)          # --resume: nothing made, nothing to sync
    assert synced == [tmp_path]


def test_signed_message_verifies_once(key):
    receiver = auth.Authenticator(key, RUN, '/rpe/x/replay')
    msg = signed(key)
    assert len(msg.mac) == auth.MAC_BYTES and msg.auth_sender == '/rpe/x/sim'
    assert receiver.check(msg, sender=msg.sim_id) is None
    # the same message again (a replay of a captured copy) is refused
    why = receiver.check(copy.deepcopy(msg), sender=msg.sim_id)
    assert why is not None and 'again' in why
    assert receiver.unauthenticated == 1


def test_a_message_taken_again_still_has_its_mac_and_sender_checked(key):
    """``again``: a latched copy of what was taken skips freshness, never the MAC."""
    receiver = auth.Authenticator(key, RUN, '/rpe/x/replay')
    msg = signed(key)
    assert receiver.check(msg, sender=msg.sim_id) is None
    assert receiver.check(copy.deepcopy(msg), sender=msg.sim_id, again=True) is None
    forged = copy.deepcopy(msg)
    forged.seq, forged.mac = 99, array.array('B', bytes(auth.MAC_BYTES))
    assert 'MAC mismatch' in receiver.check(forged, sender=msg.sim_id, again=True)
    assert 'not by' in receiver.check(copy.deepcopy(msg), sender='/rpe/x/sim_2', again=True)
    assert receiver.unauthenticated == 2


@pytest.mark.parametrize('field, value', [
    ('run_id', 'run-b'), ('sim_id', '/rpe/x/sim_2'), ('seq', 8), ('sim_epoch', 4),
    ('count', 3), ('policy_version', 2**63), ('obs', array.array('f', [0.5, -1.0, 2.0, 3.5])),
    ('reward', array.array('f', [1.0])), ('names', ['w', 'c']), ('checksum', 1),
    ('auth_sender', '/rpe/x/learner'), ('auth_epoch', 101), ('auth_seq', 2)])
def test_tampering_with_any_field_is_refused(key, field, value):
    msg = signed(key)
    setattr(msg, field, value)
    receiver = auth.Authenticator(key, RUN, '/rpe/x/replay')
    why = receiver.check(msg)
    assert why is not None and 'MAC mismatch' in why
    assert receiver.unauthenticated == 1


def test_tampered_mac_wrong_key_other_run_unsigned(key, tmp_path):
    msg = signed(key)
    msg.mac[0] ^= 1
    assert 'MAC mismatch' in auth.Authenticator(key, RUN, 'r').check(msg)
    other = tmp_path / 'o'
    other.mkdir()
    stranger = auth.Authenticator(auth.load_key(auth.make_key_file(other)), RUN, '/rpe/x/sim',
                                  epoch=100)
    assert 'MAC mismatch' in auth.Authenticator(key, RUN, 'r').check(
        stranger.sign(transitions()))
    # the same key, another run id: bound to the run
    assert 'MAC mismatch' in auth.Authenticator(key, 'run-b', 'r').check(signed(key))
    assert auth.Authenticator(key, RUN, 'r').check(transitions()) == 'unsigned message'


def test_sender_must_match(key):
    receiver = auth.Authenticator(key, RUN, 'r')
    # signed by a real sim of the run, but claiming another sim's steps
    msg = signed(key, sender='/rpe/x/sim_2')
    assert 'not by' in receiver.check(msg, sender=msg.sim_id)
    # a policy must come from the learner
    assert 'only the learner' in receiver.check(signed(key, sender='/rpe/x/sim'),
                                                sender_name='learner')
    assert receiver.check(signed(key, sender='/rpe/x/learner'), sender_name='learner') is None


def test_freshness_order_and_epochs(key):
    sender = auth.Authenticator(key, RUN, '/rpe/x/sim', epoch=100)
    first, second = sender.sign(transitions()), sender.sign(transitions())
    receiver = auth.Authenticator(key, RUN, 'r')
    assert receiver.check(second) is None
    assert 'again' in receiver.check(first)            # older seq of a known epoch
    restarted = auth.Authenticator(key, RUN, '/rpe/x/sim', epoch=200)
    assert receiver.check(restarted.sign(transitions())) is None   # a newer process
    assert receiver.check(sender.sign(transitions())) is None      # the old one still live
    ancient = auth.Authenticator(key, RUN, '/rpe/x/sim', epoch=50)
    assert 'older' in receiver.check(ancient.sign(transitions()))
    assert receiver.unauthenticated == 2


def test_response_bound_to_request(key):
    learner = auth.Authenticator(key, RUN, '/rpe/x/learner')
    replay = auth.Authenticator(key, RUN, '/rpe/x/replay')
    req1, req2 = learner.sign(Msg(batch_size=4, mac=array.array('B'), auth_sender='',
                                  auth_epoch=0, auth_seq=0)), \
        learner.sign(Msg(batch_size=4, mac=array.array('B'), auth_sender='', auth_epoch=0,
                         auth_seq=0))
    assert replay.check(req1, sender_name='learner') is None
    resp = replay.sign_response(Msg(status=0, obs=array.array('f', [1.0]),
                                    mac=array.array('B')), req1)
    assert learner.check_response(resp, req1) is None
    assert 'MAC mismatch' in learner.check_response(resp, req2)   # an old answer reused
    resp.obs = array.array('f', [2.0])
    assert 'MAC mismatch' in learner.check_response(resp, req1)
    assert learner.check_response(Msg(status=0, mac=array.array('B')), req1) == \
        'unsigned response'


def test_unkeyed_signs_and_checks_nothing():
    node = auth.Authenticator(None, RUN, 's')
    msg = node.sign(transitions())
    assert len(msg.mac) == 0 and not node.keyed
    assert node.check(msg) is None and node.unauthenticated == 0


def test_key_file_from_parameter_or_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(auth.KEY_ENV, raising=False)
    assert auth.Authenticator.from_key_file('', RUN, 's').keyed is False
    path = auth.make_key_file(tmp_path)
    monkeypatch.setenv(auth.KEY_ENV, str(path))
    assert auth.Authenticator.from_key_file('', RUN, 's').key == auth.load_key(path)
    with pytest.raises(ValueError, match='key file'):
        auth.Authenticator.from_key_file(str(tmp_path / 'missing'), RUN, 's')


def test_real_messages_verify_after_the_wire(key):
    """rpe_interfaces messages signed, serialized and read back verify (a float32 field
    set from a Python float included), and peek_transitions_delivery reads the layout."""
    import numpy as np
    from rclpy.serialization import deserialize_message, serialize_message
    from rpe_core.replay.api import TransitionBatch
    from rpe_core.transport import wire
    from rpe_interfaces.msg import FlowControl, Transitions

    replay = auth.Authenticator(key, RUN, '/rpe/x/replay')
    sim = auth.Authenticator(key, RUN, '/rpe/x/sim')
    flow = FlowControl(samples_per_insert=0.3, sim_ids=['/rpe/x/sim'], sim_inserts=[5],
                       run_id=RUN, source='replay', epoch=9)
    got = deserialize_message(serialize_message(replay.sign(flow)), FlowControl)
    assert sim.check(got, sender_name='replay') is None
    got.sim_inserts = [0]                       # a forged rewind
    assert 'MAC mismatch' in sim.check(got, sender_name='replay')

    rng = np.random.default_rng(0)
    batch = TransitionBatch(rng.normal(size=(2, 3)).astype(np.float32),
                            rng.uniform(-1, 1, (2, 1)).astype(np.float32),
                            np.zeros(2, np.float32), rng.normal(size=(2, 3)).astype(np.float32),
                            np.zeros(2, np.float32), np.zeros(2, np.float32))
    msg = wire.fill_transitions(Transitions(), batch, env_id='E', sim_id='/rpe/x/sim',
                                policy_version=0, episode_id=[0, 0], step_index=[0, 1],
                                run_id=RUN, seq=4, sim_epoch=7)
    raw = serialize_message(sim.sign(msg))
    assert wire.peek_transitions_delivery(raw) == (RUN, '/rpe/x/sim', 4, 2, 7, 0)
    assert replay.check(deserialize_message(raw, Transitions), sender='/rpe/x/sim') is None


def test_a_restarted_sender_is_newer_when_the_clock_stepped_back(tmp_path, monkeypatch):
    """Epochs come from the run's counter beside the key, not the wall clock: a sender
    restarted after the clock was stepped back is still newer than its previous process."""
    path = auth.make_key_file(tmp_path)
    clock = iter([2_000_000_000_000_000_000, 1_000_000_000_000_000_000])
    monkeypatch.setattr(auth.time, 'time_ns', lambda: next(clock))
    receiver = auth.Authenticator(auth.load_key(path), RUN, 'r', epoch=1)
    first = auth.Authenticator.from_key_file(str(path), RUN, '/rpe/x/sim')
    assert receiver.check(first.sign(transitions())) is None
    restarted = auth.Authenticator.from_key_file(str(path), RUN, '/rpe/x/sim')
    assert restarted.epoch > first.epoch
    assert receiver.check(restarted.sign(transitions())) is None
    assert receiver.unauthenticated == 0
    counter = tmp_path / auth.EPOCH_FILE
    assert int(counter.read_text()) == restarted.epoch        # kept durably in OUT
    assert not [p for p in tmp_path.iterdir() if p.name.endswith('.tmp')]


def test_epochs_are_distinct_across_processes_started_at_once(tmp_path):
    import multiprocessing
    with multiprocessing.get_context('spawn').Pool(4) as pool:
        epochs = pool.map(auth.next_epoch, [tmp_path] * 16)
    assert sorted(epochs) == list(range(1, 17))


def test_a_damaged_epoch_counter_is_a_clear_error(tmp_path):
    (tmp_path / auth.EPOCH_FILE).write_text('garbage\n')
    with pytest.raises(ValueError, match='epoch counter .* not a count'):
        auth.next_epoch(tmp_path)
