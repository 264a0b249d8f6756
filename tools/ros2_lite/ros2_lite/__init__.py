"""ros2_lite: the subset of the ``ros2`` CLI that rpe-ros needs, for pip-only machines.

ros2cli, rosidl_runtime_py and rosbag2 are not on PyPI, so this package re-implements
the everyday verbs (``run``, ``topic``, ``node``, ``service``, ``interface``, ``pkg``)
on top of rclpy and ament_index_python only, with ros2cli's options and output format
wherever possible. One module per verb; ``cli`` dispatches.
"""
