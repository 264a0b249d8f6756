"""The child processes of a run: started, restarted with backoff when they crash, killed
when hung, and stopped in order with their final saves."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix
from rpe_core.children import die_with_parent
from rpe_core.disk import EXIT_DISK_ERROR
from rpe_core.transport import auth
from rpe_graph import graph, one_name

from .nodes import NodeSpec, bag_part, stack_nodes

STOP_S = 15.0   # s a child has for its final save after SIGINT


def executable(package: str, name: str) -> str:
    """Path of an ament package's executable, as ``ros2 run`` resolves it."""
    try:
        path = Path(get_package_prefix(package)) / 'lib' / package / name
    except PackageNotFoundError:
        raise SystemExit(f'train: package {package!r} not found; did you run scripts/setup '
                         'and source the workspace (scripts/with-env)?')
    if not os.access(path, os.X_OK):
        raise SystemExit(f'train: executable {path} not found')
    return str(path)


def ros_args(node_name: str, params: dict) -> list[str]:
    args = ['--ros-args', '-r', f'__node:={node_name}']
    for key, value in params.items():
        if value is None:   # not given: the node's own default
            continue
        if isinstance(value, bool):
            value = 'true' if value else 'false'
        elif isinstance(value, str):
            # rcl parses values as YAML: quote strings so '{...}' or 'true' stay strings.
            value = "'" + value.replace("'", "''") + "'"
        args += ['-p', f'{key}:={value}']
    return args


def child_environment(name: str = '') -> dict:
    """A child's environment: the launcher's, unbuffered, without ``$RPE_RUN_KEY_FILE``
    (each child is told its key file, or ``none``, as its ``key_file`` parameter: a
    variable left in the shell must not key a ``--no-key`` child, or another run's).
    Every child but the learner runs one torch thread (its learner parameters say how
    many the learner takes)."""
    env = {**os.environ, 'PYTHONUNBUFFERED': '1'}
    env.pop(auth.KEY_ENV, None)
    if name != 'learner':
        env['OMP_NUM_THREADS'] = '1'
    return env


