"""ROS domain ids held by lock files, so that stacks started at the same moment on one
machine (rpe-sweep --stack tasks, graph tests, benches) never share a DDS domain.

A holder keeps an exclusive ``flock`` on ``RPE_DOMAIN_LOCK_DIR/<id>.lock`` (default
/tmp/rpe-ros-domains) for as long as it uses the domain; the kernel drops the lock when the
file is closed or its process dies, so a crash never leaks a domain.
"""
from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

DOMAIN_IDS = range(1, 101)   # valid ROS domain ids with Linux's default port mapping
DEFAULT_LOCK_DIR = '/tmp/rpe-ros-domains'


def lock_dir() -> Path:
    return Path(os.environ.get('RPE_DOMAIN_LOCK_DIR', DEFAULT_LOCK_DIR))


def acquire_domain(order=DOMAIN_IDS, timeout: float = 600.0, poll: float = 0.5):
    """The first free domain id in ``order`` and the open lock file that holds it (close it
    to release). Waits up to ``timeout`` seconds for one to come free."""
    directory = lock_dir()
    directory.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + timeout
    while True:
        for domain in order:
            handle = open(directory / f'{domain}.lock', 'w')
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            return domain, handle
        if time.monotonic() > deadline:
            raise RuntimeError(f'no free ROS domain id in {order[0]}..{order[-1]} '
                               f'(locks in {directory})')
        time.sleep(poll)


_HELD: list = []   # (id, lock file) of process_domain()


def process_domain() -> int:
    """One domain id for the whole process (a bench), acquired on first use and held until
    the process exits."""
    if not _HELD:
        _HELD.extend(acquire_domain())
    return _HELD[0]
