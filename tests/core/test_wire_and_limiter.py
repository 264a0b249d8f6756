"""Message conversions (rpe_core.transport.wire) and the sample-to-insert rate limiter: no ROS needed
for the limiter; the wire tests use the real generated message classes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rpe_core.transport import wire
from rpe_core.agents.policy import PolicyParameters
from rpe_core.replay.api import SampledBatch, TransitionBatch
from rpe_core.replay.rate_limiter import SampleToInsertRatio

from rpe_interfaces.msg import PolicyParameters as PolicyMsg
from rpe_interfaces.msg import PriorityUpdate, Transitions
from rpe_interfaces.srv import SampleBatch


def _batch(k=5, od=3, ad=2, seed=0):
    rng = np.random.default_rng(seed)
    return TransitionBatch(obs=rng.normal(size=(k, od)).astype(np.float32),
                           action=rng.uniform(-1, 1, (k, ad)).astype(np.float32),
                           reward=rng.normal(size=k).astype(np.float32),
                           next_obs=rng.normal(size=(k, od)).astype(np.float32),
                           terminated=np.array([0, 1, 0, 0, 0][:k], np.float32),
                           truncated=np.array([0, 0, 0, 0, 1][:k], np.float32))


def _transitions(batch=None):
    batch = batch or _batch()
    msg = wire.fill_transitions(Transitions(), batch, env_id='X-v0', sim_id='/sim',
                                policy_version=7, episode_id=np.arange(len(batch)),
                                step_index=np.arange(len(batch)))
    return msg, batch


def test_transitions_round_trip_through_cdr():
    from rclpy.serialization import deserialize_message, serialize_message

    msg, batch = _transitions()
    back = wire.read_transitions(deserialize_message(serialize_message(msg), Transitions),
                                 obs_dim=3, act_dim=2, env_id='X-v0')
    for f in ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated'):
        np.testing.assert_array_equal(getattr(back, f), getattr(batch, f))
    assert msg.policy_version == 7 and msg.count == 5


@pytest.mark.parametrize('mutate, reason', [
    (lambda m: setattr(m, 'obs_dim', 4), 'wrong_dims'),
    (lambda m: setattr(m, 'env_id', 'Other-v0'), 'wrong_env'),
    (lambda m: setattr(m, 'count', 0), 'empty'),
    (lambda m: setattr(m, 'reward', [0.0] * 4), 'bad_length'),
    (lambda m: setattr(m, 'terminated', [0] * 6), 'bad_length'),
    (lambda m: m.next_obs.__setitem__(2, float('inf')), 'non_finite'),
    (lambda m: m.reward.__setitem__(0, float('nan')), 'non_finite'),
    (lambda m: m.action.__setitem__(0, 3.0), 'action_range'),
])
def test_bad_transitions_are_rejected_with_a_reason(mutate, reason):
    msg, _ = _transitions()
    mutate(msg)
    with pytest.raises(wire.WireError) as info:
        wire.read_transitions(msg, obs_dim=3, act_dim=2, env_id='X-v0')
    assert info.value.reason == reason


def test_sample_response_round_trip():
    batch = _batch()
    sampled = SampledBatch(data=batch, indices=np.array([4, 1, 1, 0, 9]),
                           weights=np.linspace(0.2, 1, 5).astype(np.float32),
                           roles=np.array([0, 1, 2, 3, 0], np.uint8), generation=42)
    response = wire.fill_sample_response(SampleBatch.Response(), sampled)
    back = wire.read_sample_response(response)
    np.testing.assert_array_equal(back.indices, sampled.indices)
    np.testing.assert_array_equal(back.weights, sampled.weights)
    np.testing.assert_array_equal(back.roles, sampled.roles)
    np.testing.assert_array_equal(back.data.next_obs, batch.next_obs)
    assert back.generation == 42
    response.weights = response.weights[:-1]
    with pytest.raises(wire.WireError, match='weights'):
        wire.read_sample_response(response)
    err = SampleBatch.Response(status=SampleBatch.Response.NOT_READY, message='filling')
    with pytest.raises(wire.WireError, match='filling'):
        wire.read_sample_response(err)


def test_priority_update_checks_strategy_and_lengths():
    msg = wire.fill_priority_update(PriorityUpdate(), strategy='rpe', generation=3,
                                    indices=[1, 2], priorities=[0.5, 2.0])
    idx, pri, gen = wire.read_priority_update(msg, strategy='rpe')
    assert idx.tolist() == [1, 2] and pri.tolist() == [0.5, 2.0] and gen == 3
    with pytest.raises(wire.WireError, match='per'):
        wire.read_priority_update(msg, strategy='per')
    msg.priorities = [1.0]
    with pytest.raises(wire.WireError, match='1 priorities'):
        wire.read_priority_update(msg, strategy='rpe')


def test_policy_round_trip_and_layout_errors():
    data = np.arange(2 * 3 + 3, dtype=np.float32)
    params = PolicyParameters(version=5, algorithm='td3', names=['layers.0.weight',
                              'layers.0.bias'], shapes=[(3, 2), (3,)], data=data, obs_dim=2,
                              act_dim=3)
    msg = wire.fill_policy(PolicyMsg(), params, env_id='X-v0', updates=11)
    back = wire.read_policy(msg)
    assert back.shapes == [(3, 2), (3,)] and back.version == 5
    np.testing.assert_array_equal(back.data, data)
    msg.shape_ranks = [2]
    with pytest.raises(wire.WireError, match='names'):
        wire.read_policy(msg)


# ------------------------------------------------------------------------ rate limiter
def test_limiter_holds_the_credit_within_the_error_buffer():
    """Simulate a fast producer and a fast consumer that always act when allowed: the
    credit never leaves [-error_buffer, +error_buffer]."""
    limiter = SampleToInsertRatio(samples_per_insert=1.0, min_size_to_sample=100,
                                  error_buffer=10)
    rng = np.random.default_rng(0)
    inserts = batches = 0
    for _ in range(20_000):
        if rng.random() < 0.5:
            if inserts < limiter.allowed_inserts(batches):
                inserts += 1
        elif limiter.can_sample(inserts, batches):
            batches += 1
        if inserts >= 100:
            assert -10 <= limiter.credit(inserts, batches) <= 10
    assert abs(limiter.ratio(inserts, batches) - 1.0) <= 10 / (inserts - 100)


def test_limiter_edges():
    limiter = SampleToInsertRatio(2.0, min_size_to_sample=10, error_buffer=4)
    assert not limiter.can_sample(9, 0)
    assert limiter.can_sample(10, 0)
    assert limiter.allowed_inserts(0) == 10 + 2       # floor(4 / 2)
    assert math.isnan(limiter.ratio(10, 0))
    off = SampleToInsertRatio(0.0, min_size_to_sample=5)
    assert off.can_sample(5, 10**9) and off.allowed_inserts(0) > 10**18
    with pytest.raises(ValueError):
        SampleToInsertRatio(1.0, min_size_to_sample=0)
    with pytest.raises(ValueError):
        SampleToInsertRatio(4.0, min_size_to_sample=1, error_buffer=2)


def test_a_sealed_transitions_message_detects_any_flipped_bit():
    """The checksum: every single-bit flip of a sealed message is caught; the delivery
    fields are read back without decoding the arrays."""
    from rclpy.serialization import serialize_message
    from rpe_interfaces.msg import Transitions

    batch = TransitionBatch(np.ones((2, 3), np.float32), np.zeros((2, 1), np.float32),
                            np.ones(2, np.float32), np.ones((2, 3), np.float32),
                            np.zeros(2, np.float32), np.zeros(2, np.float32))
    msg = wire.fill_transitions(Transitions(), batch, env_id='X-v0', sim_id='/ns/sim',
                                policy_version=1, episode_id=[0, 0], step_index=[0, 1],
                                run_id='r1', seq=40, sim_epoch=9, declared_lost=2)
    raw = serialize_message(msg)
    assert wire.transitions_checksum_ok(raw) is None          # not sealed
    sealed = wire.seal_transitions(raw)
    assert wire.transitions_checksum_ok(sealed) is True
    assert wire.peek_transitions_delivery(sealed) == ('r1', '/ns/sim', 40, 2, 9, 2)
    for i in range(4, len(sealed) - 4):
        for bit in range(8):
            flipped = bytearray(sealed)
            flipped[i] ^= 1 << bit
            assert wire.transitions_checksum_ok(bytes(flipped)) is False, (i, bit)


@pytest.mark.parametrize('header', [b'\x01\x01\x00\x00', b'\x00\x02\x00\x00',
                                    b'\x00\x01\x01\x00', b'\x00\x01\x00\x01'])
def test_peek_requires_the_plain_cdr_header(header):
    """A message rclpy cannot decode (another representation) is malformed for the bag's
    reader too; so is one with encapsulation options rmw never writes."""
    from rclpy.serialization import serialize_message
    from rpe_interfaces.msg import Transitions

    batch = TransitionBatch(np.ones((1, 3), np.float32), np.zeros((1, 1), np.float32),
                            np.ones(1, np.float32), np.ones((1, 3), np.float32),
                            np.zeros(1, np.float32), np.zeros(1, np.float32))
    raw = serialize_message(wire.fill_transitions(
        Transitions(), batch, env_id='X-v0', sim_id='/ns/sim', policy_version=1,
        episode_id=[0], step_index=[0], run_id='r1', seq=0, sim_epoch=9))
    assert raw[:4] == b'\x00\x01\x00\x00'
    assert wire.peek_transitions_delivery(raw) == ('r1', '/ns/sim', 0, 1, 9, 0)
    with pytest.raises(wire.WireError, match='encapsulation header'):
        wire.peek_transitions_delivery(header + raw[4:])


def test_policy_sizes_do_not_wrap_around():
    """uint32 dims whose product wraps in int64: (2**32 - 1)**2 + 2 * (2**32 - 1) + 1
    is 0 mod 2**64, so a layout of no data once passed. Sizes are Python ints, capped."""
    from rpe_core.agents.policy import MAX_VALUES, validate_parameters
    h = 2**32 - 1
    params = PolicyParameters(
        version=1, algorithm='td3', names=['layers.0.weight', 'layers.0.bias',
                                           'layers.1.weight', 'layers.1.bias'],
        shapes=[(h, h), (h,), (1, h), (1,)], data=np.zeros(0, np.float32), obs_dim=h,
        act_dim=1)
    with pytest.raises(ValueError, match=f'over {MAX_VALUES} values'):
        validate_parameters(params)


def test_refusal_reasons_are_bounded_however_long_the_senders_text():
    """Reasons quote the sender's fields; stored in last_rejection / last_refusal and
    published with the statistics, they are cut to REASON_CHARS."""
    from rpe_core.agents.policy import validate_parameters
    from rpe_core.reasons import REASON_CHARS
    from rpe_core.transport import auth

    huge = 'x' * 100_000
    msg = wire.fill_priority_update(PriorityUpdate(), strategy=huge, generation=3,
                                    indices=[1], priorities=[0.5])
    with pytest.raises(wire.WireError) as info:
        wire.read_priority_update(msg, strategy='per')
    assert len(info.value.detail) <= REASON_CHARS and info.value.detail.endswith('...')
    assert len(str(info.value)) <= REASON_CHARS + len('wrong_strategy: ')
    params = PolicyParameters(version=1, algorithm=huge, names=[], shapes=[],
                              data=np.zeros(0, np.float32), obs_dim=1, act_dim=1)
    with pytest.raises(ValueError) as info:
        validate_parameters(params)
    assert len(str(info.value)) <= REASON_CHARS + len('invalid PolicyParameters: ')
    receiver = auth.Authenticator(b'k' * 32, 'run', 'r')
    receiver.refused(f'signed by {huge!r}')
    assert len(receiver.last_refusal) <= REASON_CHARS
