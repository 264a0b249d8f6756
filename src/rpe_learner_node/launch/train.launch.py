"""Launch the rpe-ros training graph on a full ROS 2 Jazzy install.

    ros2 launch rpe_learner_node train.launch.py env:=Hopper-v5 buffer:=rpe algo:=td3

The same graph as ``ros2 run rpe_learner_node train`` (which also writes the run
directory and works without ``ros2 launch``); parameters come from config/stack.yaml,
with the launch arguments below overriding the common ones. Their defaults are the
config's (``TrainConfig()``), as the nodes' are. An argument not declared below is
refused ("unknown launch argument env_id (did you mean env?)"): launch would ignore it.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from rpe_core.config import TrainConfig
from rpe_graph.graph import unknown_name

_DEFAULTS = TrainConfig()
ARGUMENTS = {'env': _DEFAULTS.env, 'buffer': _DEFAULTS.buffer, 'algo': _DEFAULTS.algo,
             'seed': str(_DEFAULTS.seed), 'record': 'true'}


def _refuse_unknown_arguments(context):
    """Runs before any node starts; launch reports the error in one line and exits 1."""
    problem = unknown_name(context.launch_configurations, ARGUMENTS, 'launch argument')
    if problem:
        raise RuntimeError(problem)
    return []


def generate_launch_description():
    params = os.path.join(get_package_share_directory('rpe_learner_node'), 'config',
                          'stack.yaml')
    env = LaunchConfiguration('env')
    buffer = LaunchConfiguration('buffer')
    seed = LaunchConfiguration('seed')
    common = {'env': env, 'seed': seed}
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=value) for name, value in ARGUMENTS.items()),
        OpaqueFunction(function=_refuse_unknown_arguments),
        Node(package='rpe_replay_node', executable='replay', name='replay',
             parameters=[params, common, {'buffer': buffer}]),
        Node(package='rpe_learner_node', executable='learner', name='learner',
             parameters=[params, common, {'buffer': buffer,
                                          'algo': LaunchConfiguration('algo')}]),
        Node(package='rpe_sim_node', executable='sim', name='sim',
             parameters=[params, common]),
        Node(package='rpe_replay_node', executable='recorder', name='recorder',
             parameters=[params], condition=IfCondition(LaunchConfiguration('record'))),
    ])
