"""Every rpe_interfaces message and the SampleBatch service, across two processes.

A spawned process publishes (or serves); this test's own rclpy context subscribes (or
calls) on the test's ROS_DOMAIN_ID, and the received content is compared field by field
with a freshly built copy (float32 arrays from numpy, uint8 arrays, int64 indices, uint64
extremes, NaN, unicode strings).
"""
import math
import pathlib
import sys
import time

import numpy as np
import pytest

from helpers import spin_until, wait_for

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _messages  # noqa: E402  (tests/interfaces/_messages.py, shared with _pub_all.py)

pytestmark = pytest.mark.graph

F32 = {'float'}
SEQ_DTYPES = {'float': np.float32, 'double': np.float64, 'uint8': np.uint8, 'int64': np.int64,
              'uint64': np.uint64, 'uint32': np.uint32, 'int8': np.int8}


def assert_same(received, expected, path=''):
    """Field-by-field equality; float32 scalars compared after float32 rounding, NaN == NaN."""
    assert type(received) is type(expected), path
    for name, ftype in expected.get_fields_and_field_types().items():
        got, want, where = getattr(received, name), getattr(expected, name), f'{path}.{name}'
        if hasattr(want, 'get_fields_and_field_types'):
            assert_same(got, want, where)
        elif ftype.startswith('sequence<') and ftype[9:-1] in SEQ_DTYPES:
            dtype = SEQ_DTYPES[ftype[9:-1]]
            got_a, want_a = np.asarray(got), np.asarray(want, dtype=dtype)
            assert got_a.dtype == dtype, (where, got_a.dtype)
            np.testing.assert_array_equal(got_a, want_a, err_msg=where)
        elif ftype in F32:
            g, w = np.float32(got), np.float32(want)
            assert (math.isnan(w) and math.isnan(g)) or g == w, (where, got, want)
        else:
            assert got == want, (where, got, want)


def test_all_messages_roundtrip_between_processes(ros_context, spawn):
    pub = spawn([sys.executable, str(HERE / '_pub_all.py')], name='pub_all')
    node = rclpy_node(ros_context, 'roundtrip_subscriber')
    received = {}
    for name, build in _messages.BUILDERS.items():
        node.create_subscription(type(build()), _messages.topic(name),
                                 lambda msg, name=name: received.setdefault(name, msg), 10)
    try:
        spin_until(node, lambda: len(received) == len(_messages.BUILDERS) or not pub.alive(),
                   timeout=60, what='one message of every type')
    except AssertionError:
        raise AssertionError(f'got {sorted(received)}\n{pub.log()}')
    assert pub.alive(), pub.log()

    for name, build in _messages.BUILDERS.items():
        assert_same(received[name], build(), name)

    # spot checks written out, independent of the builders
    t = received['Transitions']
    obs = np.frombuffer(t.obs, dtype=np.float32).reshape(t.count, t.obs_dim)
    assert obs.shape == (5, 11) and obs[4, 10] == np.float32(54 * np.float32(0.1) - 2)
    assert list(t.terminated) == [0, 0, 1, 0, 0] and list(t.truncated)[-1] == 255
    assert t.policy_version == 2**64 - 1 and t.header.stamp.nanosec == 123_456_789
    p = received['PriorityUpdate']
    assert list(p.indices) == [0, 1, 999_999, 2**62, -1, -(2**63)]
    assert len(received['PolicyParameters'].data) == 256 * 11 + 256 + 3 * 256
    assert math.isnan(received['TrainingStats'].actor_loss)
    assert received['ReplayStats'].last_rejection.endswith('(ünïcödé ok)')
    assert received['ReplayStats'].nbytes == 2**33


def rclpy_node(context, name):
    import rclpy
    return rclpy.create_node(name, context=context)


def call(node, client, request, timeout=30.0):
    future = client.call_async(request)
    spin_until(node, future.done, timeout=timeout, what='a SampleBatch response')
    return future.result()


def test_sample_batch_service_roundtrip(ros_context, spawn):
    from rpe_interfaces.srv import SampleBatch

    server = spawn([sys.executable, str(HERE / '_sample_server.py')], name='sample_server')
    node = rclpy_node(ros_context, 'sample_client')
    client = node.create_client(SampleBatch, '/replay/sample')
    wait_for(lambda: client.wait_for_service(timeout_sec=0.2) or not server.alive(), 60,
             what='the SampleBatch service')
    assert server.alive(), server.log()

    for bad in (0, 1025, 2**32 - 1):
        response = call(node, client, SampleBatch.Request(batch_size=bad))
        assert response.status == SampleBatch.Response.BAD_SIZE, bad
        assert response.message == f'batch_size {bad} not in [1, 1024]'
        assert response.count == 0 and len(response.indices) == 0

    # the server keeps serving good requests after bad ones
    for batch, actor in ((256, 0), (1024, 100), (1, 0)):
        t0 = time.monotonic()
        response = call(node, client, SampleBatch.Request(batch_size=batch,
                                                           actor_batch_size=actor))
        assert time.monotonic() - t0 < 30
        assert response.status == SampleBatch.Response.OK and response.message == ''
        assert (response.count, response.obs_dim, response.act_dim) == (batch, 4, 2)
        indices = np.asarray(response.indices)
        assert indices.dtype == np.int64 and indices[0] == -1
        np.testing.assert_array_equal(indices, np.arange(batch, dtype=np.int64) * 3 - 1)
        np.testing.assert_array_equal(np.asarray(response.weights), np.full(batch, 0.5, np.float32))
        roles = np.asarray(response.roles)
        assert roles.dtype == np.uint8 and int(roles.sum()) == (actor or batch)
        obs = np.frombuffer(response.obs, dtype=np.float32).reshape(batch, 4)
        np.testing.assert_array_equal(obs.ravel(), np.arange(batch * 4, dtype=np.float32) * 0.25)
        np.testing.assert_array_equal(np.asarray(response.next_obs), obs.ravel() + 1)
        assert len(response.action) == batch * 2 and response.action[0] == -1.0
        np.testing.assert_array_equal(np.asarray(response.terminated), np.arange(batch) % 2)
        assert response.generation > 1000
    assert server.alive(), server.log()
