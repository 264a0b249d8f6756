"""How `train` turns its flags into its children's ROS arguments."""
from __future__ import annotations

import pytest

pytestmark = pytest.mark.graph


def test_a_flag_not_given_leaves_the_node_default():
    """`--threads` defaults to None ("the cores this process may use"): the learner then
    keeps its own torch_threads default instead of getting the string 'None'."""
    from rpe_learner_node.stack.args import build_stack_parser
    from rpe_learner_node.stack.supervisor import ros_args

    args = build_stack_parser().parse_args(['--env', 'Hopper-v5'])
    assert args.threads is None
    argv = ros_args('learner', {'torch_threads': args.threads, 'seed': 3, 'run_id': 'ab'})
    assert argv == ['--ros-args', '-r', '__node:=learner', '-p', 'seed:=3',
                    '-p', "run_id:='ab'"]


def test_no_key_children_are_unkeyed_whatever_the_environment_says(tmp_path, monkeypatch):
    """--no-key gives every child key_file:=none (unkeyed outright), and no child inherits
    $RPE_RUN_KEY_FILE: a variable left in the shell (another run's key) keys nothing."""
    from rpe_core.cli.train import config_from_args
    from rpe_core.transport import auth
    from rpe_learner_node.stack.args import build_stack_parser
    from rpe_learner_node.stack.nodes import stack_nodes
    from rpe_learner_node.stack.supervisor import child_environment

    stray = auth.make_key_file(tmp_path)
    monkeypatch.setenv(auth.KEY_ENV, str(stray))
    args = build_stack_parser().parse_args(['--env', 'Pendulum-v1', '--no-key', '--out',
                                            str(tmp_path / 'run')])
    config, out, _ = config_from_args(args)
    nodes = stack_nodes(config, args, out, 'r1', out / 'bag')
    assert {n.parameters['key_file'] for n in nodes} == {auth.NO_KEY}
    assert auth.key_file_from(auth.NO_KEY) == ''
    assert auth.Authenticator.from_key_file(auth.NO_KEY, 'r1', 'sim').keyed is False
    assert auth.KEY_ENV not in child_environment()
    assert child_environment()['PYTHONUNBUFFERED'] == '1'


def test_threads_unset_make_the_learner_adaptive_over_the_free_cores(tmp_path, monkeypatch):
    """Without --threads (and OMP_NUM_THREADS) the learner adapts its count within the cores
    the sims and the replay leave free; every other child runs one torch thread."""
    from rpe_core.cli.train import config_from_args
    from rpe_core.training.rng import available_cores
    from rpe_learner_node.stack.args import build_stack_parser
    from rpe_learner_node.stack.nodes import stack_nodes
    from rpe_learner_node.stack.supervisor import child_environment

    monkeypatch.delenv('OMP_NUM_THREADS', raising=False)
    for extra, threads in (([], 0), (['--threads', '2'], 2)):
        args = build_stack_parser().parse_args(['--env', 'Pendulum-v1', '--sims', '2',
                                                '--out', str(tmp_path / f'run{threads}'),
                                                *extra])
        config, out, _ = config_from_args(args)
        learner = next(n for n in stack_nodes(config, args, out, 'r1', None)
                       if n.name == 'learner')
        assert learner.parameters['threads'] == threads
        assert learner.parameters['max_threads'] == max(1, available_cores() - 3)
    assert child_environment('sim')['OMP_NUM_THREADS'] == '1'
    assert child_environment('replay')['OMP_NUM_THREADS'] == '1'
    assert 'OMP_NUM_THREADS' not in child_environment('learner')
