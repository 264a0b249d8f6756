"""The sweep's driver: the grid's tasks on Ray, retried, resumed and shown as they run.

Ray: without ``address`` a local Ray instance is started with ``num_cpus`` CPUs (all
cores by default), bound to 127.0.0.1, without the dashboard and with usage statistics
off. ``address`` joins an existing cluster (docs/sweeps.md); the grid directory must then
be a path every machine sees (a shared file system). Each task reserves ``cpus_per_run``
CPUs, and its rpe-train gets as many torch threads (``--threads``, unless passed through).
"""
from __future__ import annotations

import os
import signal
from pathlib import Path

from ..training.seeds import seed_batchable
from .progress import Progress, write_status
from .runs import Run, run_state, set_aside
from .tasks import command, execute, task_log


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
