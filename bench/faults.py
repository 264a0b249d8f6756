"""The fault campaign: what the ROS 2 stack survives, fault by fault, measured.

Each fault runs a short training (``ros2 run rpe_learner_node train``, TD3 + RPE-PER on
Hopper-v5, small nets) in its own ``--out`` under a temp dir and on its own
ROS_DOMAIN_ID, injects the fault once training is under way, and reports:

- sent: the sims' steps (their last ``sim/stats``); stored: the replay's final snapshot
  (``checkpoints/replay.npz``: buffer inserts plus staged); bag: transitions read back
  from every bag part (OUT/bag, OUT/bag-1, ...) by ``rpe_core.bags.load_transitions``;
- lost = sent - stored (must be 0) and bag_lost = sent - bag; dup: rows of the saved
  buffer stored twice (same obs and action);
- upd_lost: updates the learner did and then lost (its counter dropped: a restarted
  learner continues from its last checkpoint, so at most one checkpoint interval);
  served_minus_updates (JSON only): batches the replay served minus the learner's final
  updates (negative after a replay restart: its counter continues from its snapshot);
- recover_s: from the end of the fault until inserts and updates move again;
- finished: train exited 0 and wrote summary.json; restarts: children restarted.

Faults: SIGSTOP/SIGCONT of the replay, learner, recorder and a sim for 1, 5 and 30 s;
kill -9 of each (train restarts it); a 30 s link cut of one of two sims in network
namespaces (root only; no train: replay, learner and sims as nodes, see
tests/netns_util.py); 10,000 fuzzed raw payloads on each subscribed topic plus 10,000
random SampleBatch requests; two concurrent runs on one domain; 8 sims into one replay;
a truncated newest replay snapshot or agent checkpoint before ``--resume`` (it must be
refused by name, set aside, and the previous one used); a second sim with the run's own
sim name (it must be refused at start and ``train`` must stop non-zero naming it).

A row fails (``failed``: the reasons) when its fault was not injected, when a loss or
duplicate count is non-zero (a negative one is an accounting error of its own: it would
cancel a real loss in a sum), or when a run that should finish did not. The bench exits
1 when any row failed.

    scripts/with-env python bench/faults.py --quick          # a subset (~10 min)
    scripts/with-env python bench/faults.py --fault kill-replay --fault fuzz
    scripts/with-env python bench/faults.py                  # everything

The LAST line is one JSON object: per fault its row, plus totals (lost, duplicates, runs
not finished, rows failed).
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'tests'))

from conftest import acquire_domain  # noqa: E402  (the lock-based domain picker)

OBS, ACT = 11, 3   # Hopper-v5
SMALL = ['--set', 'agent.hidden=[64,64]', '--set', 'agent.batch_size=64']
NODES = ('replay', 'learner', 'recorder', 'sim')
STALLS = (1, 5, 30)
FAULTS = ([f'stall-{n}-{s}s' for n in NODES for s in STALLS] + [f'kill-{n}' for n in NODES]
          + ['linkcut', 'fuzz', 'two-runs', 'sims8', 'corrupt-snapshot', 'corrupt-checkpoint',
             'second-sim', 'disk-full', 'nan-learner', 'forged-sim', 'forged-policy',
             'kill-sim-then-replay', 'hang-replay', 'hang-sim'])
QUICK = ['stall-replay-5s', 'stall-sim-5s', 'kill-replay', 'kill-learner', 'fuzz',
         'two-runs']


# --------------------------------------------------------------------------- monitor
class Monitor:
    """An rclpy node on a run's domain, following its stats (and keeping one raw message
    per topic, the fuzzer's seeds)."""

    def __init__(self, domain: int, namespace: str):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rpe_graph import graph
        from rpe_interfaces.msg import ReplayStats, SimStats, TrainingStats

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('fault_monitor', namespace=namespace,
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.replay = self.learner = None
        self.sims: dict[str, int] = {}
        self.sim_last: dict[str, object] = {}   # the latest SimStats per sim
        self.samples: list[tuple[float, int, int]] = []   # (t, inserts, updates)
        self.node.create_subscription(ReplayStats, graph.REPLAY_STATS, self._replay,
                                      graph.STATS_QOS)
        self.node.create_subscription(TrainingStats, graph.LEARNER_STATS, self._learner,
                                      graph.STATS_QOS)
        self.node.create_subscription(SimStats, graph.SIM_STATS, self._sim, graph.STATS_QOS)

    def _replay(self, msg):
        self.replay = msg
        self._sample()

    def _learner(self, msg):
        self.learner = msg
        self._sample()

    def _sim(self, msg):
        self.sims[msg.sim_id] = max(self.sims.get(msg.sim_id, 0), int(msg.env_steps))
        self.sim_last[msg.sim_id] = msg

    @property
    def inserts(self) -> int:
        return int(self.replay.inserts) if self.replay else 0

    @property
    def updates(self) -> int:
        return int(self.learner.updates) if self.learner else 0

    def _sample(self):
        self.samples.append((time.monotonic(), self.inserts, self.updates))

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def until(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return False

    def recovery(self, since: float) -> float | None:
        """Seconds from ``since`` until inserts and updates both moved past their values
        at ``since`` (updates: moved at all, a restarted learner may count from lower)."""
        before = [s for s in self.samples if s[0] <= since]
        if not before:
            return None
        _, ins0, upd0 = before[-1]
        moved_ins = moved_upd = None
        last_upd = upd0
        for t, ins, upd in self.samples:
            if t <= since:
                continue
            if moved_ins is None and ins > ins0:
                moved_ins = t
            if moved_upd is None and upd != last_upd and upd > 0 and (upd > upd0 or
                                                                       last_upd != upd0):
                moved_upd = t
            last_upd = upd
        if moved_ins is None or moved_upd is None:
            return None
        return max(moved_ins, moved_upd) - since

    def updates_redone(self) -> int:
        """Updates done and then undone: the drops of the learner's counter (a restarted
        learner continues from its last checkpoint)."""
        ups = [u for _, _, u in self.samples]
        return sum(max(0, a - b) for a, b in zip(ups, ups[1:]) if b > 0)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


# --------------------------------------------------------------------------- one run
class TrainRun:
    def __init__(self, root: Path, name: str, domain: int, steps: int, extra=(),
                 resume: bool = False):
        self.name, self.domain, self.steps = name, domain, steps
        self.out = root / name
        self.namespace = '/rpe/' + name.replace('-', '_')
        self.log_path = root / f'{name}.{"resume" if resume else "train"}.log'
        train = ['nice', '-n', '10', str(REPO / 'scripts' / 'with-env'), 'ros2', 'run',
                 'rpe_learner_node', 'train']
        if resume:   # the run's own config, to ``steps``
            cmd = [*train, '--resume', str(self.out), '--steps', str(steps), '--no-progress',
                   *extra]
        else:
            cmd = [*train, '--algo', 'td3', '--buffer', 'rpe', '--env',
                   'Hopper-v5', '--steps', str(steps), '--start-steps', '1000', '--eval-every',
                   str(steps), '--eval-episodes', '1', '--seed', '1', '--out', str(self.out),
                   '--namespace', self.namespace, '--no-progress', '--checkpoint-every', '500',
                   '--snapshot-period', '5', '--stall-timeout', '30', '--stall-exit', '90',
                   *SMALL, *extra]
        env = {**os.environ, 'ROS_DOMAIN_ID': str(domain),
               'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
        self.t0 = time.monotonic()
        with open(self.log_path, 'wb') as log:
            self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                         cwd=REPO, start_new_session=True)
        self.run_id = None

    def child(self, node: str) -> int | None:
        """The pid of this run's child ``node`` (its own process group)."""
        if self.run_id is None:
            try:
                meta = yaml.safe_load((self.out / 'config.yaml').read_text())['meta']
                self.run_id = meta['run_id']
            except (OSError, KeyError, TypeError):
                return None
        want = {f'__node:={node}', f"run_id:='{self.run_id}'"}
        for proc in Path('/proc').iterdir():
            if not proc.name.isdigit():
                continue
            try:
                args = set((proc / 'cmdline').read_bytes().split(b'\0'))
            except OSError:
                continue
            if all(w.encode() in args for w in want):
                return int(proc.name)
        return None

    def signal(self, node: str, sig) -> bool:
        pid = self.child(node)
        if pid is None:
            return False
        try:
            os.killpg(pid, sig)
        except ProcessLookupError:
            return False
        return True

    def wait(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                return self.proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
                return None

    def log_tail(self, n: int = 1500) -> str:
        return self.log_path.read_text(errors='replace')[-n:]


def stored_rows(snapshot: Path) -> dict:
    """Counts from a replay snapshot: stored (+ staged), duplicates, ledgers, batches."""
    with np.load(snapshot, allow_pickle=False) as f:
        state = {k: f[k] for k in f.files}
    size = int(state['storage/size'])
    rows = np.concatenate([state['storage/obs'][:size], state['storage/action'][:size]], 1)
    staged = len(state['staged/reward']) if 'staged/reward' in state else 0
    ledgers = dict(zip(state['ledger_ids'].tolist(), map(int, state['ledger_next'].tolist()))) \
        if 'ledger_ids' in state else {}
    return {'stored': int(state['storage/inserts']) + staged, 'size': size,
            'dup': size - len(np.unique(rows, axis=0)), 'ledgers': ledgers,
            'batches': int(state['batches_served'])}


def bag_rows(out: Path) -> dict | None:
    """Every transition in every bag part (OUT/bag, OUT/bag-1, ...): their count, the
    rows recorded twice (same obs and action, across parts too: a recorder restart must
    not record a resend again), and the rewards (the forged-row marker)."""
    from rpe_core.bags import load_transitions

    parts = sorted(p for p in out.glob('bag*') if p.is_dir())
    if not parts:
        return None
    rows, rewards = [], []
    for part in parts:
        try:
            arrays, _, _ = load_transitions(part, obs_dim=OBS, act_dim=ACT,
                                            with_priorities=False)
        except Exception as exc:   # an unreadable part is a finding, not a crash
            print(f'faults: bag part {part} unreadable: {exc}', file=sys.stderr)
            continue
        rows.append(np.concatenate([arrays.obs, arrays.action], 1))
        rewards.append(arrays.reward)
    if not rows:
        return {'count': 0, 'dup': 0, 'reward': np.zeros(0, np.float32)}
    table = np.concatenate(rows)
    return {'count': len(table), 'dup': len(table) - len(np.unique(table, axis=0)),
            'reward': np.concatenate(rewards)}


def result(run: TrainRun, monitor: Monitor, code, recover_s, fault: str, **extra) -> dict:
    row = {'fault': fault, 'sent': sum(monitor.sims.values()) or None, 'stored': None,
           'bag': None, 'lost': None, 'bag_lost': None, 'dup': None, 'upd_lost': None,
           'recover_s': None if recover_s is None else round(recover_s, 1),
           'finished': False, 'restarts': {}, 'exit': code,
           'wall_s': round(time.monotonic() - run.t0, 1)}
    snapshot = run.out / 'checkpoints' / 'replay.npz'
    summary_path = run.out / 'summary.json'
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    if snapshot.exists():
        rows = stored_rows(snapshot)
        row.update(stored=rows['stored'], dup=rows['dup'])
        if row['sent'] is None:   # no sim statistics heard: the replay's receipts
            row['sent'] = sum(rows['ledgers'].values())
        row['ledger_total'] = sum(rows['ledgers'].values())   # != sent: a ledger was moved
        row['lost'] = row['sent'] - rows['stored'] + int(summary.get('lost_transitions') or 0)
        if summary.get('updates') is not None:
            row['served_minus_updates'] = rows['batches'] - int(summary['updates'])
    row['upd_lost'] = monitor.updates_redone()
    bag = bag_rows(run.out)
    if bag is not None:
        row['bag'], row['bag_dup'] = bag['count'], bag['dup']
        if row['sent'] is not None:
            row['bag_lost'] = row['sent'] - row['bag']
    row['finished'] = code == 0 and bool(summary) and not summary.get('interrupted', True)
    row['restarts'] = summary.get('restarts', {})
    row.update(extra)
    judge(row)
    if row['failed']:
        row['log_tail'] = run.log_tail()
    return row


def log_tail_if_failed(run: TrainRun, row: dict) -> dict:
    """The run's log tail on a failed row only (a row judged again after ``result``)."""
    if row['failed']:
        row['log_tail'] = run.log_tail()
    else:
        row.pop('log_tail', None)
    return row


def judge(row: dict, expect_finished: bool = True) -> dict:
    """``row['failed']``: why the row fails ([] = it passes). A fault that was not
    injected fails; so does a loss or duplicate count, and a negative one is an error of
    its own (it would cancel a real loss in a sum); a run expected to finish must have."""
    failed = []
    if row.get('not_injected'):
        failed.append(f'not injected: {row["not_injected"]}')
    for key in ('lost', 'bag_lost', 'dup', 'bag_dup'):
        value = row.get(key)
        if value is not None and value < 0:
            failed.append(f'{key} = {value} < 0: the counts disagree (an accounting error)')
        elif value:
            failed.append(f'{key} = {value}')
    if expect_finished and not row.get('finished'):
        failed.append(f'did not finish (exit {row.get("exit")})')
    row['failed'] = failed
    return row


def training(monitor: Monitor, updates: int = 300, timeout: float = 300) -> bool:
    return monitor.until(lambda: monitor.updates >= updates, timeout)


# --------------------------------------------------------------------------- faults
def train_fault(root: Path, fault: str, steps: int, inject, extra=(), check=None) -> list[dict]:
    """One run with ``inject(run, monitor) -> (fault ended at, notes)`` once it trains;
    ``check(run, monitor, row)``: the row's own checks (they append to ``row['failed']``)."""
    domain, lock = acquire_domain()
    run = TrainRun(root, fault, domain, steps, extra)
    monitor = Monitor(domain, run.namespace)
    try:
        ended, notes = None, {}
        if training(monitor):
            ended, notes = inject(run, monitor)
        else:
            notes = {'not_injected': 'training never started'}
        while run.proc.poll() is None and time.monotonic() - run.t0 < 600:
            monitor.spin(0.5)
        code = run.wait(1)
        monitor.spin(0.5)
        recover = monitor.recovery(ended) if ended is not None else None
        row = result(run, monitor, code, recover, fault, **notes)
        if check is not None and not row.get('not_injected'):
            check(run, monitor, row)
            if row['failed'] and 'log_tail' not in row:
                row['log_tail'] = run.log_tail()
        return [row]
    finally:
        monitor.close()
        lock.close()


def stall(node: str, seconds: float):
    def inject(run: TrainRun, monitor: Monitor):
        name = 'sim' if node == 'sim' else node
        if not run.signal(name, signal.SIGSTOP):
            return None, {'not_injected': f'{name} not found'}
        try:
            monitor.spin(seconds)
        finally:
            run.signal(name, signal.SIGCONT)
        return time.monotonic(), {}
    return inject


def kill(node: str):
    def inject(run: TrainRun, monitor: Monitor):
        if not run.signal(node, signal.SIGKILL):
            return None, {'not_injected': f'{node} not found'}
        return time.monotonic(), {}
    return inject


def _mutations(seed: bytes, n: int, rng: random.Random):
    """n payloads: random bytes, bit flips and truncations of a valid message, and a
    huge length prefix written into one."""
    for i in range(n):
        base = bytearray(seed)
        kind = i % 4
        if kind == 0 or len(base) < 8:
            yield bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 512)))
        elif kind == 1:
            for _ in range(rng.randrange(1, 9)):
                bit = rng.randrange(32, len(base) * 8)   # keep the CDR header
                base[bit // 8] ^= 1 << (bit % 8)
            yield bytes(base)
        elif kind == 2:
            yield bytes(base[:rng.randrange(0, len(base))])
        else:
            at = rng.randrange(4, len(base) - 3) & ~3
            base[at:at + 4] = rng.choice([0xFFFFFFFF, 0x7FFFFFFF, 0x10000000]).to_bytes(4, 'little')
            yield bytes(base)


def fuzz_inject(per_topic: int, requests: int):
    def inject(run: TrainRun, monitor: Monitor):
        from rclpy.serialization import serialize_message
        from rpe_graph import graph
        from rpe_interfaces.msg import FlowControl, PolicyParameters, PriorityUpdate, Transitions
        from rpe_interfaces.srv import SampleBatch

        node, rng = monitor.node, random.Random(0)
        topics = {graph.TRANSITIONS: (Transitions, graph.TRANSITIONS_QOS),
                  graph.PRIORITY_UPDATES: (PriorityUpdate, graph.PRIORITY_QOS),
                  graph.POLICY: (PolicyParameters, graph.LATCHED_QOS),
                  graph.FLOW: (FlowControl, graph.LATCHED_QOS),
                  graph.RECORDER_FLOW: (FlowControl, graph.LATCHED_QOS)}
        # Seeds: the run's own latest message per topic (valid, this run's id).
        seeds = {}
        subs = [node.create_subscription(cls, t, (lambda m, t=t: seeds.__setitem__(t, m)),
                                         qos, raw=True) for t, (cls, qos) in topics.items()]
        monitor.until(lambda: len(seeds) == len(topics), 20)
        for s in subs:
            node.destroy_subscription(s)
        sent = {}
        t_start = time.monotonic()
        for topic, (cls, qos) in topics.items():
            seed = seeds.get(topic) or serialize_message(cls())
            pub = node.create_publisher(cls, topic, qos)
            monitor.spin(0.5)
            count = 0
            for i, payload in enumerate(_mutations(seed, per_topic, rng)):
                pub.publish(payload)
                count += 1
                if i % 200 == 0:
                    monitor.spin(0.02)   # let the stats through; do not starve the run
            sent[topic] = count
            monitor.spin(0.5)
            node.destroy_publisher(pub)
        # Random service requests: sizes anywhere in uint32, a third of them plausible.
        client = node.create_client(SampleBatch, graph.SAMPLE_BATCH)
        answered = 0
        if client.wait_for_service(timeout_sec=20):
            pending = []
            for i in range(requests):
                if i % 3 == 0:
                    size, actor = rng.randrange(1, 65), rng.choice([0, rng.randrange(1, 65)])
                else:
                    size, actor = rng.randrange(0, 2**32), rng.randrange(0, 2**32)
                pending.append(client.call_async(SampleBatch.Request(batch_size=size,
                                                                     actor_batch_size=actor)))
                # A few in flight, as a learner keeps: the service's request queue (depth
                # 10, KEEP_LAST) drops what a flood pushes past it, unanswered.
                if len(pending) >= 4:
                    monitor.until(lambda: all(f.done() for f in pending), 5)
                    answered += sum(f.done() for f in pending)
                    pending = []
            monitor.until(lambda: all(f.done() for f in pending), 5)
            answered += sum(f.done() for f in pending)
        replay = monitor.replay
        return time.monotonic(), {
            'fuzz_payloads': sum(sent.values()), 'requests': requests,
            'answered': answered, 'fuzz_s': round(time.monotonic() - t_start, 1),
            'rejected_transitions': int(replay.rejected_transitions) if replay else None,
            'rejected_priority_updates': int(replay.rejected_priority_updates)
            if replay else None}
    return inject


def two_runs(root: Path, steps: int) -> list[dict]:
    """Two trainings at once on one domain: each must train as it would alone."""
    domain, lock = acquire_domain()
    runs = [TrainRun(root, f'two-runs-{k}', domain, steps) for k in 'ab']
    monitors = [Monitor(domain, r.namespace) for r in runs]
    try:
        while any(r.proc.poll() is None for r in runs) and \
                time.monotonic() - runs[0].t0 < 600:
            for m in monitors:
                m.spin(0.25)
        rows = []
        for r, m in zip(runs, monitors):
            code = r.wait(1)
            row = result(r, m, code, None, r.name)
            summary = json.loads((r.out / 'summary.json').read_text()) \
                if (r.out / 'summary.json').exists() else {}
            # Alone, a run makes one update per step after the warm-up.
            row['updates'] = summary.get('updates')
            row['evaluations'] = summary.get('evaluations')
            rows.append(row)
        return rows
    finally:
        for m in monitors:
            m.close()
        lock.close()


def linkcut(root: Path, steps: int, cut_s: float = 30.0) -> list[dict]:
    """Replay + learner in one network namespace, two sims each in their own; sim 0's
    link is cut for ``cut_s`` s, then restored."""
    import netns_util

    why = netns_util.available()
    if why:
        return [judge({'fault': 'linkcut', 'not_injected': f'not run: {why}'})]
    domain, lock = acquire_domain()
    out = root / 'linkcut'
    out.mkdir(parents=True)
    ns, run_id = '/rpe/linkcut', 'linkcut0'
    config = out / 'config.yaml'
    config.write_text(yaml.safe_dump({'algo': 'td3', 'buffer': 'rpe', 'env': 'Hopper-v5',
                                      'seed': 0, 'start_steps': 1000,
                                      'agent': {'batch_size': 64, 'hidden': [64, 64]}}))
    snapshot = out / 'replay.npz'
    topo = netns_util.Topology(2, tag=f'f{os.getpid()}')
    procs = []
    t0 = time.monotonic()

    def start(where, cmd, name, params):
        args = [a for k, v in params.items() for a in ('-p', f'{k}:={v}')]
        env = {**os.environ, 'ROS_DOMAIN_ID': str(domain), **topo.dds_env(where)}
        log = open(out / f'{name}.log', 'wb')
        procs.append((name, subprocess.Popen(
            topo.prefix(where) + ['nice', '-n', '10', str(REPO / 'scripts' / 'with-env'),
                                  'ros2', 'run', *cmd, '--ros-args', '-r', f'__ns:={ns}',
                                  '-r', f'__node:={name}'] + args,
            stdout=log, stderr=subprocess.STDOUT, env=env, cwd=REPO, start_new_session=True)))

    row = {'fault': 'linkcut', 'sent': 2 * steps, 'finished': False}
    try:
        c0 = netns_util.root_counters()
        start(topo.replay, ['rpe_replay_node', 'replay'], 'replay', {
            'env': 'Hopper-v5', 'run_id': run_id, 'buffer_size': 4 * steps,
            'start_steps': 1000, 'buffer_file': str(snapshot), 'snapshot_period': 0.0})
        start(topo.replay, ['rpe_learner_node', 'learner'], 'learner', {
            'config': str(config), 'run_id': run_id})
        for i, where in enumerate(topo.sims):
            start(where, ['rpe_sim_node', 'sim'], f'sim_{i}', {
                'env': 'Hopper-v5', 'seed': i, 'run_id': run_id, 'steps': steps,
                'start_steps': 500, 'eval_every': 0})
        watch = subprocess.Popen(topo.prefix(topo.replay) + [
            str(REPO / 'scripts' / 'with-env'), 'python', str(REPO / 'tests' / 'netns_util.py'),
            'watch', ns], stdout=subprocess.PIPE, text=True, env={
                **os.environ, 'ROS_DOMAIN_ID': str(domain), **topo.dds_env(topo.replay)},
            start_new_session=True)
        procs.append(('watch', watch))
        receipts, sims = {}, [f'{ns}/sim_{i}' for i in range(2)]

        def reader():
            for line in watch.stdout:
                try:
                    msg = json.loads(line)
                except ValueError:
                    continue
                if 'receipts' in msg:
                    receipts.clear()
                    receipts.update(msg['receipts'])
        threading.Thread(target=reader, daemon=True).start()

        def wait_for(pred, timeout):
            end = time.monotonic() + timeout
            while time.monotonic() < end and not pred():
                time.sleep(0.25)
            return pred()

        if not wait_for(lambda: all(receipts.get(s, 0) >= steps // 4 for s in sims), 180):
            row['not_injected'] = f'sims did not start: {dict(receipts)}'
            return [judge(row)]
        topo.set_link(0, up=False)
        time.sleep(2.0)
        at_cut = dict(receipts)
        time.sleep(cut_s - 2.0)
        before = dict(receipts)
        topo.set_link(0, up=True)
        restored = time.monotonic()
        done = wait_for(lambda: receipts.get(sims[0], 0) > before.get(sims[0], 0), 120)
        row['recover_s'] = round(time.monotonic() - restored, 1) if done else None
        wait_for(lambda: all(receipts.get(s, 0) >= steps for s in sims), 300)
        row['cut_sim_frozen'] = before.get(sims[0]) == at_cut.get(sims[0])
        row['other_sim_during_cut'] = before.get(sims[1], 0) - at_cut.get(sims[1], 0)
    finally:
        codes = {}
        for name, p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
            try:
                codes[name] = p.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                codes[name] = p.wait()
        traffic = netns_util.counter_delta(c0, netns_util.root_counters())
        topo.close()
        lock.close()
    if snapshot.exists():
        rows = stored_rows(snapshot)
        row.update(stored=rows['stored'], dup=rows['dup'], lost=2 * steps - rows['stored'],
                   ledgers=rows['ledgers'])
    row['finished'] = all(codes.get(n) == 0 for n in ('replay', 'sim_0', 'sim_1')) \
        and row.get('lost') == 0
    row['root_tx_packets'] = sum(d['tx_packets'] for d in traffic.values())
    row['wall_s'] = round(time.monotonic() - t0, 1)
    judge(row)
    if row['failed']:
        row['log_tail'] = (out / 'replay.log').read_text(errors='replace')[-1500:]
    return [row]


def corrupt_then_resume(root: Path, fault: str, steps: int) -> list[dict]:
    """Train to half the steps, stop with Ctrl-C, damage the newest replay snapshot
    (truncated) or the newest agent checkpoint (truncated agent.pt), and resume to
    ``steps``: the damaged file must be refused by name and the previous one used."""
    from rpe_core.training.checkpoint import list_checkpoints

    domain, lock = acquire_domain()
    try:
        first = TrainRun(root, fault, domain, steps)
        monitor = Monitor(domain, first.namespace)
        try:
            started = training(monitor) and monitor.until(
                lambda: (first.out / 'checkpoints' / 'replay.1.npz').exists()
                and len(list_checkpoints(first.out)) >= 2, 300)
        finally:
            monitor.close()
        os.killpg(first.proc.pid, signal.SIGINT)
        first.wait(120)
        ckpts = first.out / 'checkpoints'
        if not started:
            return [judge({'fault': fault, 'not_injected': 'no two snapshots and checkpoints '
                           'before the stop', 'log_tail': first.log_tail()})]
        if fault == 'corrupt-snapshot':
            damaged = ckpts / 'replay.npz'
        else:
            damaged = list_checkpoints(first.out)[-1][1] / 'agent.pt'
        size = damaged.stat().st_size
        with open(damaged, 'r+b') as fh:
            fh.truncate(size // 2)
        run = TrainRun(root, fault, domain, steps, resume=True)
        monitor = Monitor(domain, run.namespace)
        try:
            while run.proc.poll() is None and time.monotonic() - run.t0 < 600:
                monitor.spin(0.5)
            code = run.wait(1)
            log = run.log_path.read_text(errors='replace') + ''.join(
                (first.out / 'logs' / f'{n}.log').read_text(errors='replace')
                for n in ('replay', 'learner') if (first.out / 'logs' / f'{n}.log').exists())
            refused = f'refused: {damaged}' in log
            kept = damaged.with_name(damaged.name + '.corrupt').exists() or \
                damaged.parent.with_name(damaged.parent.name + '.corrupt').exists()
            row = result(run, monitor, code, None, fault, refused_by_name=refused,
                         kept_aside=kept)
        finally:
            monitor.close()
        if not refused:
            row['failed'].append(f'no ERROR naming {damaged}')
        if not kept:
            row['failed'].append(f'{damaged} not kept aside as .corrupt')
        return [row]
    finally:
        lock.close()


def second_sim(root: Path, steps: int) -> list[dict]:
    """A second sim with the run's own sim name and run id joins a training run: it must
    be refused (exit 2, one line) and ``train`` must stop with a non-zero exit naming the
    duplicate name. The expected end is a refusal, not a finished run."""
    fault = 'second-sim'
    domain, lock = acquire_domain()
    run = TrainRun(root, fault, domain, steps * 20)   # long: it must not end by itself
    monitor = Monitor(domain, run.namespace)
    stranger = None
    try:
        notes = {}
        if training(monitor) and run.child('sim') is not None:
            env = {**os.environ, 'ROS_DOMAIN_ID': str(domain),
                   'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
            stranger_log = root / f'{fault}.stranger.log'
            with open(stranger_log, 'wb') as log:
                stranger = subprocess.Popen(
                    [str(REPO / 'scripts' / 'with-env'), 'ros2', 'run', 'rpe_sim_node', 'sim',
                     '--ros-args', '-r', f'__ns:={run.namespace}', '-r', '__node:=sim',
                     '-p', 'env:=Hopper-v5', '-p', f'run_id:={run.run_id}'],
                    stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        else:
            notes['not_injected'] = 'training never started'
        while run.proc.poll() is None and time.monotonic() - run.t0 < 600:
            monitor.spin(0.5)
        code = run.wait(1)
        row = result(run, monitor, code, None, fault, **notes)
        count_by_receipts(row)
        if stranger is not None:
            try:
                row['stranger_exit'] = stranger.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(stranger.pid, signal.SIGKILL)
                row['stranger_exit'] = stranger.wait()
            said = stranger_log.read_text(errors='replace')
            row['stranger_refused'] = 'is already live in this run' in said
        named = f'two nodes named {run.namespace}/sim are live' in run.log_tail(20_000)
        row['train_named_it'] = named
        judge(row, expect_finished=False)
        if stranger is not None:
            if row['stranger_exit'] != 2 or not row['stranger_refused']:
                row['failed'].append(f'the second sim was not refused at start (exit '
                                     f'{row["stranger_exit"]})')
            if code in (0, None) or not named:
                row['failed'].append(f'train did not stop naming the duplicate (exit {code})')
        return [log_tail_if_failed(run, row)]
    finally:
        if stranger is not None and stranger.poll() is None:
            os.killpg(stranger.pid, signal.SIGKILL)
        monitor.close()
        lock.close()


def kill_sim_then_replay(run: TrainRun, monitor: Monitor):
    """kill -9 of the sim, then of the replay 1 s later: within one snapshot period (5 s),
    so the replay's last snapshot lacks steps the dead sim sent, which only the restarted
    sim's resend (from the restored receipts) or the bag can account for."""
    if not run.signal('sim', signal.SIGKILL):
        return None, {'not_injected': 'sim not found'}
    monitor.spin(1.0)
    if not run.signal('replay', signal.SIGKILL):
        return None, {'not_injected': 'replay not found'}
    return time.monotonic(), {}


def hang(node: str):
    """SIGSTOP of ``node``, never continued: train must kill it after --hang-timeout and
    restart it. The fault is injected once the stopped process has been replaced."""
    def inject(run: TrainRun, monitor: Monitor):
        pid = run.child(node)
        if pid is None:
            return None, {'not_injected': f'{node} not found'}
        os.killpg(pid, signal.SIGSTOP)
        stopped = time.monotonic()
        replaced = monitor.until(lambda: run.child(node) not in (None, pid), 180)
        notes = {'replaced_after_s': round(time.monotonic() - stopped, 1)}
        if not replaced:
            os.killpg(pid, signal.SIGCONT)
            notes['not_injected'] = f'the stopped {node} (pid {pid}) was never replaced'
        return stopped, notes
    return inject


FORGED_REWARD = 123.25   # a marker no Hopper step has (its rewards are within about ±10)


def forge_transitions(messages: int = 20):
    """A stranger on the domain copies the run's latest Transitions (run id, sim id, epoch
    as sent), marks every reward FORGED_REWARD and publishes ``messages`` of them at the
    sequence numbers the replay expects next, sealed as a sim seals them. Whatever
    protects the run, no forged row may be stored or recorded."""
    def inject(run: TrainRun, monitor: Monitor):
        from rpe_graph import graph
        from rpe_interfaces.msg import FlowControl, Transitions

        node, seen = monitor.node, {}
        subs = [node.create_subscription(Transitions, graph.TRANSITIONS,
                                         lambda m: seen.__setitem__('t', m),
                                         graph.TRANSITIONS_QOS),
                node.create_subscription(FlowControl, graph.FLOW,
                                         lambda m: seen.__setitem__('f', m), graph.LATCHED_QOS)]
        monitor.until(lambda: len(seen) == 2, 30)
        for sub in subs:
            node.destroy_subscription(sub)
        if len(seen) < 2:
            return None, {'not_injected': f'no transitions or flow heard ({sorted(seen)})'}
        real, flow = seen['t'], seen['f']
        receipts = dict(zip(flow.sim_ids, flow.sim_inserts))
        seq = int(receipts.get(real.sim_id, real.seq + real.count))
        pub = node.create_publisher(Transitions, graph.TRANSITIONS, graph.TRANSITIONS_QOS)
        monitor.until(lambda: pub.get_subscription_count() >= 2, 10)
        for _ in range(messages):
            real.seq = seq
            real.reward = [FORGED_REWARD] * int(real.count)
            graph.publish_sealed(pub, real)
            seq += int(real.count)
        monitor.spin(1.0)
        node.destroy_publisher(pub)
        return time.monotonic(), {'forged_steps': messages * int(real.count),
                                  'forged_sim': real.sim_id}
    return inject


def forged_rows(run: TrainRun, row: dict) -> dict:
    """Rows with the forged marker in the replay's final snapshot and in the bag."""
    snapshot = run.out / 'checkpoints' / 'replay.npz'
    stored = 0
    if snapshot.exists():
        with np.load(snapshot, allow_pickle=False) as f:
            size = int(f['storage/size'])
            stored = int(np.count_nonzero(f['storage/reward'][:size] == FORGED_REWARD))
    bag = bag_rows(run.out)
    recorded = int(np.count_nonzero(bag['reward'] == FORGED_REWARD)) if bag else 0
    row.update(forged_stored=stored, forged_recorded=recorded)
    if stored or recorded:
        row['failed'].append(f'forged transitions taken: {stored} stored, {recorded} '
                             'recorded')
    return row


FORGED_VERSION = 2 ** 63


def forge_policy(run: TrainRun, monitor: Monitor):
    """A stranger republishes a copy of the run's own latest policy with a huge version:
    the sims must go on following the learner's real policies."""
    from rpe_graph import graph
    from rpe_interfaces.msg import PolicyParameters

    node, seen = monitor.node, []
    sub = node.create_subscription(PolicyParameters, graph.POLICY, seen.append,
                                   graph.LATCHED_QOS)
    monitor.until(lambda: bool(seen), 30)
    node.destroy_subscription(sub)
    if not seen:
        return None, {'not_injected': 'no policy heard'}
    before = {s: int(m.policy_version) for s, m in monitor.sim_last.items()}
    rejected = {s: int(m.rejected_policies) for s, m in monitor.sim_last.items()}
    forged = seen[-1]
    forged.version = FORGED_VERSION
    pub = node.create_publisher(PolicyParameters, graph.POLICY, graph.LATCHED_QOS)
    monitor.until(lambda: pub.get_subscription_count() >= 1, 10)
    graph.publish_sealed(pub, forged)
    monitor.spin(2.0)
    node.destroy_publisher(pub)   # a latched copy must not outlive the stranger
    return time.monotonic(), {'versions_before': before, 'rejected_before': rejected}


def followed_real_policies(monitor: Monitor, row: dict) -> dict:
    """After a forged policy: each sim's final policy is the learner's (not the forged
    version, newer than at the forgery) and it rejected at most the forged copy."""
    before = row.get('versions_before') or {}
    for sim, msg in monitor.sim_last.items():
        version, rejected = int(msg.policy_version), int(msg.rejected_policies)
        row.setdefault('final_versions', {})[sim] = version
        if version >= FORGED_VERSION:
            row['failed'].append(f'{sim} acts on the forged policy (version {version})')
        elif sim in before and version <= before[sim]:
            row['failed'].append(f'{sim} stopped following the learner (version {version}, '
                                 f'{before[sim]} at the forgery)')
        extra = rejected - (row.get('rejected_before') or {}).get(sim, 0)
        if extra > 1:
            row['failed'].append(f'{sim} rejected {extra} policies after the forgery')
    return row


def nan_learner(root: Path, steps: int) -> list[dict]:
    """The learner's actor weights become NaN after one update (``--debug-poison-update``)
    with ``--on-divergence exit``: the learner must stop with an ERROR naming the update,
    publish and checkpoint nothing non-finite, and train must exit non-zero naming the
    divergence; nothing sent is lost. The expected end is that refusal, not a finish."""
    from rpe_core.training.checkpoint import list_checkpoints, load_checkpoint, non_finite_tensors

    fault, poison = 'nan-learner', 400
    domain, lock = acquire_domain()
    run = TrainRun(root, fault, domain, steps * 20,   # long: it must not end by itself
                   ['--on-divergence', 'exit', '--debug-poison-update', str(poison)])
    monitor = Monitor(domain, run.namespace)
    try:
        notes = {} if training(monitor) else {'not_injected': 'training never started'}
        while run.proc.poll() is None and time.monotonic() - run.t0 < 600:
            monitor.spin(0.5)
        code = run.wait(1)
        row = result(run, monitor, code, None, fault, **notes)
        count_by_receipts(row)
        learner_log = run.out / 'logs' / 'learner.log'
        said = learner_log.read_text(errors='replace') if learner_log.exists() else ''
        row['learner_named_it'] = f'update {poison}: non-finite' in said
        row['train_named_it'] = "'learner' diverged" in run.log_tail(20_000)
        bad = [str(p) for _, p in list_checkpoints(run.out)
               if non_finite_tensors(load_checkpoint(p).agent_state)]
        row['non_finite_checkpoints'] = len(bad)
        judge(row, expect_finished=False)
        if not row['learner_named_it']:
            row['failed'].append(f'no ERROR naming update {poison} in {learner_log}')
        if code in (0, None) or not row['train_named_it']:
            row['failed'].append(f'train did not stop naming the divergence (exit {code})')
        if bad:
            row['failed'].append(f'non-finite checkpoints: {bad}')
        return [log_tail_if_failed(run, row)]
    finally:
        monitor.close()
        lock.close()


def count_by_receipts(row: dict) -> dict:
    """A run stopped mid-way: the sims' last statistics (1 Hz) lag what they sent before
    the stop, so the steps sent and received are the replay's receipts."""
    if row.get('ledger_total') is not None:
        row['sent'] = row['ledger_total']
        row['lost'] = row['sent'] - row['stored']
        if row.get('bag') is not None:
            row['bag_lost'] = row['sent'] - row['bag']
    return row


HANG_S = 10   # --hang-timeout of the hang rows


def expect_restarts(want: dict):
    def check(run, monitor, row):
        if row['restarts'] != want:
            row['failed'].append(f'restarts {row["restarts"]}, expected {want}')
        return row
    return check


def expect_hang_restart(node: str):
    def check(run, monitor, row):
        expect_restarts({node: 1})(run, monitor, row)
        said = [line for line in run.log_tail(200_000).splitlines()
                if f"child '{node}'" in line and 'is alive but hung' in line]
        row['diagnosis'] = said[0][:300] if said else None
        if not said:
            row['failed'].append(f'no watchdog line naming the hung {node}')
        return row
    return check


def disk_full(root: Path, steps: int, size: str = '512k') -> list[dict]:
    """The bag on a ``size`` tmpfs (root only) fills mid-run: ``train`` must stop with exit
    5 and an ERROR naming the bag file and what is durable, the replay must have stored
    every step sent, and the recorder's ledger must claim no step the bag lacks."""
    import re

    from rpe_core.bags import iter_deliveries

    fault = 'disk-full'
    if os.geteuid() != 0:
        return [judge({'fault': fault, 'not_injected': 'mounting a tmpfs needs root'},
                      expect_finished=False)]
    mnt = root / f'{fault}.disk'
    mnt.mkdir(parents=True, exist_ok=True)
    subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(mnt)],
                   check=True)
    domain, lock = acquire_domain()
    try:
        run = TrainRun(root, fault, domain, steps * 20, ['--bag', str(mnt / 'bag')])
        monitor = Monitor(domain, run.namespace)
        try:
            while run.proc.poll() is None and time.monotonic() - run.t0 < 600:
                monitor.spin(0.5)
            code = run.wait(1)
            row = result(run, monitor, code, None, fault)
        finally:
            monitor.close()
        if row.get('ledger_total') is not None:   # stopped mid-way: the replay's receipts
            row['sent'] = row['ledger_total']
            row['lost'] = row['sent'] - row['stored']
        held = {}
        for _f, (_run, sim, seq, count, _epoch, _lost) in iter_deliveries(mnt / 'bag'):
            held.setdefault(sim, set()).update(range(seq, seq + count))
        row['bag'] = sum(map(len, held.values()))
        ledger = json.loads((mnt / 'bag' / 'recorder_ledger.json').read_text())['ledgers']
        row['bag_lost'] = sum(len(set(range(g['next_seq'])) - held.get(sim, set()))
                              for sim, g in ledger.items())   # durable, yet not in the bag
        named = re.search(r'train: ERROR: .*disk error \(ENOSPC.*writing \S*bag_0\.mcap; '
                          r'durable: \d+ messages', run.log_tail(20_000))
        row['named'] = bool(named)
        judge(row, expect_finished=False)
        if code != 5 or not named:
            row['failed'].append(f'train did not stop with exit 5 naming the file (exit {code})')
        if row['failed']:
            row['log_tail'] = run.log_tail()
        return [row]
    finally:
        lock.close()
        subprocess.run(['umount', '-l', str(mnt)], check=False)


def run_fault(root: Path, fault: str, steps: int) -> list[dict]:
    if fault.startswith('stall-'):
        _, node, secs = fault.split('-')
        return train_fault(root, fault, steps, stall(node, float(secs[:-1])))
    if fault == 'kill-sim-then-replay':
        return train_fault(root, fault, steps, kill_sim_then_replay,
                           check=expect_restarts({'sim': 1, 'replay': 1}))
    if fault.startswith('kill-'):
        return train_fault(root, fault, steps, kill(fault.split('-')[1]))
    if fault == 'fuzz':
        return train_fault(root, fault, steps, fuzz_inject(10_000, 10_000))
    if fault == 'two-runs':
        return two_runs(root, steps)
    if fault == 'sims8':
        return train_fault(root, fault, steps, lambda run, mon: (None, {}), ['--sims', '8'])
    if fault == 'linkcut':
        return linkcut(root, steps // 2)
    if fault.startswith('hang-'):
        node = fault.split('-', 1)[1]
        return train_fault(root, fault, steps, hang(node), ['--hang-timeout', str(HANG_S)],
                           check=expect_hang_restart(node))
    if fault == 'forged-sim':
        return train_fault(root, fault, steps, forge_transitions(),
                           check=lambda run, mon, row: forged_rows(run, row))
    if fault == 'forged-policy':
        return train_fault(root, fault, steps, forge_policy,
                           check=lambda run, mon, row: followed_real_policies(mon, row))
    if fault == 'nan-learner':
        return nan_learner(root, steps)
    if fault in ('corrupt-snapshot', 'corrupt-checkpoint'):
        return corrupt_then_resume(root, fault, steps)
    if fault == 'second-sim':
        return second_sim(root, steps)
    if fault == 'disk-full':
        return disk_full(root, steps)
    raise ValueError(f'unknown fault {fault!r}; choose from {FAULTS}')


COLUMNS = ('fault', 'sent', 'stored', 'bag', 'lost', 'bag_lost', 'dup', 'bag_dup',
           'upd_lost', 'recover_s', 'finished', 'restarts')


def table(rows: list[dict]) -> str:
    cells = [[str(r.get(c, '')) if r.get(c) is not None else '-' for c in COLUMNS]
             for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(COLUMNS)]
    line = lambda vals: '| ' + ' | '.join(v.ljust(w) for v, w in zip(vals, widths)) + ' |'
    return '\n'.join([line(COLUMNS), '|' + '|'.join('-' * (w + 2) for w in widths) + '|']
                     + [line(c) for c in cells])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--fault', action='append', choices=FAULTS, help='run only these')
    ap.add_argument('--quick', action='store_true', help=f'the subset {QUICK}')
    ap.add_argument('--steps', type=int, default=3000, help='env steps per run (3000)')
    ap.add_argument('--keep', action='store_true', help='keep the run directories')
    args = ap.parse_args(argv)
    faults = args.fault or (QUICK if args.quick else FAULTS)
    root = Path(tempfile.mkdtemp(prefix='rpe-faults-'))
    print(f'faults: runs under {root}', file=sys.stderr)
    rows = []
    for fault in faults:
        t = time.monotonic()
        got = run_fault(root, fault, args.steps)
        for r in got:
            print(f'faults: {r["fault"]}: ' + json.dumps({k: v for k, v in r.items()
                                                         if k != 'log_tail'}),
                  file=sys.stderr, flush=True)
            if 'log_tail' in r:
                print(f'faults: {r["fault"]}: log tail:\n{r["log_tail"]}', file=sys.stderr)
        rows += got
        print(f'faults: {fault} took {time.monotonic() - t:.0f} s', file=sys.stderr)
    print(table(rows))
    if not args.keep:
        import shutil
        shutil.rmtree(root, ignore_errors=True)
    # Sums of non-negative counts only: a negative one is a failed row of its own.
    totals = {key: sum(max(0, r.get(key) or 0) for r in rows)
              for key in ('lost', 'bag_lost', 'dup', 'bag_dup')}
    totals['not_finished'] = [r['fault'] for r in rows if not r.get('finished')]
    totals['failed'] = [r['fault'] for r in rows if r.get('failed')]
    print(json.dumps({'bench': 'faults', 'totals': totals,
                      'rows': [{k: v for k, v in r.items() if k != 'log_tail'}
                               for r in rows]}))
    for r in rows:
        if r.get('failed'):
            print(f'faults: FAILED {r["fault"]}: {"; ".join(r["failed"])}', file=sys.stderr)
    return 1 if totals['failed'] else 0


if __name__ == '__main__':
    sys.exit(main())
