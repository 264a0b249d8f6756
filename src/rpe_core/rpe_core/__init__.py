"""rpe_core: the ROS-free learning core of rpe-ros.

Plain Python + numpy + torch. The ROS nodes, the in-process trainer ``rpe-train``,
the benchmarks and the tests all drive this same code.
"""
__version__ = '0.1.0'
