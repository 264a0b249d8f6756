"""`ros2 param list|get|set|describe|dump` (tools/ros2_lite) against a real node process
(tests/cli/_param_node.py: one parameter of every type, ranges, a read-only one), with
ros2param's output formats; the dump is a parameter file the node starts from again."""
import json
import sys

import pytest
import yaml

from _ros2cli import REPO, finish, start_ros2  # tests/cli/_ros2cli.py
from helpers import wait_for

pytestmark = pytest.mark.graph

PARAM_NODE = REPO / 'tests' / 'cli' / '_param_node.py'
NODE = '/cli/param_node'
OWN = ['start_type_description_service', 'use_sim_time']    # rclpy declares these


def _start(spawn, *ros_args):
    proc = spawn([sys.executable, str(PARAM_NODE), *(['--ros-args', *ros_args] if ros_args
                                                     else [])], name='param_node')
    wait_for(lambda: 'param node ready' in proc.log() or not proc.alive(), 30,
             what='the parameter node to start')
    assert proc.alive(), proc.log()
    line = next(x for x in proc.log().splitlines() if x.startswith('param node ready '))
    return proc, json.loads(line[len('param node ready '):])


def _all(procs):
    out = {k: finish(p) for k, p in procs.items()}
    for k, r in out.items():
        assert r.returncode == 0, (k, r.stdout, r.stderr)
    return out


def test_list_get_describe(spawn, ros2):
    node, _ = _start(spawn)
    out = _all({
        'list': start_ros2('param', 'list', NODE),
        'types': start_ros2('param', 'list', NODE, '--param-type', '--filter', '.*int'),
        'prefix': start_ros2('param', 'list', NODE, '--param-prefixes', 'foo'),
        'all': start_ros2('param', 'list', '--spin-time', '3'),
        'int': start_ros2('param', 'get', NODE, 'int_param'),
        'dbl': start_ros2('param', 'get', NODE, 'double_param'),
        'str': start_ros2('param', 'get', NODE, 'str_param'),
        'bool': start_ros2('param', 'get', NODE, 'bool_param'),
        'ints': start_ros2('param', 'get', NODE, 'int_array_param'),
        'strs': start_ros2('param', 'get', NODE, 'str_array_param', '--hide-type'),
        'nested': start_ros2('param', 'get', NODE, 'foo.bar.str_param'),
        'describe': start_ros2('param', 'describe', NODE, 'int_param', 'double_param',
                               'str_param'),
    })
    names = sorted(['bool_param', 'int_param', 'double_param', 'str_param',
                    'bool_array_param', 'int_array_param', 'double_array_param',
                    'str_array_param', 'foo.str_param', 'foo.bar.str_param'] + OWN)
    assert out['list'].stdout.splitlines() == [f'  {n}' for n in names]
    assert out['types'].stdout.splitlines() == ['  int_array_param (type: integer array)',
                                                '  int_param (type: integer)']
    assert out['prefix'].stdout.splitlines() == ['  foo.bar.str_param', '  foo.str_param']
    all_lines = out['all'].stdout.splitlines()
    assert f'{NODE}:' in all_lines, out['all']
    assert all_lines[all_lines.index(f'{NODE}:') + 1:][:len(names)] == [f'  {n}' for n in names]
    assert out['int'].stdout == 'Integer value is: 42\n'
    assert out['dbl'].stdout == 'Double value is: 1.23\n'
    assert out['str'].stdout == 'String value is: Hello World\n'
    assert out['bool'].stdout == 'Boolean value is: True\n'
    assert out['ints'].stdout == 'Integer values are: [1, 2, 3]\n'
    assert out['strs'].stdout == "['foo', 'bar', 'baz']\n"
    assert out['nested'].stdout == 'String value is: foobar\n'
    assert out['describe'].stdout == (
        'Parameter name: int_param\n'
        '  Type: integer\n'
        '  Description: An integer in [0, 100] in steps of 2\n'
        '  Constraints:\n'
        '    Min value: 0\n'
        '    Max value: 100\n'
        '    Step: 2\n'
        'Parameter name: double_param\n'
        '  Type: double\n'
        '  Description: A read-only double\n'
        '  Constraints:\n'
        '    Read only: true\n'
        '    Min value: 0.0\n'
        '    Max value: 10.0\n'
        'Parameter name: str_param\n'
        '  Type: string\n'
        '  Description: A greeting\n'
        '  Constraints:\n'
        '    Additional constraints: one of: Hello World, Hi\n')
    unset = ros2('param', 'get', NODE, 'no_such_param')   # not declared: ros2param's words
    assert (unset.returncode, unset.stdout, unset.stderr) == (1, '', 'Parameter not set\n')
    assert node.alive()


