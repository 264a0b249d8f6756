"""One run of the stack: write config.yaml, start the children, follow the run through
the monitor (progress bar, train.csv, supervision, watchdog) until its last step and
evaluation, Ctrl-C or a reason to stop; then stop the children and write summary.json."""
from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rpe_core.disk import EXIT_DISK_ERROR, DiskError, is_disk_error
from rpe_core.envs import (EVAL_SEED_OFFSET, ROS_ENV_PREFIX, env_options, eval_mode,
                           get_env_spec)
from rpe_core.provenance import provenance
from rpe_core.training.rng import default_threads
from rpe_core.training.run_dir import (LOG_EVERY, REPLAY_FILE, STACK_MODE, RunDir,
                                      safety_totals, train_columns)
from rpe_graph import graph

from .monitor import Monitor, log_train_row
from .names import NameWatch, check_namespace_free
from .nodes import run_identity, sim_restarts_allowed
from .summary import read_summary, saved_inserts, say_losses, stack_summary
from .supervisor import Stack
from .watchdog import EXIT_STALLED, Watchdog


_STOP_REQUESTED = threading.Event()


def _interrupt(signum, frame):
    _STOP_REQUESTED.set()
    raise KeyboardInterrupt


def _spin_once(executor, timeout: float) -> None:
    """One executor turn. A Ctrl-C that lands while rclpy converts a taken message to
    Python leaves it as pybind11's RuntimeError ("Unable to convert call argument"), and
    one raised inside a callback can be swallowed: both still stop the run."""
    try:
        executor.spin_once(timeout_sec=timeout)
    except RuntimeError:
        if _STOP_REQUESTED.is_set():
            raise KeyboardInterrupt from None
        raise
    if _STOP_REQUESTED.is_set():
        raise KeyboardInterrupt


def monitor_auth(args, out: Path, run_id: str):
    """The monitor's Authenticator: it checks what the run's nodes sign (none with
    --no-key)."""
    from rpe_core.transport import auth

    if getattr(args, 'no_key', False):
        return None
    return auth.Authenticator(auth.load_key(out / auth.KEY_FILE), run_id, 'train_monitor')


