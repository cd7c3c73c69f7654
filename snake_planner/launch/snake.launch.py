"""
Start the whole snake stack on a full ROS 2 Jazzy install.

Start the whole snake stack on a full ROS 2 Jazzy install:

    ros2 launch snake_planner snake.launch.py [namespace:=] [scene:=default] [mode:=kinematic]
                                              [teleop:=false] [record:=false] [bag:=snake_run]
                                              [viewer:=false] [viewer_port:=8080] [rviz:=false]
                                              [speed_scale:=1.0] [command_timeout:=0.1]

Each node gets its installed config file (share/<pkg>/config/<node>.yaml, keyed /**/<node>
so it applies in any namespace). teleop_node and planner_node both command
snake/joint_command, so teleop is off unless asked for. `namespace:=left` starts every node
in /left (topics /left/joint_states, /left/snake/ik/request, ...): two launches with two
namespaces run two robots in one ROS graph.
viewer:=true starts the browser view (snake_viewer, http://127.0.0.1:<viewer_port>/);
rviz:=true starts robot_state_publisher with the robot's URDF (its own robot_description
output remapped aside, description_node owns robot_description) and rviz2 with
share/snake_viewer/config/snake.rviz.
speed_scale and command_timeout set teleop_node's parameters of those names (the keyboard
advice of docs/teleop.md: teleop:=true speed_scale:=0.02 command_timeout:=0.6).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node, PushRosNamespace
from launch_ros.parameter_descriptions import ParameterValue


def config(package: str, node: str) -> str:
    return os.path.join(get_package_share_directory(package), 'config', f'{node}.yaml')


def robot_urdf() -> str:
    """Return the URDF description_node publishes (built-in robot), for robot_state_publisher."""
    from snake_description import default_model
    from snake_description.urdf import generate_urdf
    return generate_urdf(default_model())


def generate_launch_description() -> LaunchDescription:
    scene, mode = LaunchConfiguration('scene'), LaunchConfiguration('mode')
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='',
                              description='ROS namespace of every node and topic '
                                          '(empty: the root namespace)'),
        DeclareLaunchArgument('scene', default_value='default',
                              description='obstacle scene name (default, empty, cluttered, '
                                          'impossible) or YAML path'),
        DeclareLaunchArgument('mode', default_value='kinematic',
                              description='robot_node mode: kinematic or dynamic'),
        DeclareLaunchArgument('teleop', default_value='false', description='start teleop_node'),
        DeclareLaunchArgument('record', default_value='false',
                              description='record every topic to MCAP'),
        DeclareLaunchArgument('bag', default_value='snake_run',
                              description='bag folder of the recording'),
        DeclareLaunchArgument('viewer', default_value='false',
                              description='start the browser view (snake_viewer)'),
        DeclareLaunchArgument('viewer_port', default_value='8080',
                              description='TCP port of the browser view'),
        DeclareLaunchArgument('speed_scale', default_value='1.0',
                              description='teleop_node: m/s of tip velocity per cmd_vel unit'),
        DeclareLaunchArgument('command_timeout', default_value='0.1',
                              description='teleop_node: s a cmd_vel counts for'),
        DeclareLaunchArgument('rviz', default_value='false',
                              description='start robot_state_publisher and rviz2 (full ROS 2 '
                                          'install only)'),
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
             parameters=[config('snake_planner', 'teleop_node'),
                         {'require_obstacles': True,   # obstacle_node is part of this stack
                          'joint_state_timeout': 0.5,  # robot_node is: brake when it falls silent
                          'speed_scale': ParameterValue(LaunchConfiguration('speed_scale'),
                                                        value_type=float),
                          'command_timeout': ParameterValue(LaunchConfiguration('command_timeout'),
                                                            value_type=float)}],
             condition=IfCondition(LaunchConfiguration('teleop'))),
        Node(package='snake_msgs_bridge', executable='recorder',
             parameters=[{'output': LaunchConfiguration('bag')}],
             condition=IfCondition(LaunchConfiguration('record'))),
        Node(package='snake_viewer', executable='viewer',
             parameters=[config('snake_viewer', 'viewer'),
                         {'port': LaunchConfiguration('viewer_port')}],
             condition=IfCondition(LaunchConfiguration('viewer'))),
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             parameters=[{'robot_description': robot_urdf()}],
             remappings=[('robot_description', 'robot_state_publisher/robot_description')],
             condition=IfCondition(LaunchConfiguration('rviz'))),
        Node(package='rviz2', executable='rviz2',
             arguments=['-d', os.path.join(get_package_share_directory('snake_viewer'), 'config',
                                           'snake.rviz')],
             condition=IfCondition(LaunchConfiguration('rviz'))),
    ]
