"""ros2_lite's message -> YAML conversion: same text as ros2cli's algorithm, but fast.

Checked against references built independently of ros2_lite: the values each message was
filled with, written out in the test (read back with PyYAML's own parser), and literal
``ros2 topic echo`` texts. The fast path (numeric sequences rendered by ros2_lite) is also
compared with ros2_lite's PyYAML path on the same messages.
"""
import math
import sys
import time

import numpy as np
import pytest
import yaml

from ros2_lite import convert  # tools/ros2_lite is on sys.path (tests/cli/conftest.py)


def slow_path_yaml(msg, **kw) -> str:
    """ros2_lite's ordered dict through plain PyYAML (no fast path)."""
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
def test_fast_path_equals_the_pyyaml_path(kw):
    for msg in sample_messages():
        assert convert.message_to_yaml(msg, **kw) == slow_path_yaml(msg, **kw), type(msg)


def f32(values) -> list:
    return [float(np.float32(v)) for v in values]


HEADER = {'stamp': {'sec': 0, 'nanosec': 0}, 'frame_id': ''}


def expected_contents() -> list:
    """What ``sample_messages()`` put in each message, field by field, in .msg order."""
    nan, inf = float('nan'), float('inf')
    status = [{'level': '\x01', 'name': 'a', 'message': '', 'hardware_id': '',
               'values': [{'key': 'k', 'value': 'v: 1'}]},
              {'level': '\x00', 'name': '', 'message': '', 'hardware_id': 'yes', 'values': []}]
    return [
        {'header': HEADER, 'env_id': 'Hopper-v5', 'sim_id': 'sim: "0"', 'obs_dim': 3,
         'act_dim': 1, 'count': 2, 'policy_version': 0, 'episode_id': [1, 2**63],
         'step_index': [0, 1], 'obs': f32([0.1, -2.5, 1e20, 1e-7, nan, inf]),
         'action': [-inf, 0.0], 'reward': [1.0, 2.0], 'next_obs': [], 'terminated': [0, 1],
         'truncated': [1, 0], 'run_id': '', 'seq': 0, 'sim_epoch': 0, 'declared_lost': 0,
         'log_prob': [], 'auth_sender': '', 'auth_epoch': 0, 'auth_seq': 0, 'mac': [],
         'checksum': 0},
        {'header': HEADER, 'version': 3, 'algorithm': '', 'env_id': '', 'obs_dim': 0,
         'act_dim': 0, 'updates': 0, 'names': ['l0.w', 'l0.b', "it's"],
         'shape_ranks': [2, 1, 0], 'shape_dims': [],
         'data': f32(np.linspace(-1, 1, 300, dtype=np.float32)), 'log_std_min': 0.0,
         'log_std_max': 0.0, 'run_id': '', 'auth_sender': '', 'auth_epoch': 0, 'auth_seq': 0,
         'mac': []},
        {'header': HEADER, 'status': status},
        {'header': HEADER,
         'pose': {'pose': {'position': {'x': 0.0, 'y': 0.0, 'z': 0.0},
                           'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}},
                  'covariance': [i / 7.0 for i in range(36)]}},
        {'header': HEADER, 'height': 1, 'width': 4,
         'fields': [{'name': 'x', 'offset': 0, 'datatype': 7, 'count': 1}],
         'is_bigendian': False, 'point_step': 0, 'row_step': 0, 'data': list(range(200)),
         'is_dense': True},
        {'header': HEADER, 'name': ['j1', 'j2'], 'position': [1.5, 2.0], 'velocity': [],
         'effort': [3.0]},
        {'layout': {'dim': [], 'data_offset': 0}, 'data': ['\x00', 'a']},
        {'data': 'multi\nline'},
        {'data': ''},
    ]


def truncated(value, n):
    """ros2cli's --truncate-length: strings and sequences longer than n keep n items + '...'."""
    if isinstance(value, str):
        return value[:n] + '...' if len(value) > n else value
    if isinstance(value, list):
        items = [truncated(v, n) for v in value[:n]]
        return items + ['...'] if len(value) > n else items
    if isinstance(value, dict):
        return {k: truncated(v, n) for k, v in value.items()}
    return value


def assert_same(got, want, where='msg'):
    """Equal, field order included, NaN equal to NaN, ints stay ints."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and list(got) == list(want), (where, got, want)
        for k in want:
            assert_same(got[k], want[k], f'{where}.{k}')
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), (where, got, want)
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same(g, w, f'{where}[{i}]')
    elif isinstance(want, float) and math.isnan(want):
        assert isinstance(got, float) and math.isnan(got), (where, got)
    else:
        assert type(got) is type(want) and got == want, (where, got, want)


@pytest.mark.parametrize('truncate_length', [None, 128, 4, 1])
def test_yaml_holds_what_the_messages_hold(truncate_length):
    kw = {} if truncate_length is None else {'truncate_length': truncate_length}
    for msg, want in zip(sample_messages(), expected_contents(), strict=True):
        if truncate_length is not None:
            want = truncated(want, truncate_length)
        assert_same(yaml.safe_load(convert.message_to_yaml(msg, **kw)), want,
                    type(msg).__name__)


def test_literal_ros2_topic_echo_texts():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from sensor_msgs.msg import JointState
    joints = JointState(name=['j1', 'j2'], position=[1.5, 2.0], velocity=[], effort=[3.0])
    assert convert.message_to_yaml(joints) == (
        "header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: ''\n"
        'name:\n- j1\n- j2\nposition:\n- 1.5\n- 2.0\nvelocity: []\neffort:\n- 3.0\n')
    diag = DiagnosticArray(status=[DiagnosticStatus(
        level=b'\x02', name='motor: left', values=[KeyValue(key='t', value='41.5')])])
    assert convert.message_to_yaml(diag) == (
        "header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: ''\n"
        'status:\n- level: "\\x02"\n  name: \'motor: left\'\n  message: \'\'\n'
        "  hardware_id: ''\n  values:\n  - key: t\n    value: '41.5'\n")
    assert convert.message_to_yaml(diag, no_arr=True) == (
        "header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: ''\n"
        "status: '<sequence type: diagnostic_msgs/msg/DiagnosticStatus, length: 1>'\n")
    assert convert.message_to_yaml(joints, no_str=True).startswith(
        "header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: '<string length: <0>>'\n"
        "name:\n- '<string length: <2>>'\n- '<string length: <2>>'\n")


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