class Stack:
    """The child processes of a run, started, restarted and stopped as one."""

    def __init__(self, args, config, out: Path, namespace: str, run_id: str, bag: Path | None,
                 spec=None, restart_sims: bool = True):
        self.args, self.config, self.out = args, config, out
        self.restart_sims = restart_sims   # False: a real robot's sim is never restarted
        self.spec = spec        # the env's EnvSpec: the replay is sized from it
        self.namespace, self.run_id, self.bag = namespace, run_id, bag
        self.logs = out / 'logs'
        self.logs.mkdir(parents=True, exist_ok=True)
        self.children: dict[str, subprocess.Popen] = {}
        self.commands: dict[str, callable] = {}
        self.restarts: dict[str, int] = {}
        self.crashed_at: dict[str, list[float]] = {}   # per child, within --restart-window
        self.restart_at: dict[str, float] = {}
        self.started_at: dict[str, float] = {}
        self.bag_parts: list[Path] = []
        self.on_start = None      # called with a child's name before it (re)starts
        self.gave_up = None       # the child whose exit stopped the run (said once)
        self.gave_up_code = None

    def bag_dirs(self) -> list[Path]:
        """The run's bag parts on disk, in order."""
        if self.bag is None:
            return []
        out, k = [], 0
        while bag_part(self.bag, k).exists():
            out.append(bag_part(self.bag, k))
            k += 1
        return out

    def start(self, name: str) -> None:
        if self.on_start is not None:
            self.on_start(name)
        log = open(self.logs / f'{name}.log', 'ab')
        # Own session: Ctrl-C reaches the launcher only, which then stops children in order.
        proc = subprocess.Popen(self.commands[name](), stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True,
                                preexec_fn=die_with_parent,
                                env=child_environment(name))
        self.children[name] = proc
        self.started_at[name] = time.monotonic()

    def _command(self, name: str, resume_steps: int | None) -> list[str]:
        """The child's argv from the stack's description (``stack_nodes``), as it is now:
        restarts so far, bag parts on disk."""
        node: NodeSpec = next(n for n in stack_nodes(
            self.config, self.args, self.out, self.run_id, self.bag, resume_steps,
            self.restarts, spec=self.spec) if n.name == name)
        return [executable(node.package, node.executable)] + ros_args(
            node.name, node.parameters) + ['-r', f'__ns:={self.namespace}']

    def launch(self, resume_steps: int | None) -> None:
        for node in stack_nodes(self.config, self.args, self.out, self.run_id, self.bag,
                                resume_steps, spec=self.spec):
            self.commands[node.name] = (lambda name=node.name: self._command(name, resume_steps))
        for name in self.commands:
            self.start(name)

    def kill_hung(self, heard: dict, diagnosis) -> None:
        """Kill (SIGKILL) each live child whose heartbeat, ``heard[name]`` (the monotonic
        time of its last statistics), was heard from this process and then not for
        ``--hang-timeout`` s: ``supervise`` restarts it as a crashed one. ``diagnosis(
        names)``: the watchdog's line for it, printed first."""
        timeout = self.args.hang_timeout
        if timeout <= 0:
            return
        now = time.monotonic()
        for name, proc in self.children.items():
            last = heard.get(name)
            if name in self.restart_at or proc.poll() is not None or last is None or \
                    last < self.started_at.get(name, now) or now - last < timeout:
                continue
            print(f'train: ERROR: child {name!r} (pid {proc.pid}) is alive but hung: no '
                  f'statistics for {now - last:.0f} s (--hang-timeout {timeout:g}); '
                  f'{diagnosis([name])}; killing it to restart it', file=sys.stderr)
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()

    def supervise(self, on_graph=None) -> str | None:
        """Restart crashed children (with backoff); returns a reason to give up, if any.
        ``on_graph()``: the node names in the run's namespace; a child is restarted only
        once its previous process has left it (or after ``one_name.LEAVE_S``), so the new
        one does not take it for another process with its name. The restart budget,
        ``--max-restarts``, counts the crashes within the last ``--restart-window`` s."""
        now = time.monotonic()
        for name, proc in self.children.items():
            if name in self.restart_at:
                if now >= self.restart_at[name] and on_graph is not None and \
                        name in on_graph() and now < self.restart_at[name] + one_name.LEAVE_S:
                    continue   # a killed process' participant: wait until it has left
                if now >= self.restart_at[name]:
                    del self.restart_at[name]
                    self.start(name)
                    print(f'train: restarted {name!r} (restart {len(self.crashed_at[name])} '
                          f'of {self.args.max_restarts} within '
                          f'{self.args.restart_window:g} s)',
                          file=sys.stderr)
                continue
            code = proc.poll()
            if code is None:
                continue
            log = self.logs / f'{name}.log'
            window = self.args.restart_window
            recent = [t for t in self.crashed_at.get(name, []) if now - t < window] + [now]
            if code in (2, EXIT_DISK_ERROR, graph.EXIT_DIVERGED) or \
                    len(recent) > self.args.max_restarts:
                self.gave_up, self.gave_up_code = name, code   # said here, not again at stop
            if code == 2:
                return f'{name!r} exited 2 (a bad parameter); see {log}'
            if code == EXIT_DISK_ERROR:
                return f'{name!r} stopped on a disk error: {last_error(log)} (see {log})'
            if name.startswith('sim') and not self.restart_sims:
                self.gave_up, self.gave_up_code = name, code
                return (f'{name!r} exited with code {code}; it drives a real robot (a ros: env '
                        f'in period mode), so train does not restart it on its own (safety: '
                        f'restart: true in the robot YAML allows it); see {log}')
            if code == graph.EXIT_DIVERGED:
                return (f'{name!r} diverged (a non-finite loss or weight; nothing non-finite '
                        f'was published or checkpointed); see {log}')
            self.crashed_at[name] = recent
            if len(recent) > self.args.max_restarts:
                return (f'{name!r} crashed {len(recent)} times within {window:g} s (exit code '
                        f'{code}); giving up after {self.args.max_restarts} restarts; see '
                        f'{log}')
            self.restarts[name] = self.restarts.get(name, 0) + 1
            delay = min(2.0 ** (len(recent) - 1), 30.0)
            self.restart_at[name] = now + delay
            print(f'train: ERROR: child {name!r} exited with code {code}; restarting in '
                  f'{delay:.0f} s (see {log})', file=sys.stderr)
        return None

    def stop(self) -> list[str]:
        """Stop every child and wait for its final save (checkpoint, snapshot, bag);
        returns one line per child whose last process failed (a non-zero exit, or killed
        after ``STOP_S``): its final save may be missing."""
        failures = []
        # Producers first, recorder last so it records everything that was sent.
        for group in ('sim', 'learner', 'replay', 'recorder'):
            procs = [(n, p) for n, p in self.children.items() if n.startswith(group)]
            for _, proc in procs:
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGINT)
            deadline = time.monotonic() + STOP_S
            for name, proc in procs:
                log = self.logs / f'{name}.log'
                try:
                    code = proc.wait(max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                    failures.append(f'{name!r} did not stop within {STOP_S:.0f} s and was '
                                    f'killed: its final save may be missing (see {log})')
                    continue
                # -SIGINT: a child stopped by the signal before its handlers were set up
                if code in (0, -signal.SIGINT) or name in self.restart_at or \
                        name == self.gave_up:
                    continue
                what = ('a disk error' if code == EXIT_DISK_ERROR
                        else f'exit code {code}')
                failures.append(f'{name!r} failed ({what}): {last_error(log)} (see {log})')
        return failures



def last_error(log: Path) -> str:
    """The last ERROR line of a child's log (what it said when it failed)."""
    try:
        with open(log, 'rb') as fh:
            fh.seek(max(0, os.path.getsize(log) - 65536))
            lines = fh.read().decode('utf8', 'replace').splitlines()
    except OSError:
        return ''
    found = [ln.strip() for ln in lines if 'ERROR' in ln]
    if found:
        return found[-1]
    # An uncaught exception: its traceback ends with the exception's line.
    starts = [i for i, ln in enumerate(lines) if ln.startswith('Traceback (most recent call')]
    if starts:
        tail = [ln.strip() for ln in lines[starts[-1] + 1:]
                if ln.strip() and not ln.startswith((' ', '\t'))]
        if tail:
            return f'uncaught {tail[0]}'
    return 'no ERROR line in its log (is the log on the full disk?)'


# Node names on one host are usually seen within 0.5 s, but one missed announcement costs a
# 3 s announcement period (measured: up to 3.0 s); a participant killed with SIGKILL stays
