"""ROS domain ids held by lock files, so that stacks started at the same moment on one
machine (rpe-sweep --stack tasks, graph tests, benches) never share a DDS domain.

A holder keeps an exclusive ``flock`` on ``RPE_DOMAIN_LOCK_DIR/<id>.lock`` (default
``/tmp/rpe-ros-domains-<uid>``) for as long as it uses the domain; the kernel drops the
lock when the file is closed or its process dies, so a crash never leaks a domain.

The directory is this user's own (made 0700; one that is a symbolic link, owned by
someone else, or open to others is refused), and a lock file is opened without following
a link and without truncating it: another local user can neither hold this user's
locks nor make a lock open clobber a file through a planted link.
"""
from __future__ import annotations

import fcntl
import os
import stat
import time
from pathlib import Path

DOMAIN_IDS = range(1, 101)   # valid ROS domain ids with Linux's default port mapping
DEFAULT_LOCK_DIR = '/tmp/rpe-ros-domains-{uid}'


def lock_dir() -> Path:
    return Path(os.environ.get('RPE_DOMAIN_LOCK_DIR',
                               DEFAULT_LOCK_DIR.format(uid=os.geteuid())))


def private_lock_dir() -> Path:
    """``lock_dir()``, made 0700 when missing; RuntimeError when it is not this user's
    own private directory."""
    directory = lock_dir()
    try:
        directory.mkdir(mode=0o700, parents=True)
    except FileExistsError:
        pass
    info = os.lstat(directory)
    if stat.S_ISLNK(info.st_mode) or not stat.S_ISDIR(info.st_mode):
        raise RuntimeError(f'domain lock directory {directory} is not a directory (a link?); '
                           'remove it, or set RPE_DOMAIN_LOCK_DIR')
    if info.st_uid != os.geteuid():
        raise RuntimeError(f'domain lock directory {directory} is owned by uid {info.st_uid}, '
                           'not by this user; set RPE_DOMAIN_LOCK_DIR to a directory of yours')
    if info.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise RuntimeError(f'domain lock directory {directory} has mode '
                           f'{stat.S_IMODE(info.st_mode):04o}: others may use it; '
                           f'chmod 700 {directory}')
    return directory


def acquire_domain(order=DOMAIN_IDS, timeout: float = 600.0, poll: float = 0.5):
    """The first free domain id in ``order`` and the open lock file that holds it (close it
    to release). Waits up to ``timeout`` seconds for one to come free."""
    directory = private_lock_dir()
    deadline = time.monotonic() + timeout
    while True:
        for domain in order:
            path = directory / f'{domain}.lock'
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
            except OSError as exc:   # ELOOP: a link planted where a lock belongs
                raise RuntimeError(f'domain lock {path}: {exc.strerror or exc}') from None
            handle = os.fdopen(fd, 'r+b', buffering=0)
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
