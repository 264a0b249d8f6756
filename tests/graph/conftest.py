"""Fixtures for tests of the training graph: real nodes, real processes, real DDS."""
from __future__ import annotations

import pytest

# Small, fast settings: the graph's behaviour, not learning quality, is under test.
SMALL = {'agent.batch_size': 64, 'agent.hidden': '[64, 64]'}


@pytest.fixture
def listener(ros_context):
    """An rclpy node in the test process that records the latest message per topic."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from rpe_graph import graph

    class Listener:
        def __init__(self):
            self.node = rclpy.create_node('test_listener', context=ros_context)
            self.executor = SingleThreadedExecutor(context=ros_context)
            self.executor.add_node(self.node)
            self.latest: dict[str, object] = {}
            self.history: dict[str, list] = {}

        def watch(self, msg_type, topic, qos=graph.STATS_QOS):
            def cb(msg, topic=topic):
                self.latest[topic] = msg
                self.history.setdefault(topic, []).append(msg)
            self.node.create_subscription(msg_type, topic, cb, qos)

        def spin_until(self, predicate, timeout, what):
            import time
            deadline = time.monotonic() + timeout
            while not predicate():
                if time.monotonic() > deadline:
                    raise AssertionError(f'timed out after {timeout:.0f}s waiting for {what}; '
                                         f'latest: { {k: _short(v) for k, v in self.latest.items()} }')
                self.executor.spin_once(timeout_sec=0.05)

        def spin_for(self, seconds):
            import time
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.05)

    def _short(msg):
        fields = ('inserts', 'size', 'updates', 'batches_served', 'rejected_transitions',
                  'env_steps', 'rejected_requests')
        return {f: getattr(msg, f) for f in fields if hasattr(msg, f)}

    listener = Listener()
    yield listener
    listener.executor.shutdown()
    listener.node.destroy_node()
