"""``rpe-sweep``: the experiment grid (envs x algos x buffers x seeds) on Ray.

    rpe-sweep --envs HalfCheetah-v4 Hopper-v4 --algos td3 sac --buffers uniform per rpe \\
        --seeds 0-9 --steps 1000000 --out runs/grid [any other rpe-train flag]

Each (env, algo, buffer, seed) is one Ray task that runs ``rpe-train`` (or, with
``--stack``, ``ros2 run rpe_learner_node train``) as a child process with the same flags,
writing an ordinary run directory ``OUT/<env>/<algo>-<buffer>/seed_<k>/`` (its output goes
to ``sweep.log`` in that directory). Flags that rpe-sweep does not know are handed to
every run unchanged, e.g. ``--eval-every 5000 --set agent.hidden=[64,64]``.

``--seeds-per-task N`` trains up to N seeds of one (env, algo, buffer) in one process
(``rpe-train --seeds``: one batched update for all of them, TD3 with the buffers of
``SEED_BATCHED_BUFFERS``); each seed still writes its own run directory, and the task's
output goes to ``OUT/<env>/<algo>-<buffer>/sweep-seeds_<a>-<b>.log``. Only runs that start
from scratch are batched; a run resumed from its checkpoint continues alone.

Resuming is the normal way to run it: a run whose ``summary.json`` reports at least
``--steps`` steps is skipped; a run directory that holds a ``config.yaml`` but no finished
summary is continued with ``rpe-train --resume`` from its latest checkpoint; one that never
reached a checkpoint is moved to ``OUT/.partial/`` (kept for its logs) and starts over; a
run that fails is retried once (``--retries``), and the runs
that still fail are listed at the end and in ``OUT/sweep.json``, with their logs.

Ray: without ``--address`` a local Ray instance is started with ``--num-cpus`` CPUs (all
cores by default), bound to 127.0.0.1, without the dashboard and with usage statistics
off. ``--address HOST:PORT`` joins an existing cluster (``ray start --head`` on one
machine, ``ray start --address HOST:PORT`` on the others; see docs/sweeps.md); ``OUT`` must
then be a path every machine sees (a shared file system). Each task reserves
``--cpus-per-run`` CPUs (default 1), and its rpe-train gets as many torch threads
(``--threads``, unless it is passed through).

With ``--stack`` every task takes its own ROS_DOMAIN_ID (1..100), held by an exclusive
lock file in ``RPE_DOMAIN_LOCK_DIR`` (rpe_core.domains: the lock protocol the graph tests
and benches use too), so concurrent stacks on one machine never share a DDS domain, and records
its bag into ``RUN/bag`` (unless ``--no-record`` is passed through).

While it runs, a table of the grid (rows env algo/buffer, columns seeds) shows each run's
state: ``done`` (finished now), ``skip`` (finished before), ``NN%`` (running), ``wait``,
``retry``, ``FAIL``. At the end it calls rpe-report on ``OUT`` and writes the table with
95% CIs and the curve PNGs into ``OUT/report/`` (``--no-report`` skips that).
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..children import die_with_parent
from ..config import ALGORITHMS, BUFFERS
from ..domains import acquire_domain
from ..training.run_dir import CHECKPOINTS, RunDir, holds_run
from ..training.seeds import SEED_DIR, parse_seeds, seed_batchable
from ..usage import OneLineParser, UsageError

# Seeds batched in one task by default: bench/sweep_speed.py --per-process 1 2 4 8 measured
# 1.27x / 1.38x / 1.56x K = 1's seed-steps per CPU-second for K = 2 / 4 / 8 (TD3 + RPE-PER,
# HalfCheetah-v4); 4 takes most of the gain while a task still holds few runs until its
# slowest seed ends.
SEEDS_PER_TASK = 4
LOG = 'sweep.log'
STATUS = 'sweep.json'
# rpe-train flags that the sweep sets itself for every run
OWN_FLAGS = ('--algo', '--buffer', '--env', '--seed', '--seeds', '--steps', '--out', '--resume',
             '--bag')


# --- the grid ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Run:
    env: str
    algo: str
    buffer: str
    seed: int

    @property
    def group(self) -> str:
        return f'{self.env} {self.algo}/{self.buffer}'

    def group_path(self, out: Path) -> Path:
        return Path(out) / self.env.replace('/', '_') / f'{self.algo}-{self.buffer}'

    def path(self, out: Path) -> Path:
        return self.group_path(out) / SEED_DIR.format(self.seed)


def grid(envs, algos, buffers, seeds) -> list[Run]:
    """Seed-major order: the first seeds of every group come first, so a grid cut short
    still has comparable columns."""
    return [Run(e, a, b, s) for s in seeds for e in envs for a in algos for b in buffers]


def finished_steps(run_dir: Path) -> int | None:
    """Steps of a finished run (its summary.json), or None."""
    try:
        s = json.loads((Path(run_dir) / RunDir.SUMMARY).read_text())
    except (OSError, ValueError):
        return None
    if s.get('interrupted'):
        return None
    return int(s.get('steps', 0))


def has_checkpoint(run_dir: Path) -> bool:
    d = Path(run_dir) / CHECKPOINTS
    return d.is_dir() and any(d.iterdir())


def run_state(run_dir: Path, steps: int) -> str:
    """'done' (finished with >= steps), 'resume' (a run with a checkpoint is there),
    'restart' (a run that never reached a checkpoint) or 'new'."""
    done = finished_steps(run_dir)
    if done is not None and done >= steps:
        return 'done'
    run_dir = Path(run_dir)
    if (run_dir / RunDir.CONFIG).is_file() and has_checkpoint(run_dir):
        return 'resume'
    if (run_dir / RunDir.CONFIG).exists() or holds_run(run_dir):
        return 'restart'
    return 'new'


def set_aside(run_dir: Path, out: Path) -> Path:
    """Move a run that has nothing to resume from to OUT/.partial/... (kept, for its logs;
    rpe-report ignores dot-directories) so the run can start over in its own place."""
    rel = Path(run_dir).resolve().relative_to(Path(out).resolve())
    dest = Path(out) / '.partial' / f'{rel}-{time.strftime("%Y%m%d-%H%M%S")}'
    n = 0
    while dest.exists():
        n += 1
        dest = dest.with_name(f'{dest.name}-{n}')
    dest.parent.mkdir(parents=True, exist_ok=True)
    os.replace(run_dir, dest)
    return dest


def run_progress(run_dir: Path, steps: int) -> float:
    """Fraction of ``steps`` in the run's train.csv (its last row's step)."""
    try:
        with open(Path(run_dir) / RunDir.TRAIN, 'rb') as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 4096))
            last = fh.read().decode(errors='replace').strip().splitlines()[-1]
        return min(1.0, float(last.split(',')[0]) / steps)
    except (OSError, IndexError, ValueError):
        return 0.0


def command(runs, out: Path, steps: int, extra: list[str], stack: bool, state: str,
            threads: int | None = None) -> list[str]:
    """The rpe-train (or stack train) argv for one task: one run, or (``runs`` a list of
    several runs of one group, all new) ``rpe-train --seeds``; ``extra`` is passed
    through, and ``threads`` becomes ``--threads`` unless ``extra`` sets it."""
    runs = [runs] if isinstance(runs, Run) else list(runs)
    run = runs[0]
    base = (['ros2', 'run', 'rpe_learner_node', 'train'] if stack
            else [sys.executable, '-m', 'rpe_core.cli.train'])
    path = str(run.path(out))
    if len(runs) > 1:
        if stack or state == 'resume' or len({r.group for r in runs}) != 1:
            raise ValueError('only new runs of one group train as one --seeds task')
        own = ['--algo', run.algo, '--buffer', run.buffer, '--env', run.env,
               '--seeds', *[str(r.seed) for r in runs], '--steps', str(steps),
               '--out', str(run.group_path(out))]
    elif state == 'resume':
        own = ['--resume', path, '--steps', str(steps)]
    else:
        own = ['--algo', run.algo, '--buffer', run.buffer, '--env', run.env,
               '--seed', str(run.seed), '--steps', str(steps), '--out', path]
    if stack and '--no-record' not in extra:
        own += ['--bag', str(run.path(out) / 'bag')]   # the stack's default is per run name
    if threads is not None and not stack and not _passes(extra, '--threads'):
        own += ['--threads', str(threads)]
    return base + own + list(extra) + ['--no-progress']


def _passes(extra: list[str], flag: str) -> bool:
    return any(a == flag or a.startswith(flag + '=') for a in extra)


def task_log(runs, out: Path) -> Path:
    """Where a task's output goes: the run's sweep.log, or the group's for a --seeds task."""
    runs = [runs] if isinstance(runs, Run) else list(runs)
    if len(runs) == 1:
        return runs[0].path(out) / LOG
    return runs[0].group_path(out) / f'sweep-seeds_{"-".join(str(r.seed) for r in runs)}.log'


