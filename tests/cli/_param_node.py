"""Test helper (not a test): a node with one parameter of every type, for `ros2 param`.

    python _param_node.py [--ros-args ...]

Prints ``param node ready {json of its parameter values}`` once its services are up.
"""
import contextlib
import json
import sys

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException

PARAMETERS = {
    'bool_param': True,
    'int_param': 42,
    'double_param': 1.23,
    'str_param': 'Hello World',
    'bool_array_param': [False, False, True],
    'int_array_param': [1, 2, 3],
    'double_array_param': [3.125, 6.25, 12.5],
    'str_array_param': ['foo', 'bar', 'baz'],
    'foo.str_param': 'foo',
    'foo.bar.str_param': 'foobar',
}
DESCRIPTORS = {
    'int_param': ParameterDescriptor(
        description='An integer in [0, 100] in steps of 2',
        integer_range=[IntegerRange(from_value=0, to_value=100, step=2)]),
    'double_param': ParameterDescriptor(
        description='A read-only double', read_only=True,
        floating_point_range=[FloatingPointRange(from_value=0.0, to_value=10.0)]),
    'str_param': ParameterDescriptor(description='A greeting',
                                     additional_constraints='one of: Hello World, Hi'),
}


def main() -> None:
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('param_node', namespace='/cli')
    for name, default in PARAMETERS.items():
        node.declare_parameter(name, default, DESCRIPTORS.get(name, ParameterDescriptor()))
    values = {p.name: p.value for p in node.get_parameters(list(PARAMETERS))}
    print('param node ready ' + json.dumps(values, sort_keys=True), flush=True)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        rclpy.spin(node)


if __name__ == '__main__':
    main()
