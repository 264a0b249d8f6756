"""ros2_lite's message -> YAML conversion: same text as ros2cli's algorithm, but fast.

The reference is rosidl_runtime_py's message_to_yaml algorithm run through plain PyYAML
(ros2_lite's slow path); the fast path renders numeric sequences itself.
"""
import math
import sys
import time

import numpy as np
import pytest
import yaml

from ros2_lite import convert  # tools/ros2_lite is on sys.path (tests/cli/conftest.py)


def reference_yaml(msg, **kw) -> str:
    """rosidl_runtime_py.message_to_yaml, step by step (no fast path)."""
    data = convert.message_to_ordereddict(msg, **kw)
    return yaml.dump(data, Dumper=convert._Dumper, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=False)


def sample_messages():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rpe_interfaces.msg import PolicyParameters, Transitions
    from sensor_msgs.msg import JointState, PointCloud2, PointField
    from std_msgs.msg import ByteMultiArray, String

    t = Transitions(env_id='Hopper-v5', sim_id='sim: "0"', obs_dim=3, act_dim=1, count=2)
    t.episode_id = [1, 2**63]
    t.step_index = [0, 1]
    t.obs = np.array([0.1, -2.5, 1e20, 1e-7, float('nan'), float('inf')], dtype=np.float32)
    t.action = np.array([-float('inf'), 0.0], dtype=np.float32)
    t.reward = np.array([1.0, 2.0], dtype=np.float32)
    t.terminated = [0, 1]
    t.truncated = [1, 0]
    p = PolicyParameters(version=3, names=['l0.w', 'l0.b', "it's"], shape_ranks=[2, 1, 0])
    p.data = np.linspace(-1, 1, 300, dtype=np.float32)
    diag = DiagnosticArray(status=[
        DiagnosticStatus(level=b'\x01', name='a', values=[KeyValue(key='k', value='v: 1')]),
        DiagnosticStatus(name='', hardware_id='yes'),
    ])
    pose = PoseWithCovarianceStamped()
    pose.pose.covariance = np.arange(36, dtype=np.float64) / 7.0
    cloud = PointCloud2(height=1, width=4, is_dense=True, is_bigendian=False,
                        fields=[PointField(name='x', offset=0, datatype=7, count=1)])
    cloud.data = bytes(range(200))
    joints = JointState(name=['j1', 'j2'], position=[1.5, 2.0], velocity=[], effort=[3.0])
    return [t, p, diag, pose, cloud, joints, ByteMultiArray(data=[b'\x00', b'a']),
            String(data='multi\nline'), String(data='')]


@pytest.mark.parametrize('kw', [
    {}, {'truncate_length': 128}, {'truncate_length': 3}, {'no_arr': True}, {'no_str': True},
])
def test_fast_yaml_equals_ros2cli_algorithm(kw):
    for msg in sample_messages():
        assert convert.message_to_yaml(msg, **kw) == reference_yaml(msg, **kw), type(msg)


def test_known_output_format():
    from rpe_interfaces.msg import Transitions
    msg = Transitions(env_id='Hopper-v5', count=2)
    msg.reward = np.array([1.0, 0.5], dtype=np.float32)
    text = convert.message_to_yaml(msg, truncate_length=128)
    assert text.startswith('header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: \'\'\n'
                           'env_id: Hopper-v5\n')
    assert 'reward:\n- 1.0\n- 0.5\nnext_obs: []\n' in text
    assert "obs: '<sequence type: float, length: 0>'" in convert.message_to_yaml(
        msg, no_arr=True)
    msg.obs = np.zeros(200, dtype=np.float32)
    lines = convert.message_to_yaml(msg, truncate_length=128).splitlines()
    start = lines.index('obs:')
    assert lines[start + 128] == '- 0.0' and lines[start + 129] == "- '...'"


def test_100k_float_array_is_fast():
    from rpe_interfaces.msg import Transitions
    msg = Transitions()
    msg.obs = np.arange(100_000, dtype=np.float32) * 0.25
    t0 = time.perf_counter()
    text = convert.message_to_yaml(msg)
    elapsed = time.perf_counter() - t0
    assert elapsed < 1.0, f'{elapsed:.2f} s'
    lines = text.splitlines()
    start = lines.index('obs:')
    assert lines[start + 1] == '- 0.0' and lines[start + 100_000] == '- 24999.75'
    assert convert._float_text(float(np.float32(0.1))) == repr(float(np.float32(0.1)))
    assert math.isnan(float(yaml.safe_load(convert._float_text(float('nan')))))


def test_csv():
    from std_msgs.msg import Header
    from sensor_msgs.msg import JointState
    msg = JointState(header=Header(frame_id='f'), name=['a', 'b'], position=[1.0, 2.0])
    assert convert.message_to_csv(msg) == '0,0,f,a,b,1.0,2.0,,'