# --- one task (runs in a Ray worker) ----------------------------------------------------

def execute(argv: list[str], log_path: str, stack: bool) -> dict:
    """Run one training command to completion; its output is appended to ``log_path``."""
    import socket
    log_path = Path(log_path)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    lock, domain = None, None
    if stack:
        domain, lock = acquire_domain(poll=1.0)
        env['ROS_DOMAIN_ID'] = str(domain)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    t0 = time.time()
    try:
        with open(log_path, 'a') as log:
            log.write(f'\n$ {" ".join(argv)}' + (f'  # ROS_DOMAIN_ID={domain}' if stack else '')
                      + '\n')
            log.flush()
            try:
                rc = subprocess.run(argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                                    preexec_fn=die_with_parent).returncode
            except OSError as exc:      # e.g. ros2 not on PATH
                log.write(f'rpe-sweep: cannot start {argv[0]}: {exc}\n')
                rc = 127
    finally:
        if lock is not None:
            lock.close()
    return {'rc': rc, 'seconds': time.time() - t0, 'host': socket.gethostname(),
            'domain': domain, 'log': str(log_path)}


# --- the driver -------------------------------------------------------------------------

def start_ray(address: str | None, num_cpus: int | None):
    """Join ``address``, or start a local Ray whose every socket is on 127.0.0.1."""
    os.environ.setdefault('RAY_USAGE_STATS_ENABLED', '0')   # no usage reports off the machine
    if not address:
        # Ray turns _node_ip_address='127.0.0.1' into the machine's routable address unless
        # multi-machine mode is off (the same switch it uses on macOS and Windows); with it
        # off, the node, its gRPC servers and agents all listen on loopback only.
        os.environ['RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER'] = '0'
    import ray
    if address:
        ray.init(address=address, log_to_driver=False)
        return ray
    ray.init(num_cpus=num_cpus or os.cpu_count(), include_dashboard=False,
             _node_ip_address='127.0.0.1', object_store_memory=100 * 1024 ** 2,
             log_to_driver=False)
    ip = ray.util.get_node_ip_address()
    if ip != '127.0.0.1':
        ray.shutdown()
        raise RuntimeError(f'the local Ray came up on {ip}, not 127.0.0.1 (was ray imported '
                           f'before rpe-sweep set RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0?)')
    return ray


