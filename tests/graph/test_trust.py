"""Only the run's own nodes count: a keyed `train` run (real processes over real DDS) and a
stranger on its domain who knows the namespace and the run id, but not the key.

One run serves the probes (each is short: the run's start is the cost); the module's
last test stops it and reads back what the replay stored.
"""
from __future__ import annotations

import array
import os
import random
import signal
import stat
import subprocess
import time

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.graph, pytest.mark.slow]

SMALL = ['--set', 'agent.batch_size=64', '--set', 'agent.hidden=[64,64]', '--no-progress']
FORGED_REWARD = 123.25      # a value no Hopper step has: a forged row is easy to find


class KeyedRun:
    def __init__(self, out, ns, domain, popen, log_path):
        self.out, self.ns, self.domain, self.popen, self.log_path = \
            out, ns, domain, popen, log_path

    def log(self) -> str:
        return self.log_path.read_text(errors='replace')

    def stop(self) -> int:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGINT)
            try:
                self.popen.wait(90)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(5)
        return self.popen.returncode


@pytest.fixture(scope='module')
def keyed_run(tmp_path_factory):
    import yaml

    from rpe_core.domains import acquire_domain

    domain, lock = acquire_domain(random.sample(range(1, 101), 100), timeout=300)
    base = tmp_path_factory.mktemp('trust')
    out, ns = base / 'run', f'/rpe_trust_{os.getpid()}'
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain), 'PYTHONUNBUFFERED': '1',
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    env.pop('RPE_RUN_KEY_FILE', None)
    log_path = base / 'train.log'
    with open(log_path, 'wb') as log:
        popen = subprocess.Popen(
            ['ros2', 'run', 'rpe_learner_node', 'train', '--algo', 'td3', '--buffer', 'rpe',
             '--env', 'Hopper-v5', '--steps', '100000', '--start-steps', '300',
             '--eval-every', '100000', '--eval-episodes', '1', '--policy-period', '5',
             '--snapshot-period', '0', '--out', str(out), '--namespace', ns, '--no-record',
             *SMALL], stdout=log, stderr=subprocess.STDOUT, env=env, cwd=str(REPO),
            start_new_session=True)
    run = KeyedRun(out, ns, domain, popen, log_path)
    deadline = time.monotonic() + 300
    while not ((out / 'train.csv').exists() and (out / 'config.yaml').exists()):
        assert time.monotonic() < deadline and popen.poll() is None, run.log()[-3000:]
        time.sleep(0.5)
    run.run_id = yaml.safe_load((out / 'config.yaml').read_text())['meta']['run_id']
    yield run
    run.stop()
    lock.close()


