"""Node parameters: named as rpe-train's flags, defaults from the config, descriptors that
`ros2 param describe` shows, and a bad value exits 2 with one line that names it."""
from __future__ import annotations

import subprocess
import time

import pytest

pytestmark = pytest.mark.graph

NODES = {'sim': 'rpe_sim_node', 'replay': 'rpe_replay_node', 'learner': 'rpe_learner_node',
         'recorder': 'rpe_replay_node'}


def _run(node, *params, timeout=120):
    cmd = ['ros2', 'run', NODES[node], node, '--ros-args']
    for p in params:
        cmd += ['-p', p]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize('node, param, value, says', [
    ('replay', 'buffer_size', 'abc', "expected an integer, got 'abc'"),      # wrong type
    ('replay', 'buffer_size', '0', 'out of range [1, inf]'),                 # out of range
    ('replay', 'buffer', 'nope', "'nope' is not one of uniform, per"),       # not a choice
    ('replay', 'error_buffer', '0.5', 'out of range [1, inf]'),
    ('replay', 'replay', "'[1, 2]'", 'expected a YAML mapping'),
    ('sim', 'exploration_noise', '-0.1', 'out of range [0, inf]'),
    ('sim', 'steps', '1.5', 'expected an integer, got 1.5'),
    ('sim', 'max_in_flight_messages', '100000', 'out of range [1, 500]'),
    ('sim', 'wrappers', "'[flatten]'", "unknown wrapper 'flatten'"),
    ('sim', 'env_kwargs', "'[1]'", 'expected a YAML dict'),
    ('learner', 'algo', 'ddpg', "'ddpg' is not one of td3, sac"),
    ('learner', 'seed', '-1', 'out of range [0, inf]'),
    ('learner', 'checkpoint_every', 'often', "expected an integer, got 'often'"),
    ('recorder', 'compression', 'lz4', "'lz4' is not one of zstd, none"),
    ('recorder', 'flush_period', '0', 'out of range [0.001, 86400]'),
    ('recorder', 'throttle', '[policy]', 'entries are NAME:SECONDS, got'),
    ('recorder', 'throttle', "'policy:1'", "expected a list, got 'policy:1'"),
])
def test_a_bad_value_exits_2_with_one_line_naming_it(ros_domain, node, param, value, says):
    result = _run(node, f'{param}:={value}')
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f'{node}: parameter {param}: '), lines
    assert says in lines[0], lines
    assert 'Traceback' not in result.stderr + result.stdout


