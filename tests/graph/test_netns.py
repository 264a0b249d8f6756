"""Sims on other hosts, for real: each sim in its own network namespace, the replay in
another, joined only by veth pairs; Fast DDS over UDPv4 on those veths (no shared memory).

One sim's link is cut for 30 s and restored. Meanwhile the replay keeps taking the other
sim's steps; the cut sim's steps stop arriving (so the data really crosses the veth); it
then resumes, and the replay's saved buffer holds each sim's steps [0, N) exactly once.
No packet of it leaves through the machine's own interfaces.
"""
from __future__ import annotations

import json
import math
import subprocess
import time

import numpy as np
import pytest

import netns_util

pytestmark = [pytest.mark.graph, pytest.mark.slow]

RUN_NS, RUN_ID = '/rpe/netns_test', 'netns0test'
CUT_S = 30.0
CAPACITY = 20_000
STEPS = {0: 3000, 1: 12000}   # sim 0 is cut; sim 1 keeps running through the cut


@pytest.fixture
def topology(request):
    why = netns_util.available()
    if why:
        pytest.skip(f'sims in network namespaces: {why}')
    topo = netns_util.Topology(2)
    request.addfinalizer(topo.close)   # torn down even if the test (or close below) fails
    try:
        yield topo
    finally:
        topo.close()


def _params(d):
    return [a for k, v in d.items() for a in ('-p', f'{k}:={v}')]


