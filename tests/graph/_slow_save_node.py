"""A node whose final save takes a while: run_node's stop path under a second signal."""
import sys
import time
from pathlib import Path

from rclpy.node import Node

from rpe_graph import graph


class SlowSave(Node):
    def __init__(self):
        super().__init__('slow_save')
        self.create_timer(0.05, lambda: None)
        print('spinning', flush=True)


def save(node) -> None:
    marker = Path(sys.argv[1])
    marker.with_suffix('.started').write_text('')
    time.sleep(1.5)           # a second SIGINT lands here
    marker.write_text('saved')


if __name__ == '__main__':
    sys.exit(graph.run_node('slow_save', SlowSave, on_exit=save, args=sys.argv[:1]))