class Progress:
    """The grid as a text table: rows env algo/buffer, columns seeds."""

    def __init__(self, runs: list[Run], out: Path, steps: int, stream=None):
        self.runs, self.out, self.steps = runs, out, steps
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self.state: dict[Run, str] = {}
        self._last = None

    def table(self) -> str:
        groups = list(dict.fromkeys(r.group for r in self.runs))
        seeds = list(dict.fromkeys(r.seed for r in self.runs))
        cell = {}
        for r in self.runs:
            st = self.state.get(r, 'wait')
            if st == 'running':
                st = f'{100 * run_progress(r.path(self.out), self.steps):3.0f}%'
            cell[(r.group, r.seed)] = st
        w = max(len(g) for g in groups)
        lines = [' ' * w + ' | ' + ' '.join(f'{s:>5}' for s in seeds)]
        for g in groups:
            lines.append(f'{g:<{w}} | ' + ' '.join(f'{cell.get((g, s), ""):>5}' for s in seeds))
        counts = {k: sum(1 for v in self.state.values() if v == k)
                  for k in ('done', 'skip', 'running', 'retry', 'FAIL')}
        lines.append(f'{counts["done"] + counts["skip"]}/{len(self.runs)} finished '
                     f'({counts["skip"]} skipped), {counts["running"]} running, '
                     f'{counts["FAIL"]} failed')
        return '\n'.join(lines)

    def show(self, force: bool = False) -> None:
        """Redraw on a terminal; elsewhere (a log file) print only when a state changed."""
        text = self.table()
        states = ''.join(c for c in text if not (c.isdigit() or c == '%'))
        if self.tty:
            self.stream.write('\x1b[H\x1b[2J' + text + '\n')
        elif force or states != self._last:
            self.stream.write(time.strftime('%H:%M:%S rpe-sweep\n') + text + '\n')
        self.stream.flush()
        self._last = states


