"""Launch the rpe-ros training graph on a full ROS 2 Jazzy install.

    ros2 launch rpe_learner_node train.launch.py env_id:=Hopper-v5 strategy:=rpe algo:=td3

The same graph as ``ros2 run rpe_learner_node train`` (which also writes the run
directory and works without ``ros2 launch``); parameters come from config/stack.yaml,
with the launch arguments below overriding the common ones.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    params = os.path.join(get_package_share_directory('rpe_learner_node'), 'config',
                          'stack.yaml')
    env_id = LaunchConfiguration('env_id')
    strategy = LaunchConfiguration('strategy')
    seed = LaunchConfiguration('seed')
    common = {'env_id': env_id, 'seed': seed}
    return LaunchDescription([
        DeclareLaunchArgument('env_id', default_value='Hopper-v5'),
        DeclareLaunchArgument('strategy', default_value='rpe'),
        DeclareLaunchArgument('algo', default_value='td3'),
        DeclareLaunchArgument('seed', default_value='0'),
        DeclareLaunchArgument('record', default_value='true'),
        Node(package='rpe_replay_node', executable='replay', name='replay',
             parameters=[params, common, {'strategy': strategy}]),
        Node(package='rpe_learner_node', executable='learner', name='learner',
             parameters=[params, common, {'strategy': strategy,
                                          'algo': LaunchConfiguration('algo')}]),
        Node(package='rpe_sim_node', executable='sim', name='sim',
             parameters=[params, common]),
        Node(package='rpe_replay_node', executable='recorder', name='recorder',
             parameters=[params], condition=IfCondition(LaunchConfiguration('record'))),
    ])