def test_an_integer_for_a_float_parameter_is_that_float(ros_domain):
    """`-p updates_per_step:=2` (rpe-train's flag is an int) works on the replay's float
    parameter."""
    proc = subprocess.Popen(['ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args',
                             '-p', 'updates_per_step:=2', '-p', 'error_buffer:=4'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in proc.stdout:
            if 'replay ready' in line:
                break
        assert 'updates_per_step=2.0' in line and 'error_buffer=4.0' in line, line
    finally:
        proc.terminate()
        proc.wait(30)


def _describe(listener, node_name, timeout=60):
    """{name: (ParameterDescriptor, value)} from the node's own parameter services."""
    import rclpy
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
    from rclpy.parameter import parameter_value_to_python

    node = listener.node

    def call(srv, name, request):
        # Fast DDS drops a response whose reader the server has not matched within 100 ms
        # (rmw_fastrtps "client will not receive response"); on a loaded machine that
        # happens, so a request is repeated until the deadline rather than waited on once.
        client = node.create_client(srv, f'/{node_name}/{name}')
        assert client.wait_for_service(timeout_sec=timeout), f'/{node_name}/{name}'
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            future = client.call_async(request)
            rclpy.spin_until_future_complete(node, future, executor=listener.executor,
                                             timeout_sec=min(5.0, deadline - time.monotonic()))
            if future.done():
                return future.result()
            client.remove_pending_request(future)
        raise AssertionError(f'/{node_name}/{name} did not answer in {timeout} s')
    names = list(call(ListParameters, 'list_parameters', ListParameters.Request()).result.names)
    # rclpy's own: use_sim_time, start_type_description_service
    names = [n for n in names if n not in ('use_sim_time', 'start_type_description_service')]
    descriptors = call(DescribeParameters, 'describe_parameters',
                       DescribeParameters.Request(names=names)).descriptors
    values = call(GetParameters, 'get_parameters', GetParameters.Request(names=names)).values
    return {d.name: (d, parameter_value_to_python(v)) for d, v in zip(descriptors, values)}


def test_describe_parameters_shows_descriptions_ranges_and_config_defaults(
        spawn, listener, tmp_path):
    """What `ros2 param describe` shows, queried from the running nodes: every parameter
    has a description; numbers have their range; names and defaults are the config's."""
    import yaml
    from rpe_core.config import AgentConfig, TrainConfig
    from rpe_graph import params

    config = tmp_path / 'config.yaml'      # the learner's config-backed defaults come from it
    config.write_text(yaml.safe_dump({'algo': 'sac', 'buffer': 'per', 'seed': 5,
                                      'agent': {'batch_size': 32, 'hidden': [16, 16]}}))
    spawn(['ros2', 'run', 'rpe_replay_node', 'replay'], name='replay')
    # Another run's id: the sim ignores this replay's flow and never steps.
    spawn(['ros2', 'run', 'rpe_sim_node', 'sim', '--ros-args', '-p', 'run_id:=another'],
          name='sim')
    spawn(['ros2', 'run', 'rpe_learner_node', 'learner', '--ros-args', '-p', f'config:={config}',
           '-p', 'seed:=6'], name='learner')
    spawn(['ros2', 'run', 'rpe_replay_node', 'recorder', '--ros-args', '-p',
           f'output:={tmp_path / "bag"}', '-p', 'flush_period:=2'], name='recorder')
    train, agent = TrainConfig(), AgentConfig()
    for node, table in (('replay', params.REPLAY), ('sim', params.SIM),
                        ('learner', params.LEARNER), ('recorder', params.RECORDER)):
        described = _describe(listener, node)
        assert set(described) == {p.name for p in table}, (node, sorted(described))
        for p in table:
            d, _ = described[p.name]
            assert d.description, (node, p.name)
            assert d.read_only == (not p.live), (node, p.name)
            if p.low is not None and isinstance(p.default, int) and \
                    not isinstance(p.default, bool):
                r = d.integer_range[0]
                assert (r.from_value, r.to_value) == (p.low, p.high), (node, p.name)
            elif p.low is not None:
                r = d.floating_point_range[0]
                assert (r.from_value, r.to_value) == (p.low, p.high), (node, p.name)
            if p.choices:
                assert d.additional_constraints == 'one of: ' + ', '.join(p.choices)
        values = {k: v for k, (_, v) in described.items()}
        if node == 'replay':
            assert values['buffer'] == train.buffer and values['buffer_size'] == train.buffer_size
            assert values['start_steps'] == train.start_steps
            assert values['updates_per_step'] == float(train.updates_per_step)
            assert described['buffer_size'][0].integer_range[0].from_value == 1
        elif node == 'sim':
            assert values['env'] == train.env and values['steps'] == train.steps
            assert values['exploration_noise'] == agent.exploration_noise
            assert values['eval_every'] == train.eval_every
            assert not described['exploration_noise'][0].read_only     # read while running
        elif node == 'recorder':   # the bag writer's defaults; an integer for a float
            assert (values['compression'], values['chunk_size']) == ('zstd', 1 << 20)
            assert values['flush_period'] == 2.0 and values['throttle'] == ['policy:10.0']
        else:   # the file's values, overridden by a parameter
            assert (values['algo'], values['buffer'], values['seed']) == ('sac', 'per', 6)
            assert values['checkpoint_every'] == train.checkpoint_every
            assert values['env'] == train.env


def _doc_default(cell: str, default) -> bool:
    """Whether a table's default cell (``10,000``, ``1e+06``, ``true``, `` `''` ``) says
    ``default``."""
    text = cell.strip().strip('`').replace(',', '')
    if isinstance(default, bool):
        return text == str(default).lower()
    if isinstance(default, (int, float)):
        try:
            return float(text) == float(default)
        except ValueError:
            return False
    return text == ("''" if default == '' else str(default))


def test_docs_list_every_parameter_with_its_default():
    """docs/graph.md's "Node parameters" tables name every parameter of every node, with
    the default the node declares."""
    import pathlib

    from rpe_graph import params

    doc = (pathlib.Path(__file__).resolve().parents[2] / 'docs' / 'graph.md').read_text()
    section = doc.split('## Node parameters', 1)[1].split('\n## ', 1)[0]
    for node, table in (('sim', params.SIM), ('replay', params.REPLAY),
                        ('learner', (params.LEARNER_CONFIG,) + tuple(params.LEARNER)),
                        ('recorder', params.RECORDER)):
        part = section.split(f'`{node}`:', 1)[1].split('\n\n`', 1)[0]
        rows = {}
        for line in part.splitlines():
            cells = [c.strip() for c in line.strip().strip('|').split('|')]
            if len(cells) >= 2 and cells[0].startswith('`'):
                rows[cells[0].strip('`')] = cells[1]
        missing = [p.name for p in table if p.name not in rows]
        assert not missing, (node, missing)
        wrong = [(p.name, rows[p.name], p.default) for p in table
                 if not _doc_default(rows[p.name], p.default)]
        assert not wrong, (node, wrong)


@pytest.mark.parametrize('node, given, says', [
    ('sim', 'env_id:=Walker2d-v5', 'unknown parameter env_id (did you mean env?)'),
    ('replay', 'capacity:=1000', 'unknown parameter capacity'),
    ('replay', 'min_size_to_sample:=10', 'unknown parameter min_size_to_sample'),
    ('learner', 'config_file:=x.yaml', 'unknown parameter config_file (did you mean config?)'),
    ('sim', 'max_steps:=10', 'unknown parameter max_steps (did you mean steps?)'),
])
def test_an_unknown_parameter_exits_2_with_a_suggestion(ros_domain, node, given, says):
    """rclpy ignores an override that a node does not declare; the nodes refuse it."""
    result = _run(node, given)
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines == [f'{node}: {says}'], lines
    assert 'Traceback' not in result.stderr + result.stdout


def test_an_unknown_name_in_a_parameters_file_is_refused_before_the_recorder_opens_a_bag(
        ros_domain, tmp_path):
    import yaml

    bag = tmp_path / 'bag'
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump({'recorder': {'ros__parameters': {
        'output': str(bag), 'flush_periode': 0.5}}}))
    result = subprocess.run(['ros2', 'run', 'rpe_replay_node', 'recorder', '--ros-args',
                             '--params-file', str(path)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert result.stderr.strip() == ('recorder: unknown parameter flush_periode '
                                     '(did you mean flush_period?)'), result.stderr
    assert not bag.exists()


def test_unknown_names_are_named_with_the_closest_declared_one():
    from rpe_graph.graph import unknown_name

    assert unknown_name({'env'}, {'env', 'seed'}) is None
    assert unknown_name({'env_id'}, {'env', 'seed'}) == \
        'unknown parameter env_id (did you mean env?)'
    assert unknown_name({'recrod'}, {'env', 'record'}, 'launch argument') == \
        'unknown launch argument recrod (did you mean record?)'
    assert unknown_name({'zzz'}, {'env'}) == 'unknown parameter zzz'