@pytest.fixture
def stranger(keyed_run):
    """An rclpy node on the run's domain: someone without the key."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context, domain_id=keyed_run.domain)
    node = rclpy.create_node('stranger', namespace=keyed_run.ns, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    class Stranger:
        def __init__(self):
            self.latest = {}

        def watch(self, msg_type, topic, qos, raw=False):
            def cb(msg, topic=topic):
                self.latest[topic] = msg
            node.create_subscription(msg_type, topic, cb, qos, raw=raw)

        def spin_until(self, predicate, timeout, what):
            deadline = time.monotonic() + timeout
            while not predicate():
                assert time.monotonic() < deadline, f'timed out waiting for {what}: ' + str(
                    {k: v for k, v in self.latest.items() if 'stats' in k})[:3000]
                assert keyed_run.popen.poll() is None, keyed_run.log()[-3000:]
                executor.spin_once(timeout_sec=0.05)

        def spin_for(self, seconds):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)

        def call(self, client, request, timeout=60):
            # Fast DDS drops a response whose reader the server has not matched yet (on a
            # loaded machine that happens): a request is repeated until the deadline.
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                future = client.call_async(request)
                end = time.monotonic() + 5
                while not future.done() and time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
                if future.done():
                    return future.result()
                client.remove_pending_request(future)
            raise AssertionError(f'no answer in {timeout} s')

    s = Stranger()
    s.node, s.executor = node, executor
    yield s
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()


def _descendants(pid: int) -> list[int]:
    parents = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/stat') as fh:
                    parents[int(entry)] = int(fh.read().rsplit(')', 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                pass
    found, todo = [], [pid]
    while todo:
        this = todo.pop()
        kids = [p for p, parent in parents.items() if parent == this]
        found += kids
        todo += kids
    return found


def test_the_key_is_private_and_in_no_childs_argv(keyed_run):
    from rpe_core.transport import auth

    path = keyed_run.out / auth.KEY_FILE
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key_hex = path.read_text().strip()
    def node_argvs():
        argvs = []
        for pid in _descendants(keyed_run.popen.pid):
            try:
                argv = open(f'/proc/{pid}/cmdline', 'rb').read().replace(b'\0', b' ').decode()
                environ = open(f'/proc/{pid}/environ', 'rb').read().decode(errors='replace')
            except OSError:     # gone meanwhile
                continue
            assert key_hex not in argv and key_hex not in environ, argv
            if '__node:=' in argv:
                argvs.append(argv)
        return argvs

    deadline = time.monotonic() + 120
    while len(argvs := node_argvs()) < 3:      # replay, learner, sim
        assert time.monotonic() < deadline, argvs
        time.sleep(0.5)
    for argv in argvs:
        assert f"key_file:='{path}'" in argv, argv      # the path, not the key
    assert key_hex not in keyed_run.log()


def test_a_forged_max_version_policy_changes_nothing(keyed_run, stranger):
    from rpe_graph import graph
    from rpe_interfaces.msg import PolicyParameters, SimStats

    stranger.watch(SimStats, graph.SIM_STATS, graph.STATS_QOS)
    stranger.watch(PolicyParameters, graph.POLICY, graph.LATCHED_QOS)
    stranger.spin_until(lambda: graph.POLICY in stranger.latest and graph.SIM_STATS in
                        stranger.latest and stranger.latest[graph.SIM_STATS].policy_version
                        >= 1, 240, 'the learner\'s first policy at the sim')
    real = stranger.latest[graph.POLICY]
    before = stranger.latest[graph.SIM_STATS]
    pub = stranger.node.create_publisher(PolicyParameters, graph.POLICY, graph.LATCHED_QOS)
    # the stranger's own subscription counts too: wait for the sim's
    stranger.spin_until(lambda: pub.get_subscription_count() >= 2, 30, 'the sim')
    forged = PolicyParameters()
    for field in PolicyParameters.get_fields_and_field_types():
        setattr(forged, field, getattr(real, field))    # the run's own policy, copied
    forged.version = 2**62

    def refused(n, why):
        # published until refused n times more: a latched history holds one message, so a
        # copy sent before the sim's side of the match completes may never reach it
        target = before.unauthenticated_messages + n
        for _ in range(20):
            pub.publish(forged)
            try:
                stranger.spin_until(lambda: stranger.latest[graph.SIM_STATS]
                                    .unauthenticated_messages >= target, 3, 'the refusal')
            except AssertionError:
                continue
            assert why in stranger.latest[graph.SIM_STATS].last_rejection
            return
        raise AssertionError(f'no refusal: {stranger.latest[graph.SIM_STATS]}')

    refused(1, 'MAC mismatch')                  # the run's MAC, but a changed version
    forged.mac = array.array('B')
    refused(2, 'unsigned message')
    # the learner's next policies are still taken: the version moves on, far below 2**62
    stranger.spin_until(lambda: stranger.latest[graph.SIM_STATS].policy_version >
                        real.version, 120, 'a newer real policy at the sim')
    after = stranger.latest[graph.SIM_STATS]
    assert after.policy_version < 2**40, after
    # every policy the sim refused was a forged one
    assert after.rejected_policies - before.rejected_policies == \
        after.unauthenticated_messages - before.unauthenticated_messages, after
    pub.destroy()


def test_forged_transitions_under_a_real_sim_id_are_not_stored(keyed_run, stranger):
    from rclpy.serialization import deserialize_message, serialize_message
    from rpe_core.transport import wire
    from rpe_graph import graph
    from rpe_interfaces.msg import FlowControl, ReplayStats, Transitions

    stranger.watch(Transitions, graph.TRANSITIONS, graph.TRANSITIONS_QOS, raw=True)
    stranger.watch(FlowControl, graph.FLOW, graph.LATCHED_QOS)
    stranger.watch(ReplayStats, graph.REPLAY_STATS, graph.STATS_QOS)
    stranger.spin_until(lambda: {graph.TRANSITIONS, graph.FLOW, graph.REPLAY_STATS} <=
                        set(stranger.latest), 120, 'the sim and the replay')
    real = deserialize_message(stranger.latest[graph.TRANSITIONS], Transitions)
    before = stranger.latest[graph.REPLAY_STATS]
    pub = stranger.node.create_publisher(Transitions, graph.TRANSITIONS, graph.TRANSITIONS_QOS)
    # the stranger's own subscription counts too: wait for the replay's
    stranger.spin_until(lambda: pub.get_subscription_count() >= 2, 30, 'the replay')
    flow = stranger.latest[graph.FLOW]
    receipt = int(flow.sim_inserts[list(flow.sim_ids).index(real.sim_id)])
    forged = []
    for i in range(10):       # the steps the replay expects next, under the real sim's id
        msg = deserialize_message(stranger.latest[graph.TRANSITIONS], Transitions)
        msg.seq, msg.declared_lost = receipt + i, 0
        msg.reward = array.array('f', [FORGED_REWARD] * int(msg.count))
        msg.checksum = 0
        forged.append(wire.seal_transitions(serialize_message(msg)))   # a valid CRC
    target = before.unauthenticated_messages + len(forged)
    for _ in range(5):
        for raw in forged:
            pub.publish(raw)
        try:
            stranger.spin_until(lambda: stranger.latest[graph.REPLAY_STATS]
                                .unauthenticated_messages >= target, 10, 'the refusals')
            break
        except AssertionError:
            continue
    assert stranger.latest[graph.REPLAY_STATS].unauthenticated_messages >= target, \
        stranger.latest[graph.REPLAY_STATS]
    stranger.spin_for(2.0)
    after = stranger.latest[graph.REPLAY_STATS]
    assert after.inserts > before.inserts                   # the real sim goes on
    assert after.duplicate_transitions == before.duplicate_transitions, after
    assert after.out_of_order_messages == before.out_of_order_messages, after
    assert after.lost_transitions == 0, after
    assert 'unauthenticated' in after.last_rejection or after.rejected_transitions > \
        before.rejected_transitions, after
    pub.destroy()


def test_a_stranger_draining_the_limiter_gets_nothing_and_changes_nothing(keyed_run,
                                                                          stranger):
    from rpe_graph import graph
    from rpe_interfaces.msg import ReplayStats
    from rpe_interfaces.srv import SampleBatch

    stranger.watch(ReplayStats, graph.REPLAY_STATS, graph.STATS_QOS)
    client = stranger.node.create_client(SampleBatch, graph.SAMPLE_BATCH)
    stranger.spin_until(lambda: client.service_is_ready() and graph.REPLAY_STATS in
                        stranger.latest and stranger.latest[graph.REPLAY_STATS].inserts >= 300,
                        120, 'the replay past its warm-up')
    before = stranger.latest[graph.REPLAY_STATS]
    answers = []
    for _ in range(20):
        req = SampleBatch.Request()
        req.batch_size = req.actor_batch_size = 64
        answers.append(stranger.call(client, req))
    assert {a.status for a in answers} == {SampleBatch.Response.UNAUTHENTICATED}, \
        {(a.status, a.message) for a in answers}
    assert all(a.count == 0 and len(a.obs) == 0 and len(a.indices) == 0 for a in answers)
    stranger.spin_until(lambda: stranger.latest[graph.REPLAY_STATS].unauthenticated_messages
                        >= before.unauthenticated_messages + 20, 30, 'the count')
    after = stranger.latest[graph.REPLAY_STATS]
    assert after.rejected_requests >= before.rejected_requests + 20
    client.destroy()


def test_a_live_parameter_change_is_refused_without_the_flag(keyed_run, stranger):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    name = f'{keyed_run.ns}/sim'
    setter = stranger.node.create_client(SetParameters, f'{name}/set_parameters')
    getter = stranger.node.create_client(GetParameters, f'{name}/get_parameters')
    stranger.spin_until(lambda: setter.service_is_ready() and getter.service_is_ready(), 60,
                        'the sim\'s parameter services')
    req = SetParameters.Request()
    req.parameters = [Parameter(name='exploration_noise', value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=5.0))]
    result = stranger.call(setter, req).results[0]
    assert not result.successful and 'refused' in result.reason, result
    value = stranger.call(getter, GetParameters.Request(names=['exploration_noise']))
    assert value.values[0].double_value == pytest.approx(0.1)


def test_with_allow_param_changes_a_live_change_is_taken(tmp_path, spawn, listener):
    """The flag's other side, on a hand-started sim (no run, no key)."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    spawn(['ros2', 'run', 'rpe_sim_node', 'sim', '--ros-args', '-r', '__node:=open_sim',
           '-p', 'env:=Pendulum-v1', '-p', 'allow_param_changes:=true'], name='sim')
    setter = listener.node.create_client(SetParameters, '/open_sim/set_parameters')
    listener.spin_until(setter.service_is_ready, 60, 'the sim')
    req = SetParameters.Request()
    req.parameters = [Parameter(name='exploration_noise', value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=0.3))]
    future = setter.call_async(req)
    listener.spin_until(future.done, 30, 'the answer')
    assert future.result().results[0].successful, future.result()


