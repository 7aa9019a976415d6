"""Start shield_ik_node with the installed parameters file (and, for a demo, fake_guidance).

    ros2 launch shield_ik_ros shield_ik.launch.py
    ros2 launch shield_ik_ros shield_ik.launch.py params_file:=/path/my_machine.yaml \
        namespace:=tbm1 fake_guidance:=true

The parameters file must key its parameters ``/**:`` (any node name and namespace) or the node's
full name when a namespace is given; the installed file uses ``shield_ik_node:``, which matches
the node in the root namespace only (docs/node.md).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution(
                [FindPackageShare('shield_ik_ros'), 'config', 'paper_machine.yaml']),
            description='ROS 2 parameters file describing the machine and the node'),
        DeclareLaunchArgument(
            'namespace', default_value='',
            description='namespace of the nodes (and so of their topics)'),
        DeclareLaunchArgument(
            'fake_guidance', default_value='false',
            description="'true': also start fake_guidance playing the paper's Eq. 37 run"),
        Node(package='shield_ik_ros', executable='shield_ik_node', name='shield_ik_node',
             namespace=namespace, parameters=[params_file], output='screen', emulate_tty=True),
        Node(package='shield_ik_ros', executable='fake_guidance', name='fake_guidance',
             namespace=namespace, output='screen',
             condition=IfCondition(LaunchConfiguration('fake_guidance'))),
    ])
