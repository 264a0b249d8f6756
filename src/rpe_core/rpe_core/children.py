"""Child processes that never outlive the command that started them."""
from __future__ import annotations

import signal


def die_with_parent() -> None:
    """In a child (``preexec_fn``): get SIGTERM when the parent dies, even by SIGKILL
    (Linux), so no worker outlives the command that started it; and take SIGINT and
    SIGTERM as a fresh process would, since an ignored or blocked signal survives exec
    (a Ray worker, or a shell's background job, would leave the child deaf to its stop)."""
    signal.pthread_sigmask(signal.SIG_SETMASK, [])
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    try:
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass
