"""Sims "on other hosts" on one machine: Linux network namespaces joined by veth pairs.

``Topology(n_sims)`` makes one namespace for the replay and one per sim, each sim's joined
to the replay's by its own veth pair (``10.213.<i>.1/30`` on the replay side,
``10.213.<i>.2/30`` on the sim side). Both ends of every veth sit in namespaces made here,
so nothing of it touches the machine's own interfaces; ``close()`` (idempotent) deletes
the namespaces, which deletes their veths.

``dds_env(name)`` is the environment a process in namespace ``name`` needs so that Fast
DDS really uses the veths: UDPv4 only (no shared memory, which would connect processes on
one machine whatever their network namespace), discovery on the subnet with the peers'
addresses as static peers. (``FASTDDS_BUILTIN_TRANSPORTS`` is honoured with the SUBNET
range; with LOCALHOST, rmw_fastrtps sets its own transports, shared memory included.)

``python tests/netns_util.py watch NAMESPACE`` (run inside a namespace) prints the
replay's and the sims' statistics and the replay's per-sim receipts as JSON lines, for tests and benchmarks to follow a
graph they cannot join from the root namespace.
"""
from __future__ import annotations

import os
import pathlib
import shutil
import subprocess

SUBNET = '10.213'


def available() -> str:
    """'' when network namespaces can be made here, else why not."""
    if os.geteuid() != 0:
        return 'network namespaces need root'
    if shutil.which('ip') is None:
        return "no 'ip' command (iproute2)"
    probe = f'rpeprobe{os.getpid()}'
    made = subprocess.run(['ip', 'netns', 'add', probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f'ip netns add failed: {made.stderr.strip()}'
    subprocess.run(['ip', 'netns', 'del', probe], capture_output=True)
    return ''


def _ip(*args: str) -> None:
    done = subprocess.run(['ip', *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f'ip {" ".join(args)}: {done.stderr.strip()}')


class Topology:
    """A replay namespace and ``n_sims`` sim namespaces, each linked to the replay's."""

    def __init__(self, n_sims: int, tag: str | None = None):
        tag = tag or str(os.getpid())
        self.replay = f'rpe{tag}r'
        self.sims = [f'rpe{tag}s{i}' for i in range(n_sims)]
        # Interface names: at most 15 characters.
        self.replay_dev = [f'v{tag}r{i}' for i in range(n_sims)]
        self.sim_dev = [f'v{tag}s{i}' for i in range(n_sims)]
        self.made: list[str] = []
        try:
            for ns in [self.replay, *self.sims]:
                _ip('netns', 'add', ns)
                self.made.append(ns)
                _ip('-n', ns, 'link', 'set', 'lo', 'up')
            for i, ns in enumerate(self.sims):
                _ip('link', 'add', self.replay_dev[i], 'netns', self.replay, 'type', 'veth',
                    'peer', 'name', self.sim_dev[i], 'netns', ns)
                _ip('-n', self.replay, 'addr', 'add', f'{self.replay_addr(i)}/30',
                    'dev', self.replay_dev[i])
                _ip('-n', ns, 'addr', 'add', f'{self.sim_addr(i)}/30', 'dev', self.sim_dev[i])
                _ip('-n', self.replay, 'link', 'set', self.replay_dev[i], 'up')
                _ip('-n', ns, 'link', 'set', self.sim_dev[i], 'up')
        except Exception:
            self.close()
            raise

    @staticmethod
    def replay_addr(i: int) -> str:
        return f'{SUBNET}.{i + 1}.1'

    @staticmethod
    def sim_addr(i: int) -> str:
        return f'{SUBNET}.{i + 1}.2'

    def peers(self, ns: str) -> list[str]:
        if ns == self.replay:
            return [self.sim_addr(i) for i in range(len(self.sims))]
        return [self.replay_addr(self.sims.index(ns))]

    def dds_env(self, ns: str) -> dict:
        return {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4',
                'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                'ROS_STATIC_PEERS': ';'.join(self.peers(ns))}

    @staticmethod
    def prefix(ns: str) -> list[str]:
        return ['ip', 'netns', 'exec', ns]

    def set_link(self, sim: int, up: bool) -> None:
        """Cut (or restore) sim ``sim``'s only link, from inside its namespace."""
        _ip('-n', self.sims[sim], 'link', 'set', self.sim_dev[sim], 'up' if up else 'down')

    def close(self) -> None:
        for ns in reversed(self.made):
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)
        self.made.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def shm_segments(pgid: int) -> set[str]:
    """Fast DDS shared-memory files mapped by the processes of process group ``pgid``."""
    found = set()
    for proc in pathlib.Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if int((proc / 'stat').read_text().rsplit(')', 1)[1].split()[2]) != pgid:
                continue
            maps = (proc / 'maps').read_text()
        except (OSError, IndexError, ValueError):
            continue   # gone meanwhile
        found.update(line.split()[-1] for line in maps.splitlines()
                     if '/dev/shm/fastrtps' in line)
    return found


def root_counters() -> dict[str, dict[str, int]]:
    """The root namespace's interface counters (lo excluded): packets sent, received and
    multicast received, per interface."""
    out = {}
    for dev in sorted(pathlib.Path('/sys/class/net').iterdir()):
        if dev.name == 'lo':
            continue
        stats = dev / 'statistics'
        out[dev.name] = {k: int((stats / k).read_text())
                         for k in ('tx_packets', 'rx_packets', 'multicast')}
    return out


def counter_delta(before: dict, after: dict) -> dict[str, dict[str, int]]:
    return {dev: {k: after[dev][k] - before[dev][k] for k in after[dev]}
            for dev in after if dev in before}


def watch(namespace: str) -> None:
    """Print replay/stats and sim/stats of a ROS namespace as JSON lines until killed."""
    import json
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rpe_graph import graph
    from diagnostic_msgs.msg import DiagnosticArray
    from rpe_interfaces.msg import ReplayStats, SimStats

    rclpy.init()
    node = rclpy.create_node('netns_watch', namespace=namespace)

    def replay(msg):
        print(json.dumps({'replay': {'inserts': int(msg.inserts), 'size': int(msg.size),
                                     'lost': int(msg.lost_transitions),
                                     'duplicates': int(msg.duplicate_transitions),
                                     'out_of_order': int(msg.out_of_order_messages)}}),
              flush=True)

    def sim(msg):
        print(json.dumps({'sim': {'id': msg.sim_id, 'env_steps': int(msg.env_steps),
                                  'resent': int(msg.resent), 'lost': int(msg.lost),
                                  'waiting_for': msg.waiting_for}}), flush=True)

    def diagnostics(msg):
        for status in msg.status:
            receipts = {kv.key[len('receipts['):-1]: int(kv.value) for kv in status.values
                        if kv.key.startswith('receipts[')}
            if status.name.endswith('replay buffer'):
                print(json.dumps({'receipts': receipts}), flush=True)

    node.create_subscription(ReplayStats, graph.REPLAY_STATS, replay, graph.STATS_QOS)
    node.create_subscription(DiagnosticArray, graph.DIAGNOSTICS, diagnostics, graph.STATS_QOS)
    node.create_subscription(SimStats, graph.SIM_STATS, sim, graph.STATS_QOS)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
        sys.stdout.flush()


if __name__ == '__main__':
    import sys

    if len(sys.argv) != 3 or sys.argv[1] != 'watch':
        raise SystemExit('usage: netns_util.py watch ROS_NAMESPACE')
    watch(sys.argv[2])
