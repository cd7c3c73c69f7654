"""Start the whole snake stack on a full ROS 2 Jazzy install:

    ros2 launch snake_planner snake.launch.py [namespace:=] [scene:=default] [mode:=kinematic]
                                              [teleop:=false] [record:=false] [bag:=snake_run]

Each node gets its installed config file (share/<pkg>/config/<node>.yaml, keyed /**/<node>
so it applies in any namespace). teleop_node and planner_node both command
snake/joint_command, so teleop is off unless asked for. `namespace:=left` starts every node
in /left (topics /left/joint_states, /left/snake/ik/request, ...): two launches with two
namespaces run two robots in one ROS graph.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node, PushRosNamespace


def config(package: str, node: str) -> str:
    return os.path.join(get_package_share_directory(package), 'config', f'{node}.yaml')


def generate_launch_description() -> LaunchDescription:
    scene, mode = LaunchConfiguration('scene'), LaunchConfiguration('mode')
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='',
                              description='ROS namespace of every node and topic '
                                          '(empty: the root namespace)'),
        DeclareLaunchArgument('scene', default_value='default',
                              description='obstacle scene name (default, empty, cluttered, impossible) or YAML path'),
        DeclareLaunchArgument('mode', default_value='kinematic', description='robot_node mode: kinematic or dynamic'),
        DeclareLaunchArgument('teleop', default_value='false', description='start teleop_node'),
        DeclareLaunchArgument('record', default_value='false', description='record every topic to MCAP'),
        DeclareLaunchArgument('bag', default_value='snake_run', description='bag folder of the recording'),
        GroupAction([PushRosNamespace(LaunchConfiguration('namespace')), *nodes(scene, mode)]),
    ])


def nodes(scene, mode) -> list:
    """Every node of the stack (in the namespace the enclosing group pushes)."""
    return [
        Node(package='snake_description', executable='description_node',
             parameters=[config('snake_description', 'description_node')]),
        Node(package='snake_dynamics', executable='robot_node',
             parameters=[config('snake_dynamics', 'robot_node'), {'mode': mode}]),
        Node(package='snake_kinematics', executable='ik_node',
             parameters=[config('snake_kinematics', 'ik_node')]),
        Node(package='snake_dynamics', executable='torque_node',
             parameters=[config('snake_dynamics', 'torque_node')]),
        Node(package='snake_planner', executable='obstacle_node',
             parameters=[config('snake_planner', 'obstacle_node'), {'scene': scene}]),
        Node(package='snake_planner', executable='planner_node',
             parameters=[config('snake_planner', 'planner_node')]),
        Node(package='snake_planner', executable='teleop_node',
             parameters=[config('snake_planner', 'teleop_node')],
             condition=IfCondition(LaunchConfiguration('teleop'))),
        Node(package='snake_msgs_bridge', executable='recorder',
             parameters=[{'output': LaunchConfiguration('bag')}],
             condition=IfCondition(LaunchConfiguration('record'))),
    ]
