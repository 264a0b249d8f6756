"""What every rpe-ros node does the same way: say what it waits for, ignore another
run's messages, and build its diagnostics."""
from __future__ import annotations

import time


class Waiting:
    """What a node waits for right now ('' = nothing), for its stats' ``waiting_for``;
    a wait that lasts over ``warn_after`` seconds is logged (throttled), naming what is
    awaited. The clock restarts when the kind of wait (the text before its first ':')
    changes."""

    def __init__(self, logger, warn_after: float, throttle: float = 10.0):
        self.logger = logger
        self.warn_after = float(warn_after)
        self.throttle = float(throttle)
        self.what = ''
        self.since: float | None = None

    def update(self, what: str, quiet: bool = False) -> bool:
        """Record ``what`` is awaited (``quiet``: routine, never warned about); True when
        nothing is."""
        if not what:
            self.what, self.since = '', None
            return True
        now = time.monotonic()
        if self.since is None or what.split(':')[0] != self.what.split(':')[0]:
            self.since = now
        self.what = what
        if not quiet and now - self.since > self.warn_after:
            self.logger.warning(f'waiting for {what} ({now - self.since:.0f} s)',
                                throttle_duration_sec=self.throttle)
        return False

    def for_service(self, client, what: str) -> bool:
        """True when ``client``'s service answers; else records that the node waits for
        it (``what`` names it and why)."""
        if client.service_is_ready():
            return True
        self.update(what)
        return False


def foreign_run(run_id: str, this_run: str) -> str | None:
    """Why a message stamped ``run_id`` is not this run's (a namespace or domain shared by
    mistake), in one line; None when it is this run's or this node takes every run's
    (``this_run`` '')."""
    if not this_run or run_id == this_run:
        return None
    return f'run_id {run_id[:64]!r}, this run is {this_run!r}'


def diagnostic_status(name: str, hardware_id: str, level, message: str, values: dict):
    """A ``diagnostic_msgs/DiagnosticStatus`` with ``values`` as KeyValue strings, in order.
    ``level``: ``DiagnosticStatus.OK``, ``WARN``, ``ERROR`` or ``STALE``."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    return DiagnosticStatus(level=level, name=name, hardware_id=hardware_id, message=message,
                            values=[KeyValue(key=str(k), value=str(v))
                                    for k, v in values.items()])


def diagnostic_array(stamp, *statuses):
    """A ``diagnostic_msgs/DiagnosticArray`` of ``statuses``, stamped ``stamp``."""
    from diagnostic_msgs.msg import DiagnosticArray

    array = DiagnosticArray(status=list(statuses))
    array.header.stamp = stamp
    return array