class Watch:
    """The JSON lines of ``netns_util.py watch``, run inside the replay's namespace."""

    def __init__(self, proc):
        self.proc = proc

    def lines(self):
        out = []
        for line in self.proc.log().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                continue
        return out

    def receipts(self) -> dict[str, int]:
        last = {}
        for line in self.lines():
            if 'receipts' in line:
                last = line['receipts']
        return last

    def until(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            receipts = self.receipts()
            if predicate(receipts):
                return receipts
            time.sleep(0.25)
        raise AssertionError(f'timed out after {timeout:.0f} s waiting for {what}; replay '
                             f'receipts {self.receipts()}; watcher tail: '
                             f'{self.proc.log()[-1500:]}')


def _veth_tx(ns: str, dev: str) -> int:
    out = subprocess.run(['ip', '-n', ns, '-j', '-s', 'link', 'show', 'dev', dev],
                         capture_output=True, text=True, check=True).stdout
    return int(json.loads(out)[0]['stats64']['tx']['packets'])


def test_sims_in_network_namespaces_survive_a_link_cut(topology, spawn, tmp_path):
    topo = topology
    sims = [f'{RUN_NS}/sim_{i}' for i in range(2)]

    def start(ns, cmd, name):
        return spawn(topo.prefix(ns) + ['scripts/with-env'] + cmd, env=topo.dds_env(ns),
                     name=name)

    # Background traffic on the machine's own interfaces, over a window before the test.
    base_window = 5.0
    b0 = netns_util.root_counters()
    time.sleep(base_window)
    background = netns_util.counter_delta(b0, netns_util.root_counters())
    t_start, c0 = time.monotonic(), netns_util.root_counters()

    snapshot = tmp_path / 'replay.npz'
    replay = start(topo.replay, ['ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args',
                                 '-r', f'__ns:={RUN_NS}'] + _params({
                                     'env': 'Hopper-v5', 'run_id': RUN_ID, 'buffer_size': CAPACITY,
                                     'start_steps': 64, 'updates_per_step': 0.0,
                                     'stats_period': 0.25, 'buffer_file': str(snapshot),
                                     'snapshot_period': 0.0}), 'replay')
    watch = Watch(start(topo.replay, ['python', 'tests/netns_util.py', 'watch', RUN_NS],
                        'watch'))
    sim_procs = [start(ns, ['ros2', 'run', 'rpe_sim_node', 'sim', '--ros-args',
                            '-r', f'__ns:={RUN_NS}', '-r', f'__node:=sim_{i}'] + _params({
                                'env': 'Hopper-v5', 'seed': i, 'run_id': RUN_ID,
                                'steps': STEPS[i], 'start_steps': STEPS[i],
                                'eval_every': 0, 'stats_period': 0.5}), f'sim_{i}')
                 for i, ns in enumerate(topo.sims)]

    def logs():
        return '\n'.join(f'--- {p.log_path.name}\n{p.log()[-1500:]}'
                         for p in [replay, *sim_procs])

    try:
        # Both sims reach the replay across their veths.
        watch.until(lambda r: r.get(sims[0], 0) >= 500 and r.get(sims[1], 0) >= 500, 60,
                    'both sims to deliver 500 steps')
        # Fast DDS runs with no shared-memory transport (FASTDDS_BUILTIN_TRANSPORTS).
        for proc in [replay, *sim_procs]:
            assert netns_util.shm_segments(proc.popen.pid) == set(), proc.log_path.name

        topo.set_link(0, up=False)
        cut_at = time.monotonic()
        time.sleep(2.0)   # what was on the wire when the link went down has landed
        at_cut = watch.receipts()
        assert at_cut[sims[1]] < STEPS[1], 'sim 1 finished before the cut: raise STEPS[1]'
        time.sleep(CUT_S - (time.monotonic() - cut_at))
        before_restore = watch.receipts()
        topo.set_link(0, up=True)

        # The cut sim's steps did not arrive: no shared memory or other path around the
        # veth. The other sim kept feeding the replay meanwhile.
        assert before_restore[sims[0]] == at_cut[sims[0]], (at_cut, before_restore, logs())
        assert before_restore[sims[1]] > at_cut[sims[1]] + 500, (at_cut, before_restore)

        # The cut sim resumes (rediscovery, then a resend of what the replay lacks) and
        # both finish.
        final = watch.until(lambda r: r.get(sims[0], 0) >= STEPS[0] and
                            r.get(sims[1], 0) >= STEPS[1], 90, 'both sims to finish')
        assert final == {sims[0]: STEPS[0], sims[1]: STEPS[1]}, final
        resent = [line['sim'] for line in watch.lines() if 'sim' in line and
                  line['sim']['id'] == sims[0]][-1]
        veth_packets = [_veth_tx(ns, topo.sim_dev[i]) for i, ns in enumerate(topo.sims)]
    except AssertionError as exc:
        raise AssertionError(f'{exc}\n{logs()}') from None
    finally:
        for proc in sim_procs:
            proc.stop()
        replay_code = replay.stop()
        elapsed = time.monotonic() - t_start
        traffic = netns_util.counter_delta(c0, netns_util.root_counters())

    assert replay_code == 0, replay.log()[-2000:]
    assert resent['lost'] == 0, resent
    # The cut lasted past DDS's lease: what was on the wire is gone, so the sim itself
    # resent from the replay's receipt (a stalled receipt under heartbeats, or a
    # rediscovered consumer).
    assert resent['resent'] > 0, resent
    # Each sim's messages really went through its veth (one or more packets per message).
    assert all(n >= STEPS[i] for i, n in enumerate(veth_packets)), veth_packets

    # The replay's saved snapshot: each sim's steps [0, N) stored exactly once.
    from rpe_core.replay.server import ReplayServer

    server = ReplayServer(CAPACITY, 'rpe')
    server.restore(str(snapshot))
    assert {s: g.next_seq for s, g in server.ledgers.items()} == dict(zip(sims, STEPS.values()))
    assert server.stored == sum(STEPS.values()) == server.buffer.size
    storage = server.buffer.storage
    rows = np.concatenate([storage.obs[:storage.size], storage.action[:storage.size]], axis=1)
    assert len(np.unique(rows, axis=0)) == sum(STEPS.values()), 'a transition stored twice'

    # Nothing left through the machine's own interfaces: no multicast received, and no
    # more packets sent than the background rate accounts for (the test's DDS traffic is
    # tens of thousands of packets; see veth_packets).
    scale = elapsed / base_window
    for dev, delta in traffic.items():
        assert delta['multicast'] <= background[dev]['multicast'] * scale + 2, (dev, delta)
        allowed = math.ceil(background[dev]['tx_packets'] * scale * 2) + 10
        assert delta['tx_packets'] <= allowed, (dev, delta, background[dev], elapsed)