def test_set_then_get_and_refusals(spawn, ros2):
    _start(spawn)
    ok = ros2('param', 'set', NODE, 'int_param', '44', check=True)
    assert ok.stdout == 'Set parameter successful\n'
    assert ros2('param', 'get', NODE, 'int_param', check=True).stdout == \
        'Integer value is: 44\n'
    ok = ros2('param', 'set', NODE, 'double_array_param', '[0.5, 1.5]', check=True)
    assert ros2('param', 'get', NODE, 'double_array_param', '--hide-type',
                check=True).stdout == '[0.5, 1.5]\n'
    # refused by the node: ros2param says why on stderr (and exits 0, as ros2param does)
    for name, value, why in (
            ('double_param', '2.0', 'Trying to set a read-only parameter: double_param.'),
            ('int_param', '101', 'Parameter int_param out of range. Min: 0, Max: 100, '
                                 'value: 101'),
            ('int_param', '43', 'The parameter value for int_param is not a valid step. '
                                'Min: 0, max: 100, value: 43, step: 2'),
            ('int_param', 'abc', "Wrong parameter type, expected 'Type.INTEGER' got "
                                 "'Type.STRING'")):
        r = ros2('param', 'set', NODE, name, value, check=True)
        assert (r.stdout, r.stderr) == ('', f'Setting parameter failed: {why}\n'), r
    assert ros2('param', 'get', NODE, 'int_param', check=True).stdout == \
        'Integer value is: 44\n'
    missing = ros2('param', 'get', '/cli/nobody', 'x', '--timeout', '1')
    assert missing.returncode == 1 and missing.stderr.strip() == 'Node not found'


def test_dump_is_a_parameter_file_the_node_starts_from(spawn, ros2, tmp_path):
    node, started = _start(spawn)
    ros2('param', 'set', NODE, 'foo.bar.str_param', 'changed', check=True)
    dump = ros2('param', 'dump', NODE, check=True).stdout
    assert dump.startswith(f'{NODE}:\n  ros__parameters:\n    bool_array_param:\n'
                           '    - false\n    - false\n    - true\n    bool_param: true\n')
    params = yaml.safe_load(dump)[NODE]['ros__parameters']
    assert params['foo'] == {'bar': {'str_param': 'changed'}, 'str_param': 'foo'}
    assert params['int_array_param'] == [1, 2, 3] and params['double_param'] == 1.23
    assert params['use_sim_time'] is False
    # rclpy's own parameter-file reader takes it, and the node started again from it
    # (rcl's YAML parser) has the dumped values
    from rclpy.parameter import parameter_dict_from_yaml_file
    path = tmp_path / 'params.yaml'
    path.write_text(dump)
    loaded = parameter_dict_from_yaml_file(str(path), target_nodes=[NODE])
    assert loaded['foo.bar.str_param'].value.string_value == 'changed'
    node.stop()
    _, restarted = _start(spawn, '--params-file', str(path))
    want = dict(started, **{'foo.bar.str_param': 'changed'})
    assert restarted == want


def test_describe_and_dump_the_replay_node(spawn, ros2):
    """The project's own node: `describe` shows the parameter table's descriptor, `dump`
    holds every declared parameter with the table's default."""
    from rpe_graph import params
    replay = spawn(['ros2', 'run', 'rpe_replay_node', 'replay'], name='replay')
    wait_for(lambda: 'replay ready' in replay.log() or not replay.alive(), 120,
             what='the replay node to start')
    assert replay.alive(), replay.log()
    table = {p.name: p for p in params.REPLAY}
    p = table['buffer_size']
    d = ros2('param', 'describe', '/replay', 'buffer_size', 'buffer', check=True).stdout
    assert d.startswith('Parameter name: buffer_size\n  Type: integer\n'
                        f'  Description: {p.description}\n  Constraints:\n'
                        f'    Read only: true\n    Min value: {p.low}\n'
                        f'    Max value: {p.high}\n'
                        'Parameter name: buffer\n'), d
    assert f"    Additional constraints: one of: {', '.join(table['buffer'].choices)}\n" in d
    dumped = yaml.safe_load(ros2('param', 'dump', '/replay', check=True).stdout)
    values = dumped['/replay']['ros__parameters']
    assert set(table) <= set(values)
    assert values['buffer_size'] == p.default and values['buffer'] == table['buffer'].default
