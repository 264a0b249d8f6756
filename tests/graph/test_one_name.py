"""One name, one sim: a second sim with a name already live in the run is refused at start
(a graph probe), its interleaved epochs are refused at run time, and `train` exits
non-zero naming the duplicate."""
from __future__ import annotations

import os
import re
import time

import numpy as np
import pytest
from helpers import sealed_hopper_transitions

pytestmark = [pytest.mark.graph, pytest.mark.slow]

SMALL = ['--set', 'agent.batch_size=64', '--set', 'agent.hidden=[64,64]', '--no-progress']


def test_a_second_sim_with_a_live_name_is_refused_and_train_exits_non_zero(spawn, tmp_path):
    import yaml

    out, ns = tmp_path / 'run', f'/rpe_one_name_{os.getpid()}'
    train = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--algo', 'td3', '--buffer',
                   'rpe', '--env', 'Hopper-v5', '--steps', '100000', '--start-steps', '300',
                   '--eval-every', '100000', '--eval-episodes', '1', '--out', str(out),
                   '--namespace', ns, '--no-record', *SMALL], name='train')
    deadline = time.monotonic() + 240
    while not ((out / 'train.csv').exists() and (out / 'config.yaml').exists()):
        assert time.monotonic() < deadline and train.alive(), train.log()[-3000:]
        time.sleep(0.5)
    run_id = yaml.safe_load((out / 'config.yaml').read_text())['meta']['run_id']
    stranger = spawn(['ros2', 'run', 'rpe_sim_node', 'sim', '--ros-args', '-r', f'__ns:={ns}',
                      '-r', '__node:=sim', '-p', 'env:=Hopper-v5', '-p', f'run_id:={run_id}'],
                     name='stranger')
    assert stranger.popen.wait(60) == 2, stranger.log()[-3000:]
    refusal = [line for line in stranger.log().splitlines() if line.startswith('sim: ')]
    assert refusal == [f'sim: a node named {ns}/sim is already live in this run; refusing '
                       'to start a second one (give each sim its own name: -r __node:=sim_N)'], \
        stranger.log()[-2000:]
    assert 'continuing at step' not in stranger.log()   # it never took the run's stream
    assert train.popen.wait(120) not in (0, None), train.log()[-3000:]
    assert re.search(rf'train: ERROR: two nodes named {ns}/sim are live in this run',
                     train.log()), train.log()[-3000:]


def test_interleaved_epochs_of_one_sim_name_are_refused_at_run_time(spawn, listener):
    """A real replay gets one sim name's messages from two epochs, interleaved (two
    processes under one name): the earlier epoch's message after the later one is
    refused, with one ERROR line, and nothing of it is stored."""
    from rpe_interfaces.msg import ReplayStats, Transitions
    from rpe_graph import graph

    replay = spawn(['ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args', '-p',
                    'env:=Hopper-v5', '-p', 'stats_period:=0.2', '-p', 'start_steps:=1000'],
                   name='replay')
    listener.watch(ReplayStats, graph.REPLAY_STATS)
    pub = listener.node.create_publisher(Transitions, graph.TRANSITIONS, graph.TRANSITIONS_QOS)
    listener.spin_until(lambda: pub.get_subscription_count() > 0 and
                        graph.REPLAY_STATS in listener.latest, 60, 'the replay')
    rng = np.random.default_rng(0)

    def send(epoch, seq):
        pub.publish(sealed_hopper_transitions(rng, '/twin/sim', seq, epoch))
        listener.spin_for(0.3)

    send(epoch=111, seq=0)       # the first process
    send(epoch=222, seq=5)       # a second one under the same name (looks like a restart)
    send(epoch=111, seq=5)       # the first again: two live processes
    listener.spin_until(lambda: listener.latest[graph.REPLAY_STATS].rejected_transitions >= 1,
                        30, 'the refusal')
    stats = listener.latest[graph.REPLAY_STATS]
    assert stats.inserts == 10 and 'two sims named /twin/sim' in stats.last_rejection, stats
    replay.stop()
    errors = [line for line in replay.log().splitlines() if 'two sims named' in line]
    assert len(errors) == 1 and '[ERROR]' in errors[0], replay.log()[-2000:]


def test_an_epoch_that_comes_back_is_two_processes_a_new_one_a_restart():
    from rpe_graph.one_name import EpochWatch

    watch = EpochWatch()
    assert watch.check('/a/sim', 1) is None and watch.check('/a/sim', 1) is None
    assert watch.check('/a/sim', 2) is None            # a restart
    assert watch.check('/b/sim', 1) is None            # another name: its own stream
    assert 'two sims named /a/sim' in watch.check('/a/sim', 1)
    assert watch.check('/a/sim', 2) is None            # the later process goes on
    assert watch.check('/a/sim', 0) is None            # unsequenced: not a stream
    assert watch.refused == {'/a/sim': 1}
