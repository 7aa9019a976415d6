"""Start shield_ik_node with the installed parameters file; for a demo, its closed loop.

    ros2 launch shield_ik_ros shield_ik.launch.py
    ros2 launch shield_ik_ros shield_ik.launch.py params_file:=/path/my_machine.yaml \
        namespace:=tbm1 fake_guidance:=true
    ros2 launch shield_ik_ros shield_ik.launch.py demo:=true
    ros2 launch shield_ik_ros shield_ik.launch.py steering:=true

``demo:=true`` is the closed loop of ``scripts/demo.sh eq37``: fake_guidance plays the paper's
Eq. 37 run at 10x -> shield_ik_node (with config/demo_10x.yaml's limits) -> fake_hydraulics ->
joint_states -> shield_ik_node, with the script's parameters (DEMO_* below; a test compares them
with the script). fake_guidance exits at the end of the run (5 s) and the launch then shuts
down, as the script ends. ``fake_guidance:=true`` alone starts the node and fake_guidance at 1x
only: the node publishes nothing until joint_states arrive from the machine (require_feedback).

The parameters file must key its parameters ``/**:`` (any node name and namespace) or the node's
full name when a namespace is given; the installed file uses ``shield_ik_node:``, which matches
the node in the root namespace only (docs/node.md). demo_10x.yaml is keyed ``/**:``.

``steering:=true`` also starts ``shield_steering`` (docs/steering_node.md) beside the node: it
takes ``guidance_pose`` in the tunnel frame and publishes the node's targets (with its default
parameters: the demo drive; give a real drive's parameters with ``ros2 run``). It publishes
target_pose itself, so it is not started with ``demo:=true``; do not combine it with
``fake_guidance:=true``.

``node_name:=thrust_ik`` names the node (launch passes ``-r __node:=thrust_ik``): one node of
that name in the graph, owning every topic, in either tick mode (docs/architecture.md).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import (AndSubstitution, LaunchConfiguration, NotSubstitution,
                                  PathJoinSubstitution)
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'shield_ik_ros'
#: scripts/demo.sh eq37: Eq. 37 at 10x, started once the node subscribes, exit at the end.
DEMO_GUIDANCE = {'time_scale': 10.0, 'exit_at_end': True, 'wait_for_subscribers': 1}
#: scripts/demo.sh eq37: 1.5x the demo's speed limit; ride through a stall of up to 0.5 s.
DEMO_HYDRAULICS = {'max_speed_m_s': 1.5, 'max_extrapolation_s': 0.5}
#: Loaded after params_file in the demo: limits raised 10x and 100x for the 10x run.
DEMO_PARAMS_FILE = 'demo_10x.yaml'


def generate_launch_description():
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    demo = LaunchConfiguration('demo')
    node_name = LaunchConfiguration('node_name')
    config = PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', DEMO_PARAMS_FILE])
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution(
                [FindPackageShare(PACKAGE), 'config', 'paper_machine.yaml']),
            description='ROS 2 parameters file describing the machine and the node'),
        DeclareLaunchArgument(
            'namespace', default_value='',
            description='namespace of the nodes (and so of their topics)'),
        DeclareLaunchArgument(
            'node_name', default_value='shield_ik_node',
            description='name of the IK node (its parameters file section, its services)'),
        DeclareLaunchArgument(
            'fake_guidance', default_value='false',
            description="'true': also start fake_guidance playing the paper's Eq. 37 run at 1x "
                        '(the node waits for joint_states from the machine)'),
        DeclareLaunchArgument(
            'demo', default_value='false',
            description="'true': the closed-loop demo of scripts/demo.sh eq37: fake_guidance "
                        '(Eq. 37 at 10x), the node with config/demo_10x.yaml and '
                        'fake_hydraulics; ends after the run'),
        DeclareLaunchArgument(
            'steering', default_value='false',
            description="'true': also start shield_steering (guidance_pose in the tunnel frame "
                        '-> target_pose/twist/accel in the current ring); not with demo'),
        Node(package=PACKAGE, executable='shield_ik_node', name=node_name, namespace=namespace,
             parameters=[params_file], output='screen', emulate_tty=True,
             condition=UnlessCondition(demo)),
        Node(package=PACKAGE, executable='shield_steering', name='shield_steering',
             namespace=namespace, output='screen', emulate_tty=True,
             condition=IfCondition(AndSubstitution(LaunchConfiguration('steering'),
                                                   NotSubstitution(demo)))),
        Node(package=PACKAGE, executable='fake_guidance', name='fake_guidance',
             namespace=namespace, output='screen',
             condition=IfCondition(AndSubstitution(LaunchConfiguration('fake_guidance'),
                                                   NotSubstitution(demo)))),
        # The demo: guidance -> shield_ik_node -> fake_hydraulics -> joint_states -> node.
        Node(package=PACKAGE, executable='shield_ik_node', name=node_name, namespace=namespace,
             parameters=[params_file, config], output='screen', emulate_tty=True,
             condition=IfCondition(demo)),
        Node(package=PACKAGE, executable='fake_hydraulics', name='fake_hydraulics',
             namespace=namespace, parameters=[DEMO_HYDRAULICS], output='screen',
             condition=IfCondition(demo)),
        Node(package=PACKAGE, executable='fake_guidance', name='fake_guidance',
             namespace=namespace, parameters=[DEMO_GUIDANCE], output='screen',
             on_exit=Shutdown(reason='fake_guidance played the Eq. 37 run to its end'),
             condition=IfCondition(demo)),
    ])
