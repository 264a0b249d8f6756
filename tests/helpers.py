"""Small helpers for graph tests."""
from __future__ import annotations

import time


def wait_for(predicate, timeout: float, interval: float = 0.05, what: str = 'condition'):
    """Poll ``predicate`` until it returns a truthy value; fail with ``what`` on timeout."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:.0f}s waiting for {what}')
        time.sleep(interval)


def spin_until(node, predicate, timeout: float, what: str = 'condition'):
    """Spin ``node`` (rclpy) until ``predicate()`` holds."""
    import rclpy

    executor = rclpy.executors.SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout:.0f}s waiting for {what}')
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(node)


def sealed_hopper_transitions(rng, sim_id: str, seq: int, epoch: int, n: int = 5,
                              declared_lost: int = 0) -> bytes:
    """A sealed, serialized Transitions message of ``n`` random Hopper-v5 steps (obs 11,
    act 3), as a sim publishes them."""
    import numpy as np
    from rclpy.serialization import serialize_message
    from rpe_core.transport import wire
    from rpe_core.replay.api import TransitionBatch
    from rpe_interfaces.msg import Transitions

    batch = TransitionBatch(rng.normal(size=(n, 11)).astype(np.float32),
                            rng.uniform(-1, 1, (n, 3)).astype(np.float32),
                            np.zeros(n, np.float32), rng.normal(size=(n, 11)).astype(np.float32),
                            np.zeros(n, np.float32), np.zeros(n, np.float32))
    msg = Transitions()
    wire.fill_transitions(msg, batch, env_id='Hopper-v5', sim_id=sim_id, policy_version=0,
                          episode_id=[0] * n, step_index=list(range(n)), sim_epoch=epoch,
                          seq=seq, declared_lost=declared_lost)
    msg.checksum = 0
    return wire.seal_transitions(serialize_message(msg))
