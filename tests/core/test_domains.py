"""rpe_core.domains: domain locks in this user's own directory, opened safely."""
from __future__ import annotations

import os
import stat

import pytest

from rpe_core import domains


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    path = tmp_path / 'locks'
    monkeypatch.setenv('RPE_DOMAIN_LOCK_DIR', str(path))
    return path


def test_the_default_directory_is_per_user(monkeypatch):
    monkeypatch.delenv('RPE_DOMAIN_LOCK_DIR', raising=False)
    assert domains.lock_dir().name == f'rpe-ros-domains-{os.geteuid()}'


def test_locks_live_in_a_private_directory_and_are_never_truncated(lock_dir):
    lock_dir.mkdir(mode=0o700)
    (lock_dir / '1.lock').write_text('kept')
    domain, handle = domains.acquire_domain(order=[1, 2], timeout=0)
    try:
        assert domain == 1
        assert (lock_dir / '1.lock').read_text() == 'kept'     # opened, not truncated
        other, second = domains.acquire_domain(order=[1, 2], timeout=0)
        assert other == 2
        assert stat.S_IMODE(os.stat(lock_dir / '2.lock').st_mode) & 0o077 == 0
        second.close()
    finally:
        handle.close()


def test_a_new_directory_is_made_0700(lock_dir):
    _, handle = domains.acquire_domain(order=[5], timeout=0)
    handle.close()
    assert stat.S_IMODE(os.stat(lock_dir).st_mode) == 0o700


def test_a_shared_linked_or_foreign_directory_is_refused(lock_dir, tmp_path, monkeypatch):
    lock_dir.mkdir(mode=0o700)
    os.chmod(lock_dir, 0o777)
    with pytest.raises(RuntimeError, match='others may use it'):
        domains.acquire_domain(order=[1], timeout=0)
    os.chmod(lock_dir, 0o700)
    monkeypatch.setattr(domains.os, 'geteuid', lambda: os.getuid() + 1)
    with pytest.raises(RuntimeError, match='owned by uid'):
        domains.acquire_domain(order=[1], timeout=0)
    monkeypatch.undo()
    link = tmp_path / 'link'
    link.symlink_to(lock_dir)
    monkeypatch.setenv('RPE_DOMAIN_LOCK_DIR', str(link))
    with pytest.raises(RuntimeError, match='not a directory'):
        domains.acquire_domain(order=[1], timeout=0)


def test_a_lock_planted_as_a_link_opens_nothing_through_it(lock_dir, tmp_path):
    lock_dir.mkdir(mode=0o700)
    victim = tmp_path / 'victim'
    victim.write_text('precious')
    (lock_dir / '1.lock').symlink_to(victim)
    with pytest.raises(RuntimeError, match='domain lock'):
        domains.acquire_domain(order=[1], timeout=0)
    assert victim.read_text() == 'precious'
