"""A robot for the sequence-matched lockstep test: its state is the sum of the commands
it received. It publishes Float64MultiArray [sum, count] on /sum/state with the command's
layout.data_offset echoed, once per command (and once per reset); Trigger on /sum/reset.
Every command's answer is also published a second time 50 ms later with a stale offset
(data_offset + 1000), which a sequence-matched client must not take for an answer.
``--first-reset-late S``: the first reset is answered only after S seconds (a client that
waits less takes it for a dropped answer)."""
import sys
import time

import rclpy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger


def main():
    late = float(sys.argv[sys.argv.index('--first-reset-late') + 1]) \
        if '--first-reset-late' in sys.argv else 0.0
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('sum_robot')
    pub = node.create_publisher(Float64MultiArray, '/sum/state', 10)
    state = {'sum': 0.0, 'count': 0, 'resets': 0}

    def publish(offset):
        msg = Float64MultiArray(data=[state['sum'], float(state['count'])])
        msg.layout.data_offset = offset
        pub.publish(msg)

    def on_command(msg):
        publish((msg.layout.data_offset + 1000) % 2**32)      # a stray, out of sequence
        state['sum'] += msg.data[0]
        state['count'] += 1
        publish(msg.layout.data_offset)

    def on_reset(request, response):
        state['resets'] += 1
        if state['resets'] == 1:
            time.sleep(late)
        state['sum'], state['count'] = 0.0, 0
        publish(0)
        response.success = True
        return response

    node.create_subscription(Float64MultiArray, '/sum/cmd', on_command, 10)
    node.create_service(Trigger, '/sum/reset', on_reset)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


if __name__ == '__main__':
    main()