def write_status(out: Path, runs, state, attempts, results, steps) -> None:
    doc = {'steps': steps, 'runs': [], 'failures': []}
    for r in runs:
        entry = {**dataclasses.asdict(r), 'dir': str(r.path(out)), 'state': state.get(r),
                 'attempts': attempts.get(r, 0), 'result': results.get(r)}
        doc['runs'].append(entry)
        if state.get(r) == 'FAIL':
            doc['failures'].append(entry)
    tmp = out / (STATUS + '.tmp')
    tmp.write_text(json.dumps(doc, indent=2))
    os.replace(tmp, out / STATUS)


def sweep(runs: list[Run], out: Path, steps: int, extra: list[str], *, stack: bool = False,
          address: str | None = None, num_cpus: int | None = None, cpus_per_run: float = 1,
          seeds_per_task: int = 1, retries: int = 1, refresh: float = 2.0,
          stream=None) -> dict:
    """Run the grid; returns {'state': {run: state}, 'failures': [run], 'results': ...}."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    progress = Progress(runs, out, steps, stream)
    state, attempts, results = progress.state, {}, {}
    todo = []
    for r in runs:
        if run_state(r.path(out), steps) == 'done':
            state[r] = 'skip'
        else:
            todo.append(r)
    write_status(out, runs, state, attempts, results, steps)
    threads = max(1, int(cpus_per_run))
    if todo:
        ray = start_ray(address, num_cpus)
        # after ray.init, which installs its own SIGTERM handler (it aborts the driver)
        previous = signal.signal(signal.SIGTERM, _interrupt)
        try:
            task = ray.remote(num_cpus=cpus_per_run, max_retries=0)(execute)
            slots = max(1, int(ray.cluster_resources().get('CPU', 1) // cpus_per_run))
            pending: dict = {}
            queue = list(todo)

            def batchable(r: Run) -> bool:
                return (seeds_per_task > 1 and not stack and seed_batchable(r.algo, r.buffer)
                        and run_state(r.path(out), steps) in ('new', 'restart'))

            def submit(first: Run):
                group = [first]
                if batchable(first):        # more new seeds of its group join it
                    for r in list(queue):
                        if len(group) >= seeds_per_task:
                            break
                        if r.group == first.group and batchable(r):
                            queue.remove(r)
                            group.append(r)
                st = run_state(first.path(out), steps)
                for r in group:
                    attempts[r] = attempts.get(r, 0) + 1
                    if run_state(r.path(out), steps) == 'restart':
                        set_aside(r.path(out), out)
                        st = 'new'
                argv = command(group, out, steps, extra, stack, st, threads=threads)
                pending[task.remote(argv, str(task_log(group, out)), stack)] = group
                for r in group:
                    state[r] = 'running'

            while queue or pending:
                while queue and len(pending) < slots:
                    submit(queue.pop(0))
                progress.show()
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=refresh)
                for ref in ready:
                    group = pending.pop(ref)
                    try:
                        res = ray.get(ref)
                    except Exception as exc:       # the worker itself died
                        res = {'rc': -1, 'error': repr(exc),
                               'log': str(task_log(group, out))}
                    for r in reversed(group):      # a retried group keeps its order
                        results[r] = res
                        if res['rc'] == 0 and run_state(r.path(out), steps) == 'done':
                            state[r] = 'done'
                        elif attempts[r] <= retries:
                            state[r] = 'retry'
                            queue.insert(0, r)
                        else:
                            state[r] = 'FAIL'
                    write_status(out, runs, state, attempts, results, steps)
        except KeyboardInterrupt:
            for r in runs:
                if state.get(r) in ('running', 'retry'):
                    state[r] = 'stopped'
            write_status(out, runs, state, attempts, results, steps)
            raise
        finally:
            signal.signal(signal.SIGTERM, previous)
            ray.shutdown()
    progress.show(force=True)
    write_status(out, runs, state, attempts, results, steps)
    return {'state': dict(state), 'results': results,
            'failures': [r for r in runs if state.get(r) == 'FAIL']}


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog='rpe-sweep', description=__doc__.split('\n')[0], allow_abbrev=False,
        epilog='Any other flag is passed to every rpe-train run unchanged.')
    ap.add_argument('--envs', nargs='+', required=True, help='Gymnasium ids, e.g. Hopper-v4')
    ap.add_argument('--algos', nargs='+', choices=ALGORITHMS, default=['td3'])
    ap.add_argument('--buffers', nargs='+', choices=BUFFERS, required=True)
    ap.add_argument('--seeds', nargs='+', required=True, help='e.g. 0-9, or 0 1 2, or 0-4 7')
    ap.add_argument('--steps', type=int, required=True, help='environment steps per run')
    ap.add_argument('--out', required=True, help='the grid directory')
    ap.add_argument('--num-cpus', type=int, help='CPUs of the local Ray (default: all cores)')
    ap.add_argument('--address', help='join this Ray cluster (HOST:PORT) instead')
    ap.add_argument('--cpus-per-run', type=float, default=1.0,
                    help='CPUs each task reserves; its rpe-train gets as many torch threads')
    ap.add_argument('--seeds-per-task', type=int, default=SEEDS_PER_TASK, metavar='N',
                    help='train up to N new seeds of one group in one process (rpe-train '
                         '--seeds, one batched update; groups that cannot batch run one '
                         f'process per run); default {SEEDS_PER_TASK}; 1: one process per run')
    ap.add_argument('--retries', type=int, default=1, help='extra attempts per failed run')
    ap.add_argument('--stack', action='store_true',
                    help='run each task through the ROS stack (ros2 run rpe_learner_node train), '
                         'each on its own ROS_DOMAIN_ID')
    ap.add_argument('--no-report', action='store_true', help='do not call rpe-report at the end')
    ap.add_argument('--refresh', type=float, default=2.0, help='seconds between table redraws')
    return ap


def check_run_flags(args, extra: list[str]) -> bool:
    """Before any run starts: refuse (one line, True) a flag rpe-train does not take (with
    --stack the stack's own flags pass) or a bad config value; warn when --steps is all
    warm-up."""
    from .train import build_parser as train_parser
    from .train import config_from_args
    own = ['--env', args.envs[0], '--algo', args.algos[0], '--buffer', args.buffers[0],
           '--steps', str(args.steps), '--out', args.out]
    ap = train_parser()
    try:
        with contextlib.redirect_stderr(io.StringIO()):   # rpe-train's line: ours below
            flags = (ap.parse_known_args(extra + own)[0] if args.stack
                     else ap.parse_args(extra + own))
    except UsageError as exc:
        print(f'rpe-sweep: rpe-train does not accept {" ".join(extra)} '
              f'({exc.message.removeprefix("rpe-train: ")})', file=sys.stderr)
        return True
    try:
        config_from_args(flags, prog='rpe-sweep')
    except UsageError:
        return True
    return False


def main(argv=None) -> int:
    args, extra = build_parser().parse_known_args(argv)
    for flag in extra:
        if flag.split('=', 1)[0] in OWN_FLAGS:
            print(f'rpe-sweep: {flag.split("=", 1)[0]} is set per run by rpe-sweep; use '
                  f'--envs/--algos/--buffers/--seeds/--steps/--out', file=sys.stderr)
            return 2
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        print(f'rpe-sweep: {exc}', file=sys.stderr)
        return 2
    if args.steps < 1 or args.retries < 0 or args.cpus_per_run <= 0 \
            or args.seeds_per_task < 1 or (args.num_cpus is not None and args.num_cpus < 1):
        print('rpe-sweep: --steps, --seeds-per-task and --num-cpus must be >= 1, '
              '--retries >= 0, --cpus-per-run > 0', file=sys.stderr)
        return 2
    if check_run_flags(args, extra):
        return 2
    out = Path(args.out)
    runs = grid(args.envs, args.algos, args.buffers, seeds)
    # Ctrl-C or SIGTERM stop the grid cleanly (a background job ignores Ctrl-C: use kill):
    # Ray shuts down, the runs get SIGTERM, and the same command resumes them later.
    try:
        res = sweep(runs, out, args.steps, extra, stack=args.stack, address=args.address,
                    num_cpus=args.num_cpus, cpus_per_run=args.cpus_per_run,
                    seeds_per_task=args.seeds_per_task, retries=args.retries,
                    refresh=args.refresh)
    except KeyboardInterrupt:
        print(f'\nrpe-sweep: interrupted; run the same command again to resume the grid '
              f'(states in {out / STATUS})', file=sys.stderr)
        return 130
    for r in res['failures']:
        print(f'rpe-sweep: FAILED {r.group} seed {r.seed} '
              f'(rc {res["results"].get(r, {}).get("rc")}): see '
              f'{res["results"].get(r, {}).get("log", r.path(out) / LOG)}',
              file=sys.stderr)
    if not args.no_report:
        from .report import report
        try:
            rep = report([out], out / 'report')
        except FileNotFoundError as exc:
            print(f'rpe-sweep: no report: {exc}', file=sys.stderr)
        else:
            print(rep['markdown'])
            print(f'rpe-sweep: report in {out / "report"}')
    return 1 if res['failures'] else 0


if __name__ == '__main__':
    sys.exit(main())
