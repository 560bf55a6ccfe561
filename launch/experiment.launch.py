"""Launch the haptic loop together with the step-excitation experiment and the analysis.

Includes ``haptic_loop.launch.py`` and adds the ``experiment`` and ``analysis`` nodes,
all reading the same ``config`` file (its ``experiment:``/``analysis:`` sections).

    ros2 launch haptic_settle experiment.launch.py config:=/path/to/mock.yaml
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Return the experiment's launch description."""
    share = get_package_share_directory('haptic_settle')
    config = LaunchConfiguration('config')
    namespace = LaunchConfiguration('namespace')
    loop = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(share, 'launch', 'haptic_loop.launch.py')),
        launch_arguments={'config': config, 'namespace': namespace}.items())
    nodes = [Node(package='haptic_settle', executable=name, name=name, namespace=namespace,
                  parameters=[config], output='screen', emulate_tty=True)
             for name in ('experiment', 'analysis')]
    return LaunchDescription([
        DeclareLaunchArgument('config',
                              default_value=os.path.join(share, 'config', 'mock.yaml'),
                              description='parameters YAML (ros__parameters per node)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of all nodes'),
        loop,
        *nodes,
    ])
