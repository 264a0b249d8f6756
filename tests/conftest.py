"""Shared fixtures: graph hygiene for tests that start real nodes over real DDS.

Every test that touches ROS gets its own ROS_DOMAIN_ID (so parallel or repeated runs
never cross-talk) and localhost-only discovery. Processes started with ``spawn`` are
stopped (SIGINT, then SIGKILL) when the test ends, and their output is kept in a log
file that failing assertions can print.
"""
from __future__ import annotations

import itertools
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'tests'))

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
# rpe-train defaults to one torch thread per core; on a shared machine many concurrent
# test processes each spinning several OpenMP threads slow each other down badly, so the
# suite runs one thread per process (tests that need the default pass their own value).
os.environ.setdefault('OMP_NUM_THREADS', '1')

# A test holds its domain's lock (rpe_core.domains) for as long as it runs, so pytest
# sessions running at the same moment on one machine never share a domain.
_DOMAIN_ORDER = random.Random(os.getpid() ^ int(time.time())).sample(range(1, 101), 100)


def acquire_domain() -> tuple[int, object]:
    """A free ROS domain id and the open lock file that holds it (close it to release)."""
    from rpe_core.domains import acquire_domain as acquire

    domain, handle = acquire(_DOMAIN_ORDER, timeout=300)
    _DOMAIN_ORDER.remove(domain)
    _DOMAIN_ORDER.append(domain)   # the next test takes another one first
    return domain, handle


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    domain, lock = acquire_domain()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    yield domain
    lock.close()


@pytest.fixture
def ros_context(ros_domain):
    """An initialised rclpy context on the test's own domain (in this process)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    context.try_shutdown()


class Process:
    def __init__(self, popen: subprocess.Popen, log_path: pathlib.Path):
        self.popen = popen
        self.log_path = log_path

    def log(self) -> str:
        return self.log_path.read_text(errors='replace') if self.log_path.exists() else ''

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, sig=signal.SIGINT, timeout: float = 10.0) -> int:
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(5)
        return self.popen.returncode


@pytest.fixture
def spawn(ros_domain, tmp_path):
    """Start a command in its own process group on the test's domain; stopped at teardown."""
    started: list[Process] = []
    counter = itertools.count()

    def _spawn(cmd: list[str], env: dict | None = None, name: str | None = None) -> Process:
        log_path = tmp_path / f'{name or pathlib.Path(cmd[0]).name}-{next(counter)}.log'
        full_env = dict(os.environ)
        full_env.update(env or {})
        full_env['PYTHONUNBUFFERED'] = '1'
        with open(log_path, 'wb') as log:
            popen = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=full_env,
                                     cwd=str(REPO), start_new_session=True)
        proc = Process(popen, log_path)
        started.append(proc)
        return proc

    yield _spawn
    for proc in reversed(started):
        proc.stop()