def test_forged_replay_statistics_do_not_make_the_learner_drop_requests(keyed_run,
                                                                        stranger):
    """replay/stats is unsigned: a new epoch on it is only a hint, which the learner
    checks against the replay's signed flow before it drops its requests in flight."""
    from rpe_graph import graph
    from rpe_interfaces.msg import ReplayStats, TrainingStats

    stranger.watch(TrainingStats, graph.LEARNER_STATS, graph.STATS_QOS)
    stranger.watch(ReplayStats, graph.REPLAY_STATS, graph.STATS_QOS)
    stranger.spin_until(lambda: graph.REPLAY_STATS in stranger.latest and
                        stranger.latest.get(graph.LEARNER_STATS) is not None and
                        stranger.latest[graph.LEARNER_STATS].updates > 0, 240,
                        'the learner updating')
    real = stranger.latest[graph.REPLAY_STATS]
    before = stranger.latest[graph.LEARNER_STATS].updates
    learner_log = keyed_run.out / 'logs' / 'learner.log'
    said = learner_log.read_text().count('the replay restarted')
    pub = stranger.node.create_publisher(ReplayStats, graph.REPLAY_STATS, graph.STATS_QOS)
    stranger.spin_until(lambda: pub.get_subscription_count() >= 3, 30, 'the learner')
    for i in range(12):                  # each a "new process", over 6 s: several checks
        forged = ReplayStats()
        for field in ReplayStats.get_fields_and_field_types():
            setattr(forged, field, getattr(real, field))
        forged.epoch = real.epoch + 1 + i
        pub.publish(forged)
        stranger.spin_for(0.5)
    stranger.spin_until(lambda: stranger.latest[graph.LEARNER_STATS].updates > before + 20,
                        60, 'more updates')
    log = learner_log.read_text()
    assert log.count('the replay restarted') == said, log[-3000:]
    # the hint was checked on the replay's signed flow, live
    assert f'its signed flow says {real.epoch}: no restart' in log, log[-3000:]
    pub.destroy()


def test_zz_nothing_forged_was_stored_and_the_counts_reach_the_summary(keyed_run):
    """Last: stop the run, read back the replay's buffer and the summary."""
    import json

    rc = keyed_run.stop()
    log = keyed_run.log()
    assert rc == 130, log[-3000:]     # stopped by SIGINT, as Ctrl-C: saved, then 130
    with np.load(keyed_run.out / 'checkpoints' / 'replay.npz', allow_pickle=False) as f:
        rewards = f['storage/reward']
    assert rewards.size >= 300
    assert not np.any(np.isclose(rewards, FORGED_REWARD)), 'a forged step was stored'
    summary = json.loads((keyed_run.out / 'summary.json').read_text())
    counts = summary['unauthenticated_messages']
    sims = sum(v for k, v in counts.items() if k not in ('replay', 'learner'))
    assert counts['replay'] >= 30 and sims >= 2, counts   # 10 steps + 20 requests; 2 policies
    # (duplicates received can come from the sim's own resends after a stall under load;
    # the forged steps' window is checked for them above)
    assert summary['lost_transitions'] == 0 and sum(summary['sim_lost'].values()) == 0