def run_stack(args, config, out: Path, resume: bool) -> int:
    # fails early and clearly on a bad env id, package, kwarg or wrapper
    spec = get_env_spec(config.env, **env_options(config))
    resume_steps = None
    previous = {}
    if resume:
        with open(out / RunDir.CONFIG) as fh:
            previous = (yaml.safe_load(fh) or {}).get('meta') or {}
        resume_steps = saved_inserts(out, previous.get('bag'), (spec.obs_dim, spec.act_dim))
        if resume_steps is None:
            raise ValueError(f'{out}: no checkpoints/{REPLAY_FILE} to resume from')
    namespace, run_id, bag = run_identity(args, out, previous, resume)
    check_namespace_free(namespace)
    # a ros: robot's safety counters are train.csv columns too
    has_safety = config.env.startswith(ROS_ENV_PREFIX)
    run = RunDir(out, resume_step=resume_steps, train_columns=train_columns(has_safety))
    resolved = config.to_dict()
    resolved['meta'] = {'mode': STACK_MODE, 'env_spec': spec.to_dict(),
                        'eval_seed': config.seed + EVAL_SEED_OFFSET,
                        'stack': {k: getattr(args, k) for k in (
                            'sims', 'requests_in_flight', 'policy_period',
                            'transitions_per_message', 'error_buffer')},
                        'namespace': namespace, 'run_id': run_id,
                        'bag': str(bag) if bag else None,
                        'ros_domain_id': os.environ.get('ROS_DOMAIN_ID', '0'),
                        'provenance': provenance(
                            args.threads if args.threads is not None
                            else default_threads() or 'auto', None)}
    run.write_config(resolved)
    stack = Stack(args, config, out, namespace, run_id, bag, spec,
                  restart_sims=sim_restarts_allowed(config))
    # Counts of the run's earlier sessions (a resumed run) add up with this one's; the
    # replay's own counters travel in its snapshot.
    before = read_summary(out) if resume else {}
    print(f'train: run {run_id} in namespace {namespace} (ROS_DOMAIN_ID='
          f'{os.environ.get("ROS_DOMAIN_ID", "0")})' + (f', bag {bag}' if bag else ''),
          file=sys.stderr)
    # Ctrl-C and SIGTERM stop the stack cleanly. Installed explicitly: a process started
    # in the background by a shell inherits an *ignored* SIGINT.
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    # A resumed run counts its episodes on from its last train.csv row.
    rows = run.train_rows()
    episodes = rows[-1].get('episodes', float('nan')) if rows else float('nan')
    monitor = Monitor(run, args.sims, namespace,
                      episodes=int(episodes) if math.isfinite(episodes) else 0,
                      eval_mode=eval_mode(spec.single_instance), spec=spec, run_id=run_id,
                      auth=monitor_auth(args, out, run_id),
                      safety_before=safety_totals(rows) if has_safety else None)
    stack.on_start = monitor.process_started
    executor = SingleThreadedExecutor()
    executor.add_node(monitor)
    bar = None
    if not args.no_progress and sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=config.steps, unit='step', dynamic_ncols=True,
                   desc=f'{config.algo}/{config.buffer} {config.env}')
    status, t0 = 0, time.monotonic()
    next_log = LOG_EVERY
    final_eval_step = config.steps if args.sims == 1 else None
    watchdog = Watchdog(args.stall_timeout, args.stall_exit)
    reason = None
    names = NameWatch(namespace)
    try:
        stack.launch(resume_steps)
        while True:
            _spin_once(executor, 0.25)
            steps = monitor.inserts
            if bar is not None:
                bar.n = min(steps, config.steps)
                r, l_ = monitor.replay, monitor.learner
                parts = []
                if l_ is not None:
                    parts.append(f'upd/s {l_.updates_per_s:.0f}')
                if r is not None:
                    parts.append(f'ratio {r.sample_insert_ratio:.3f}')
                if monitor.last_eval:
                    parts.append(f'eval {monitor.last_eval[1]:.1f}@{monitor.last_eval[0]}')
                bar.set_postfix_str(' '.join(parts), refresh=False)
                bar.refresh()
            if steps >= next_log and monitor.learner is not None:
                log_train_row(run, monitor, steps, t0, resume_steps or 0)
                next_log = (steps // LOG_EVERY + 1) * LOG_EVERY
            stack.kill_hung(monitor.heard, monitor.diagnosis)
            reason = stack.supervise(lambda: graph.nodes_in_namespace(monitor, namespace)) \
                or names.check(monitor) or monitor.spec_problem
            if reason:
                print(f'\ntrain: ERROR: {reason}', file=sys.stderr)
                status = EXIT_DISK_ERROR if stack.gave_up_code == EXIT_DISK_ERROR else 1
                break
            done_steps = steps >= config.steps
            if done_steps and (final_eval_step is None or (
                    monitor.evaluations and monitor.evaluations[-1].env_steps >= final_eval_step)):
                break
            reason = watchdog.check(monitor.progress(),
                                    lambda: monitor.diagnosis(stack.children))
            if reason:
                print(f'\ntrain: ERROR: {reason}', file=sys.stderr)
                status = EXIT_STALLED
                break
        if status == 0:
            _let_the_learner_finish(executor, monitor, args.requests_in_flight)
    except KeyboardInterrupt:
        print('\ntrain: interrupted; stopping the stack (the learner checkpoints)',
              file=sys.stderr)
        status = 130
    except OSError as exc:   # train's own files: train.csv, eval.csv
        if not is_disk_error(exc):
            raise
        reason = DiskError.of(exc).line()
        print(f'\ntrain: ERROR: {reason}', file=sys.stderr)
        status = EXIT_DISK_ERROR
    finally:
        if bar is not None:
            bar.close()
        # A child whose final save failed fails the run, said once per child.
        for failure in stack.stop():
            print(f'train: ERROR: {failure}', file=sys.stderr)
            if status == 0 or status == 130:
                status = EXIT_DISK_ERROR if 'disk error' in failure else 1
            reason = reason or failure
        try:
            if monitor.learner is not None and monitor.inserts >= next_log - LOG_EVERY \
                    and monitor.inserts % LOG_EVERY and status != EXIT_DISK_ERROR:
                log_train_row(run, monitor, monitor.inserts, t0, resume_steps or 0)
        except OSError as exc:
            if not is_disk_error(exc):
                raise
            reason = reason or DiskError.of(exc).line()
            print(f'train: ERROR: {DiskError.of(exc).line()}', file=sys.stderr)
            status = EXIT_DISK_ERROR
        summary = stack_summary(monitor, stack, before, status != 0, reason,
                                time.monotonic() - t0, namespace, run_id)
        try:
            run.write_summary(summary)
        except OSError as exc:
            if not is_disk_error(exc):
                raise
            print(f'train: ERROR: {DiskError.of(exc).line()}', file=sys.stderr)
            status = EXIT_DISK_ERROR
        run.close()
        monitor.destroy_node()
        rclpy.try_shutdown()
    say_losses(summary)
    if status == 0:
        print(f'train: {config.algo}/{config.buffer} on {config.env}: {summary["steps"]} steps, '
              f'{summary["updates"]} updates, {summary["evaluations"]} evaluations, final '
              f'return {summary["final_return_mean"]} -> {out}')
    return status



def _let_the_learner_finish(executor, monitor, in_flight: int, timeout: float = 10.0) -> None:
    """Before stopping: let the learner train on the batches the replay has served (but
    for those in flight), so the summary counts every update of the run."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        r, l_ = monitor.replay, monitor.learner
        if r is not None and l_ is not None and \
                int(l_.updates) >= int(r.batches_served) - in_flight:
            return
        _spin_once(executor, 0.1)
