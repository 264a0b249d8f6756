"""Test helper (not a test): publish every _messages.BUILDERS message at 10 Hz."""
import os
import sys

import rclpy
from rclpy.executors import ExternalShutdownException

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _messages  # noqa: E402


def main() -> int:
    rclpy.init()
    node = rclpy.create_node('roundtrip_publisher')
    built = {name: build() for name, build in _messages.BUILDERS.items()}
    pubs = {name: node.create_publisher(type(msg), _messages.topic(name), 10)
            for name, msg in built.items()}

    def tick():
        try:
            for name, msg in built.items():
                pubs[name].publish(msg)
        except Exception:
            if rclpy.ok():
                raise

    node.create_timer(0.1, tick)
    print('publisher ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == '__main__':
    sys.exit(main())
