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
